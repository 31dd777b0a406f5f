"""Tiny test scenes and finite-difference helpers shared by the tests/test_render_*.py."""

from __future__ import annotations

import numpy as np
import trimesh

from mitremesh.io.camera import Camera, look_at


def sphere(subdivisions: int = 3, radius: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Icosphere (V,3), (F,3) with a smooth colour field (V,3) in [0,1]."""
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    v = np.asarray(s.vertices, dtype=np.float64)
    f = np.asarray(s.faces, dtype=np.int64)
    c = 0.5 + 0.5 * np.stack([v[:, 0], v[:, 1] * v[:, 2] * 4, np.sin(3 * v[:, 2])], axis=1) / radius
    return v, f, np.clip(c, 0.0, 1.0)


def camera(res: int = 48, eye=(0.3, 0.2, 3.0), fov_deg: float = 40.0) -> Camera:
    f = 0.5 * res / np.tan(np.radians(fov_deg) / 2)
    return Camera(f, f, res / 2, res / 2, res, res, look_at(np.array(eye), np.zeros(3)), 0.1, 10.0)


def weights(res: int) -> dict[str, np.ndarray]:
    """Fixed smooth per-channel image weights: the test loss is sum(w * image)."""
    yy, xx = np.mgrid[0:res, 0:res]
    ramp = ((xx + 0.5 * yy) / res).astype(np.float32)
    return {
        "rgb": np.stack([ramp, 1 - ramp, ramp**2], -1).astype(np.float32),
        "alpha": ramp,
        "depth": (0.3 * (1 - ramp)).astype(np.float32),
        "normal": np.stack([ramp, ramp * 0 + 0.2, 1 - ramp], -1).astype(np.float32),
    }


def loss(out: dict[str, np.ndarray], w: dict[str, np.ndarray]) -> float:
    return float(sum((out[k].astype(np.float64) * w[k]).sum() for k in w))


def finite_difference(r, v, f, c, dv, dc, h, w, spp, seeds=(0,)) -> float:
    """Central difference of loss(render) along (dv, dc) with common random numbers."""
    vals = []
    for sgn in (1.0, -1.0):
        r.set_mesh(v + sgn * h * dv, f, c + sgn * h * dc, requires_grad=False)
        vals.append(
            np.mean([loss(r.render(0, channels=tuple(w), spp=spp, seed=s), w) for s in seeds])
        )
    r.set_mesh(v, f, c)
    return (vals[0] - vals[1]) / (2 * h)


def gradient(r, v, f, c, dv, dc, w, n_seeds: int = 8) -> tuple[float, float]:
    """Directional derivative from MeshRenderer.backward: (mean, standard error)."""
    r.set_mesh(v, f, c)
    vals = []
    for s in range(n_seeds):
        r.render(0, channels=tuple(w), seed=s)
        r.backward(0, w, seed=s)
        g_v, g_c = r.gradients()
        vals.append(float((g_v * dv).sum() + (g_c * dc).sum()))
    return float(np.mean(vals)), float(np.std(vals) / np.sqrt(n_seeds))
