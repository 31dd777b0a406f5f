"""Ray casting against a triangle mesh with Mitsuba: first hits, z-depth maps, occlusion.

:func:`first_hits` is the one "which face does this ray hit first" query; the renderer's
per-pixel triangle ids (:func:`mitremesh.render.visibility.triangle_ids`) and
:class:`MeshRaycaster` both use it. A :class:`MeshRaycaster` builds one Mitsuba scene (one
BVH) per mesh for callers without a renderer: photo colours of a fixed mesh, attribute maps,
reference depth maps. Rays are traced in one vectorized call per view.
"""

from __future__ import annotations

import numpy as np

from ..backend import ensure, keys, track
from ..geometry import bbox_diagonal
from ..io.camera import Camera


class MeshRaycaster:
    """Trace rays against a fixed mesh.

    Args:
        positions: (V, 3) vertex positions.
        faces: (F, 3) triangle indices.
        variant: Mitsuba variant (None = the project default).
    """

    def __init__(self, positions: np.ndarray, faces: np.ndarray, variant: str | None = None):
        mi = ensure(variant)
        track(self)
        self._mi = mi
        positions = np.asarray(positions, dtype=np.float64)
        faces = np.asarray(faces, dtype=np.int64)
        if positions.ndim != 2 or positions.shape[1] != 3 or len(faces) == 0:
            raise ValueError(f"raycaster: need (V, 3) positions and faces, got {positions.shape}")
        mesh = mi.Mesh("raycast", len(positions), len(faces), has_vertex_normals=False)
        params = mi.traverse(mesh)
        params[keys.VERTEX_POSITIONS] = mi.Float(positions.astype(np.float32).ravel())
        params[keys.FACES] = mi.UInt32(faces.astype(np.uint32).ravel())
        params.update()
        self.scene = mi.load_dict({"type": "scene", "mesh": mesh})
        self.scale = bbox_diagonal(positions)

    def pixel_hits(self, cam: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First hit of the ray through each pixel centre (see :func:`first_hits`).

        Returns:
            prim: (H, W) int64 face index, -1 where nothing is hit;
            bary: (H, W, 2) float32 weights of the face's 2nd and 3rd vertex;
            depth: (H, W) float64 camera-space z (0 where nothing is hit).
        """
        mi = self._mi
        o, d = cam.pixel_rays()
        ray = mi.Ray3f(mi.Point3f(*o.T.astype(np.float32)), mi.Vector3f(*d.T.astype(np.float32)))
        prim, bary, t = first_hits(self.scene, ray)
        z = t * (d @ cam.forward)  # t = 0 on a miss
        h, w = cam.height, cam.width
        return prim.reshape(h, w), bary.reshape(h, w, 2), z.reshape(h, w)

    def depth(self, cam: Camera) -> np.ndarray:
        """(H, W) float32 camera-space z of the first hit through each pixel centre (0 = miss)."""
        return self.pixel_hits(cam)[2].astype(np.float32)

    def visible(self, points: np.ndarray, cam: Camera, normals: np.ndarray | None = None):
        """(N,) bool: the segment from each point to the camera centre hits nothing.

        Points are offset along ``normals`` (or toward the camera) by a small fraction of
        the mesh size so that their own surface does not occlude them. Projection into the
        image is not checked here.
        """
        mi = self._mi
        pts = np.asarray(points, dtype=np.float64)
        to_cam = cam.center - pts
        dist = np.linalg.norm(to_cam, axis=1)
        d = to_cam / np.maximum(dist, 1e-12)[:, None]
        eps = 1e-4 * self.scale
        off = d if normals is None else np.asarray(normals, dtype=np.float64)
        o = pts + eps * off
        ray = mi.Ray3f(
            mi.Point3f(*o.T.astype(np.float32)),
            mi.Vector3f(*d.T.astype(np.float32)),
            mi.Float(np.maximum(dist - 2 * eps, 0.0).astype(np.float32)),
        )
        return ~np.array(self.scene.ray_test(ray), dtype=bool)  # sync


def first_hits(scene, ray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The face each ray of ``ray`` (a ``mi.Ray3f`` of N rays) hits first in ``scene``.

    Returns:
        prim: (N,) int64 face index of the scene's first shape, -1 where nothing is hit;
        bary: (N, 2) float32 barycentric weights of the face's 2nd and 3rd vertex (the 1st
        has 1 - sum), 0 where nothing is hit;
        t: (N,) float64 ray distance, 0 where nothing is hit.
    """
    import drjit as dr
    import mitsuba as mi

    with dr.suspend_grad():
        pi = scene.ray_intersect_preliminary(ray, coherent=True)
        valid = pi.is_valid()
        prim = dr.select(valid, mi.Int32(pi.prim_index), -1)
        b1 = dr.select(valid, pi.prim_uv.x, 0.0)
        b2 = dr.select(valid, pi.prim_uv.y, 0.0)
        t = dr.select(valid, pi.t, 0.0)
        dr.eval(prim, b1, b2, t)  # sync
    bary = np.stack([b1.numpy(), b2.numpy()], axis=-1)
    return prim.numpy().astype(np.int64), bary, t.numpy().astype(np.float64)
