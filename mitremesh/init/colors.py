"""Per-vertex colours by projecting the vertices into the photos, with visibility.

Each vertex averages the bilinearly sampled photo colour over the views in which it lies
inside the image (and inside the mask, where one exists), faces the camera and is not
occluded (ray test against the mesh itself). Views are weighted by the cosine between the
vertex normal and the direction to the camera, which favours head-on observations, and,
where a mask exists, down-weighted within a pixel of the silhouette, where bilinear lookups
mix in the background.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np

from ..density import sample_bilinear_xy
from ..errors import InputError
from ..geometry import vertex_normals
from ..io.camera import Camera
from ..mesh import Mesh
from .raycast import MeshRaycaster
from .visual_hull import mask_signed_distance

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
    if len(cameras) != len(images):
        raise InputError(f"colours: {len(images)} images for {len(cameras)} cameras")
    masks = [None] * len(cameras) if masks is None else list(masks)
    rc = raycaster or MeshRaycaster(mesh.positions, mesh.faces)
    pos = mesh.positions
    nrm = vertex_normals(pos, mesh.faces)
    acc = np.zeros((mesh.V, 3))
    wsum = np.zeros(mesh.V)
    seen = np.zeros(mesh.V, dtype=np.int64)
    for cam, img, mask in zip(cameras, images, masks):
        img = np.asarray(img, dtype=np.float32)
        if img.shape[:2] != (cam.height, cam.width):
            raise InputError(
                f"colours: image of view {cam.name!r} has shape {img.shape}, "
                f"expected {(cam.height, cam.width)}"
            )
        uv, z = cam.project(pos)
        to_cam = cam.center - pos
        cos = np.einsum("ij,ij->i", nrm, to_cam) / np.maximum(np.linalg.norm(to_cam, axis=1), 1e-12)
        ok = (z > cam.near) & (cos > 0.05)
        ok &= (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
        idx = np.flatnonzero(ok)
        w = cos
        if mask is not None and idx.size:
            sd = sample_bilinear_xy(mask_signed_distance(mask), uv[idx, 0], uv[idx, 1])
            keep = sd > 0
            idx = idx[keep]
            w = np.zeros(mesh.V)
            w[idx] = cos[idx] * np.clip(sd[keep] - 0.5, 1e-3, 1.0)
        if idx.size == 0:
            continue
        idx = idx[rc.visible(pos[idx], cam, nrm[idx])]
        if idx.size == 0:
            continue
        col = sample_bilinear_xy(img[..., :3], uv[idx, 0], uv[idx, 1])
        acc[idx] += w[idx, None] * col
        wsum[idx] += w[idx]
        seen[idx] += 1
    colors = np.where(wsum[:, None] > 0, acc / np.maximum(wsum, 1e-12)[:, None], default)
    unseen = int((seen == 0).sum())
    if unseen:
        log.info("colours: %d of %d vertices seen by no view (set to %.2f)", unseen, mesh.V,
                 default)  # fmt: skip
    return np.clip(colors, 0.0, 1.0), seen
