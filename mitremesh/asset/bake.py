"""Texture baking: every texel's surface point, coloured from the photos or a dense mesh.

Each covered texel (:func:`mitremesh.asset.atlas.texel_hits`) is a point on the light
mesh with the interpolated normal of the welded surface. From photos it takes the one
visibility rule of :mod:`mitremesh.render.photo_colors` (in the image, facing the camera,
inside the mask, not occluded by the light mesh, by a Mitsuba ray test) with weights
cosine × mask-edge × ``(fx / z)²`` (head-on, close views count most), averaged over the
training views. From a dense vertex-coloured mesh it takes the colour of the nearest
surface point along the normal (rays both ways; the nearest vertex where neither hits).
Texels seen by no view then take the dense-mesh colour when one is given, else the colour
of their nearest seen texel, as the gutter does (:func:`mitremesh.asset.atlas.pad_texture`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np

from ..geometry import bbox_diagonal, vertex_normals
from ..mesh import Mesh
from ..render.photo_colors import point_colors
from ..render.raycast import MeshRaycaster, first_hits
from .atlas import Atlas, pad_texture, texel_hits

log = logging.getLogger(__name__)

#: Largest distance (fraction of the bounding-box diagonal) a dense-mesh colour is taken
#: from along the normal before falling back to the nearest vertex.
MAX_NORMAL_DISTANCE = 0.02


def texel_points(light: Mesh, atlas: Atlas) -> tuple[np.ndarray, ...]:
    """Surface points of the texels the atlas covers.

    Args:
        light: the welded light mesh (positions, faces in the atlas's face order).

    Returns:
        texel: (N,) flat texel indices; points: (N, 3); normals: (N, 3) unit.
    """
    texel, face, bary = texel_hits(atlas.uv, atlas.faces, atlas.resolution)
    tri = light.faces[face]  # (N, 3) welded vertex indices
    points = np.einsum("nk,nkd->nd", bary, light.positions[tri])
    nrm = vertex_normals(light.positions, light.faces)
    normals = np.einsum("nk,nkd->nd", bary, nrm[tri])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    return texel, points, normals


def dense_colors(dense: Mesh, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(N, 3) colour of ``dense`` (its ``color`` column) at the surface point nearest to each
    of ``points`` (N, 3) along its unit normal ``normals`` (N, 3)."""
    import mitsuba as mi
    from scipy.spatial import cKDTree

    colors = dense.attrs["color"]
    rc = MeshRaycaster(dense.positions, dense.faces)
    limit = MAX_NORMAL_DISTANCE * bbox_diagonal(dense.positions)
    best_t = np.full(len(points), np.inf)
    out = np.zeros((len(points), 3))
    o = mi.Point3f(*points.T.astype(np.float32))
    for sign in (1.0, -1.0):
        d = sign * normals
        ray = mi.Ray3f(o, mi.Vector3f(*d.T.astype(np.float32)))
        ray.maxt = mi.Float(np.full(len(points), limit, np.float32))
        prim, b12, t = first_hits(rc.scene, ray)
        hit = (prim >= 0) & (t < best_t)
        tri = dense.faces[prim[hit]]
        b = np.column_stack([1.0 - b12[hit].sum(axis=1), b12[hit]])
        out[hit] = np.einsum("nk,nkd->nd", b, colors[tri])
        best_t[hit] = t[hit]
    miss = ~np.isfinite(best_t)
    if miss.any():
        _, nearest = cKDTree(dense.positions).query(points[miss])
        out[miss] = colors[nearest]
    return np.clip(out, 0.0, 1.0)


def photo_texel_colors(
    light: Mesh, points: np.ndarray, normals: np.ndarray, views: Sequence
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) photo colours (NaN where unseen) and (N,) view counts of texel points.

    Args:
        light: the light mesh, the occluder of the visibility test.
        views: the training views (``camera``, ``image``, ``mask``), photos as seen over the
            background (:meth:`mitremesh.io.background.Background.photo`).
    """
    rc = MeshRaycaster(light.positions, light.faces)
    cams = [v.camera for v in views]

    def visible(k: int, idx: np.ndarray) -> np.ndarray:
        return rc.visible(points[idx], cams[k], normals[idx])

    return point_colors(
        points,
        normals,
        cams,
        [v.image for v in views],
        [v.mask for v in views],
        visible,
        resolution_weight=True,
    )


def bake_texture(
    light: Mesh,
    atlas: Atlas,
    views: Sequence | None = None,
    dense: Mesh | None = None,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """A ``resolution``² texture of ``light`` from photos, a dense mesh, or both.

    Args:
        light: the welded light mesh; atlas: its :func:`uv_atlas`.
        views: training views to bake from (None: colours from ``dense`` only).
        dense: a vertex-coloured mesh; colours texels no view sees (all when no views).

    Returns:
        texture: (R, R, 3) float32, row 0 on top; covered: (R, R) bool texels whose centre
        lies on a triangle (the rest is gutter); report: texel counts.
    """
    if views is None and dense is None:
        raise ValueError("bake_texture: give photos (views) or a dense coloured mesh")
    res = atlas.resolution
    texel, points, normals = texel_points(light, atlas)
    report = {"texels": int(len(texel)), "resolution": res}
    if views is not None:
        colors, seen = photo_texel_colors(light, points, normals, views)
        unseen = seen == 0
        report["texels_unseen"] = int(unseen.sum())
    else:
        colors, unseen = np.zeros((len(texel), 3)), np.ones(len(texel), dtype=bool)
    if dense is not None and unseen.any():
        colors[unseen] = dense_colors(dense, points[unseen], normals[unseen])
        unseen[:] = False
    texture = np.zeros((res * res, 3), np.float32)
    filled = np.zeros(res * res, dtype=bool)
    texture[texel[~unseen]] = colors[~unseen]
    filled[texel[~unseen]] = True
    texture = pad_texture(texture.reshape(res, res, 3), filled.reshape(res, res))
    covered = np.zeros(res * res, dtype=bool)
    covered[texel] = True
    if views is None:
        log.info("baked %d texels from the dense mesh's colours", len(texel))
    else:
        log.info("baked %d texels (%d unseen by any photo)", len(texel), report["texels_unseen"])
    return texture, covered.reshape(res, res), report
