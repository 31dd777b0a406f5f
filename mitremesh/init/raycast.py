"""Ray casting against a triangle mesh with Mitsuba: z-depth maps and point visibility.

Used to colour initial meshes from the photos (a vertex takes colour only from views that
see it) and to render reference depth maps of known meshes. One Mitsuba scene is built
per mesh; rays are traced in one vectorized call per view.
"""

from __future__ import annotations

import numpy as np

from ..backend import ensure, keys, track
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
        self.scale = float(np.linalg.norm(positions.max(axis=0) - positions.min(axis=0)))

    def depth(self, cam: Camera) -> np.ndarray:
        """(H, W) float32 camera-space z of the first hit through each pixel centre (0 = miss)."""
        mi = self._mi
        o, d = cam.pixel_rays()
        ray = mi.Ray3f(mi.Point3f(*o.T.astype(np.float32)), mi.Vector3f(*d.T.astype(np.float32)))
        si = self.scene.ray_intersect(ray)
        t = np.array(si.t, dtype=np.float64)  # sync
        hit = np.array(si.is_valid(), dtype=bool)
        z = np.where(hit, t * (d @ cam.forward), 0.0)
        return z.reshape(cam.height, cam.width).astype(np.float32)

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
