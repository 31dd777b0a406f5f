"""UV atlas (xatlas), the texels each triangle covers, and seam padding.

:func:`uv_atlas` splits a mesh into charts and packs them into one square texture with
xatlas (LSCM charts, ``padding`` texels of gutter between charts, packed for bilinear
lookups). Within a chart every UV triangle turns the same way (:func:`flipped_faces` finds
folds); xatlas returns some charts mirrored as a whole, which a colour texture does not mind
(each texel still maps to one surface point). Reflecting them in their bounding boxes was
tried and dropped: xatlas packs charts by shape, so mirrored charts then overlapped their
neighbours (34 texels on a 1280-face sphere at 256²).

:func:`texel_hits` finds, for every texel centre, the triangle that covers it and its
barycentrics by ray casting the flat UV layout with Mitsuba (one vectorized query).
:func:`pad_texture` fills the gutter (every texel outside the charts) with the nearest chart
texel, so that bilinear lookups and mip-maps near a seam read chart colours, not a
background.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from ..render.raycast import MeshRaycaster, first_hits

log = logging.getLogger(__name__)


@dataclass
class Atlas:
    """A mesh cut along UV seams.

    Attributes:
        vmap: (V', ) int64 welded-mesh vertex of each split vertex.
        faces: (F, 3) int64 faces over the split vertices (same order as the input faces).
        uv: (V', 2) float64 texture coordinates in [0, 1], OBJ convention.
        chart: (F,) int64 chart of each face.
        resolution: texture side in texels the atlas was packed for.
    """

    vmap: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    chart: np.ndarray
    resolution: int

    @property
    def charts(self) -> int:
        return int(self.chart.max()) + 1 if len(self.chart) else 0


def signed_uv_areas(uv: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) signed areas of the UV triangles (> 0: counter-clockwise, v up)."""
    a = uv[faces]  # (F, 3, 2)
    e1, e2 = a[:, 1] - a[:, 0], a[:, 2] - a[:, 0]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def flipped_faces(uv: np.ndarray, faces: np.ndarray, chart: np.ndarray) -> np.ndarray:
    """(F,) bool: UV triangles that turn against their chart's majority (folds), or have
    no area."""
    area = signed_uv_areas(uv, faces)
    sign = np.sign(np.bincount(chart, weights=area, minlength=chart.max() + 1))
    return area * sign[chart] <= 0


def uv_atlas(positions: np.ndarray, faces: np.ndarray, resolution: int, padding: int = 4) -> Atlas:
    """Charts and packing of a welded mesh for a ``resolution``² texture.

    Args:
        positions: (V, 3); faces: (F, 3) int.
        resolution: texture side in texels; padding: gutter between charts in texels.
    """
    import xatlas

    if resolution < 16:
        raise ValueError(f"texture resolution must be >= 16, got {resolution}")
    atlas = xatlas.Atlas()
    atlas.add_mesh(
        np.ascontiguousarray(positions, np.float32), np.ascontiguousarray(faces, np.uint32)
    )
    pack = xatlas.PackOptions()
    pack.resolution = int(resolution)
    pack.padding = int(padding)
    pack.bilinear = True
    charts = xatlas.ChartOptions()
    charts.fix_winding = True
    atlas.generate(charts, pack)
    if atlas.atlas_count != 1:
        raise RuntimeError(f"xatlas packed {atlas.atlas_count} atlases; expected one")
    vmap, new_faces, uv = atlas[0]
    _, vchart = atlas.get_mesh_vertex_assignment(0)
    new_faces = new_faces.astype(np.int64)
    chart = np.asarray(vchart, dtype=np.int64)[new_faces[:, 0]]
    # xatlas's v runs down the image (row 0 at v = 0); ours runs up (OBJ convention).
    uv = np.column_stack([uv[:, 0], 1.0 - uv[:, 1]]).astype(np.float64)
    flipped = flipped_faces(uv, new_faces, chart)
    if flipped.any():
        log.warning("atlas: %d UV triangles fold over in their chart", int(flipped.sum()))
    log.info(
        "atlas: %d charts, %d -> %d vertices, %.0f%% of the texture used",
        int(chart.max()) + 1,
        len(positions),
        len(uv),
        100 * atlas.utilization,
    )
    return Atlas(vmap.astype(np.int64), new_faces, uv, chart, int(resolution))


def texel_centers(height: int, width: int) -> np.ndarray:
    """(H*W, 2) uv of the texel centres, row-major from the top row (OBJ convention)."""
    r, c = np.mgrid[0:height, 0:width]
    return np.column_stack([(c.ravel() + 0.5) / width, 1.0 - (r.ravel() + 0.5) / height])


def texel_hits(
    uv: np.ndarray, faces: np.ndarray, resolution: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The triangle under each texel centre of a ``resolution``² texture.

    Returns:
        texel: (N,) int64 flat texel index (row-major, row 0 = top) of covered texels;
        face: (N,) int64 the face covering it;
        bary: (N, 3) float64 barycentric weights of the face's three vertices.
    """
    import mitsuba as mi

    flat = np.column_stack([uv, np.zeros(len(uv))])
    rc = MeshRaycaster(flat, faces)
    centers = texel_centers(resolution, resolution)
    n = len(centers)
    ray = mi.Ray3f(
        mi.Point3f(
            centers[:, 0].astype(np.float32), centers[:, 1].astype(np.float32), np.ones(n, "f4")
        ),
        mi.Vector3f(np.zeros(n, "f4"), np.zeros(n, "f4"), -np.ones(n, "f4")),
    )
    prim, b12, _ = first_hits(rc.scene, ray)
    texel = np.flatnonzero(prim >= 0)
    b12 = b12[texel].astype(np.float64)
    bary = np.column_stack([1.0 - b12.sum(axis=1), b12])
    return texel, prim[texel], bary


def pad_texture(texture: np.ndarray, filled: np.ndarray) -> np.ndarray:
    """``texture`` with every texel outside ``filled`` set to its nearest filled texel.

    Filling the whole gutter (not a few texels) keeps the coarse mip-map levels near a seam
    at chart colours.

    Args:
        texture: (H, W, 3) float32; filled: (H, W) bool texels that hold colour.
    """
    out = np.array(texture, dtype=np.float32)
    have = np.asarray(filled, dtype=bool)
    if not have.any() or have.all():
        return out
    # Labels of the zero pixels (the filled texels) of the input; each pixel gets the
    # label of its nearest zero pixel.
    _, labels = cv2.distanceTransformWithLabels(
        (~have).astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    src = np.zeros(int(labels.max()) + 1, dtype=np.int64)
    rows, cols = np.nonzero(have)
    src[labels[rows, cols]] = rows * have.shape[1] + cols
    flat = out.reshape(-1, 3)
    return flat[src[labels.ravel()]].reshape(out.shape)
