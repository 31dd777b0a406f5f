"""Per-vertex colours of an initial mesh from the photos.

The visibility rule, weights and lookups are those of
:func:`mitremesh.render.photo_colors.photo_colors`; occlusion is a ray test against the
mesh itself (:class:`~mitremesh.render.raycast.MeshRaycaster`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np

from ..geometry import vertex_normals
from ..io.camera import Camera
from ..mesh import Mesh
from ..render.photo_colors import fill_unseen, photo_colors
from ..render.raycast import MeshRaycaster

log = logging.getLogger(__name__)


def colors_from_photos(
    mesh: Mesh,
    cameras: Sequence[Camera],
    images: Sequence[np.ndarray],
    masks: Sequence[np.ndarray | None] | None = None,
    default: float = 0.5,
    raycaster: MeshRaycaster | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Colour the vertices of ``mesh`` from photos.

    Args:
        mesh: the mesh (positions (V, 3), faces (F, 3)).
        cameras: one camera per image.
        images: (H, W, 3) float images in [0, 1], linear as stored.
        masks: optional (H, W) bool masks (None entries allowed).
        default: grey level of vertices no view sees.
        raycaster: a prepared :class:`MeshRaycaster` of ``mesh`` (built when None).

    Returns:
        colors: (V, 3) float64 in [0, 1]; seen: (V,) int64 number of views used per vertex.
    """
    rc = raycaster or MeshRaycaster(mesh.positions, mesh.faces)
    pos = mesh.positions
    nrm = vertex_normals(pos, mesh.faces)

    def visible(k: int, idx: np.ndarray) -> np.ndarray:
        return rc.visible(pos[idx], cameras[k], nrm[idx])

    colors, seen = photo_colors(pos, mesh.faces, cameras, images, masks, visible)
    unseen = int((seen == 0).sum())
    if unseen:
        log.info("colours: %d of %d vertices seen by no view (set to %.2f)", unseen, mesh.V,
                 default)  # fmt: skip
    return fill_unseen(colors, seen, default), seen
