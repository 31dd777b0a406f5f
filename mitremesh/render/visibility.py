"""Primal visibility queries for other layers (TELC back-projection, masks): per-pixel
triangle ids and barycentrics, per-vertex visibility per view. numpy out.

Queries are padded to the scene's vertex capacity so that they compile no new kernels
when the mesh size changes within a capacity bucket.
"""

from __future__ import annotations

import numpy as np

from ..io.camera import Camera
from .raycast import first_hits
from .scene import MeshScene, to_drjit

#: Occlusion rays stop this fraction of the camera-vertex distance before the vertex, so
#: that the vertex's own incident faces do not count as occluders.
VISIBILITY_EPS = 1e-3


def triangle_ids(scene, sensor, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Face hit by the ray through each pixel centre.

    Args:
        scene: ``mi.Scene`` (its first shape is the mesh whose faces are indexed).
        sensor: the ``mi.Sensor`` of ``camera``.

    Returns:
        ids: (H, W) int64 face index, -1 where nothing is hit;
        bary: (H, W, 2) float32 barycentric weights of the face's 2nd and 3rd vertex
        (the 1st has 1 - sum), 0 where nothing is hit.
    """
    import drjit as dr
    import mitsuba as mi

    h, w = camera.height, camera.width
    with dr.suspend_grad():
        idx = dr.arange(mi.UInt32, h * w)
        y = idx // w
        x = idx - y * w
        uv = mi.Point2f((mi.Float(x) + 0.5) / w, (mi.Float(y) + 0.5) / h)
        ray, _ = sensor.sample_ray(0.0, 0.5, uv, mi.Point2f(0.5))
    prim, bary, _ = first_hits(scene, ray)
    return prim.reshape(h, w), bary.reshape(h, w, 2)


def vertex_visibility(mesh: MeshScene, camera: Camera, eps: float = VISIBILITY_EPS) -> np.ndarray:
    """(V,) bool: the vertex projects into the image, lies in front of the camera (beyond
    ``near``) and the segment from the camera centre to it is not blocked by the mesh."""
    import drjit as dr
    import mitsuba as mi

    n_v = mesh.n_vertices
    with dr.suspend_grad():
        pos_var = dr.detach(mesh.positions_var)
        pos = pos_var.numpy().reshape(-1, 3)  # (Vc, 3) float32
    inside = camera.in_view(pos.astype(np.float64))
    inside[n_v:] = False
    with dr.suspend_grad():
        # The camera centre is opaque so that a new camera compiles no new kernel.
        o = mi.Point3f(*[dr.opaque(mi.Float, float(c)) for c in camera.center])
        idx = dr.arange(mi.UInt32, len(pos))
        p = dr.gather(mi.Point3f, pos_var, idx)
        d = p - o
        dist = dr.norm(d)
        ray = mi.Ray3f(o, d / dr.maximum(dist, 1e-30))
        ray.maxt = dist * (1.0 - eps)
        blocked = mesh.scene.ray_test(ray, to_drjit(mi.Bool, inside, np.bool_))
        dr.eval(blocked)  # sync
    return (inside & ~blocked.numpy())[:n_v]
