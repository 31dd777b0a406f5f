"""Signed distance functions and colour/material fields of the procedural objects (numpy).

Every function takes (N, 3) float64 world points and is vectorized. SDFs are negative
inside; where an exact distance has no closed form (ellipsoid, displaced sphere) a
Lipschitz-bounded approximation is used: its zero level set is exact, so marching cubes of
it is the ground-truth surface. Colour fields are defined on 3-D positions (not on a mesh),
so the ground truth and any mesh of the object can be textured consistently; values are
linear RGB in [0, 1]. The geometry of each object is fixed (it does not depend on a seed).
"""

from __future__ import annotations

import numpy as np

# ---------------------------------------------------------------------------------------
# band: a smooth ellipsoid with a painted band (sharp colour boundaries, smooth geometry)
# ---------------------------------------------------------------------------------------

BAND_RADII = np.array([1.0, 0.7, 0.8])
BAND_NORMAL = np.array([0.3, 1.0, 0.2]) / np.linalg.norm([0.3, 1.0, 0.2])
BAND_OFFSET = 0.05
BAND_HALF_WIDTH = 0.2
STRIPE_HALF_WIDTH = 0.05


def sdf_band(p: np.ndarray) -> np.ndarray:
    """(N,) ellipsoid SDF (Quilez's k0·(k0−1)/k1 approximation, exact on the surface)."""
    k0 = np.linalg.norm(p / BAND_RADII, axis=1)
    k1 = np.linalg.norm(p / BAND_RADII**2, axis=1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)


def _band_regions(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,) bool masks: inside the painted band, inside its central stripe."""
    t = p @ BAND_NORMAL - BAND_OFFSET
    return np.abs(t) < BAND_HALF_WIDTH, np.abs(t) < STRIPE_HALF_WIDTH


def color_band(p: np.ndarray) -> np.ndarray:
    """(N, 3): warm grey body with a gentle gradient, a red band with a yellow centre stripe."""
    body = np.array([0.78, 0.72, 0.62]) * (0.8 + 0.2 * np.clip(0.5 + 0.5 * p[:, :1], 0, 1))
    band, stripe = _band_regions(p)
    c = body.copy()
    c[band] = [0.72, 0.08, 0.07]
    c[stripe] = [0.95, 0.82, 0.15]
    return c


def materials_band(p: np.ndarray) -> dict[str, np.ndarray]:
    """GT materials of the lit band object: base_color (N, 3), roughness, metallic (N, 1)."""
    band, stripe = _band_regions(p)
    rough = np.full((len(p), 1), 0.65)
    rough[band] = 0.3
    rough[stripe] = 0.15
    return {
        "base_color": color_band(p),
        "roughness": rough,
        "metallic": np.zeros((len(p), 1)),
    }


# ---------------------------------------------------------------------------------------
# bumpy: a sphere with fine bumps and grooves (geometric detail)
# ---------------------------------------------------------------------------------------

BUMPY_RADIUS = 0.85
BUMP_HEIGHT = 0.05
BUMP_SIGMA = 0.12  # angular width (radians)
GROOVE_DEPTH = 0.035
GROOVE_WIDTH = 0.05  # on the unit sphere
GROOVE_LATITUDES = (-0.45, 0.0, 0.45)  # groove rings at these heights of the unit sphere
GROOVE_MERIDIANS = 3  # planes through the y axis, each cutting two meridian grooves


def _bump_dirs(count: int = 48) -> np.ndarray:
    """(count, 3) bump centres: a Fibonacci sphere, jittered by a fixed-seed RNG."""
    k = np.arange(count) + 0.5
    y = 1.0 - 2.0 * k / count
    phi = np.pi * (3.0 - np.sqrt(5.0)) * k
    rng = np.random.default_rng(1234)
    phi = phi + rng.uniform(-0.3, 0.3, count)
    r = np.sqrt(1.0 - y**2)
    d = np.stack([r * np.cos(phi), y, r * np.sin(phi)], axis=1)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


_BUMP_DIRS = _bump_dirs()


def _bumpy_fields(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N,) radius of the surface along p's direction, bump field, groove field."""
    r = np.linalg.norm(p, axis=1)
    u = p / np.maximum(r, 1e-12)[:, None]
    # the largest bump is the one of the nearest centre: exp is monotone in cos(angle)
    cosang = (u @ _BUMP_DIRS.T).max(axis=1)  # (N,)
    bumps = np.exp(-2.0 * (1.0 - cosang) / (2.0 * BUMP_SIGMA**2))
    lat = np.max([np.exp(-(((u[:, 1] - y) / GROOVE_WIDTH) ** 2)) for y in GROOVE_LATITUDES], axis=0)
    ang = np.pi * np.arange(GROOVE_MERIDIANS) / GROOVE_MERIDIANS
    normals = np.stack([np.cos(ang), np.zeros_like(ang), np.sin(ang)], axis=1)  # (M, 3)
    # fade meridian grooves out near the poles, where they would all meet
    fade = np.clip((1.0 - np.abs(u[:, 1])) / 0.25, 0.0, 1.0)
    mer = np.exp(-((u @ normals.T / GROOVE_WIDTH) ** 2)).max(axis=1) * fade
    grooves = np.maximum(lat, mer)
    radius = BUMPY_RADIUS + BUMP_HEIGHT * bumps - GROOVE_DEPTH * grooves
    return radius, bumps, grooves


def sdf_bumpy(p: np.ndarray) -> np.ndarray:
    """(N,) displaced-sphere SDF, scaled by 0.7 to stay 1-Lipschitz on the bump slopes."""
    radius, _, _ = _bumpy_fields(p)
    return 0.7 * (np.linalg.norm(p, axis=1) - radius)


def color_bumpy(p: np.ndarray) -> np.ndarray:
    """(N, 3): smooth hue around the y axis, light bump caps, dark grooves."""
    _, bumps, grooves = _bumpy_fields(p)
    phi = np.arctan2(p[:, 2], p[:, 0])
    base = 0.45 + 0.3 * np.cos(phi[:, None] + np.array([0.0, 2.1, 4.2])[None, :])
    c = base * (1.0 - 0.75 * grooves[:, None]) + 0.35 * bumps[:, None] * (1.0 - base)
    return np.clip(c, 0.0, 1.0)


# ---------------------------------------------------------------------------------------
# cup: a mug with a handle (concavity, self-occlusion, a handle loop: genus 1)
# ---------------------------------------------------------------------------------------

CUP_OFFSET = np.array([0.2, 0.0, 0.0])  # moves the handle-heavy object near the origin
CUP_R_OUT, CUP_R_IN = 0.62, 0.53
CUP_HALF_HEIGHT = 0.68
CUP_FLOOR = -0.52
HANDLE_CENTER = np.array([0.72, 0.04, 0.0])
HANDLE_R, HANDLE_r = 0.27, 0.065
DOT_SPACING = 0.22
DOT_RADIUS = 0.06


def _smax(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return a * (1 - h) + b * h + k * h * (1 - h)


def _smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    return -_smax(-a, -b, k)


def _capped_cylinder(q: np.ndarray, radius: float, y0: float, y1: float) -> np.ndarray:
    """(N,) exact SDF of a y-axis cylinder of ``radius`` between heights y0 < y1."""
    dr = np.hypot(q[:, 0], q[:, 2]) - radius
    dy = np.maximum(y0 - q[:, 1], q[:, 1] - y1)
    outside = np.hypot(np.maximum(dr, 0), np.maximum(dy, 0))
    return outside + np.minimum(np.maximum(dr, dy), 0.0)


def sdf_cup(p: np.ndarray) -> np.ndarray:
    """(N,) SDF of a mug: cylinder shell with a floor, smooth rim, torus handle."""
    q = p + CUP_OFFSET
    outer = _capped_cylinder(q, CUP_R_OUT, -CUP_HALF_HEIGHT, CUP_HALF_HEIGHT)
    inner = _capped_cylinder(q, CUP_R_IN, CUP_FLOOR, CUP_HALF_HEIGHT + 1.0)
    body = _smax(outer, -inner, 0.03)
    h = q - HANDLE_CENTER
    torus = np.hypot(np.hypot(h[:, 0], h[:, 1]) - HANDLE_R, h[:, 2]) - HANDLE_r
    handle = np.maximum(torus, CUP_R_OUT - 0.05 - q[:, 0])  # only the part outside the wall
    return _smin(body, handle, 0.04)


def color_cup(p: np.ndarray) -> np.ndarray:
    """(N, 3): blue outside with white dots, cream inside, dark blue rim and handle."""
    q = p + CUP_OFFSET
    rho = np.hypot(q[:, 0], q[:, 2])
    phi = np.arctan2(q[:, 2], q[:, 0])
    # dots on a lattice in the unrolled (arc length, height) plane of the outer wall
    s = phi * CUP_R_OUT / DOT_SPACING
    t = q[:, 1] / DOT_SPACING
    row = np.floor(t + 0.5)
    s = s + 0.5 * (row % 2)  # staggered rows
    ds = (s - np.round(s)) * DOT_SPACING
    dt = (t - row) * DOT_SPACING
    dots = np.hypot(ds, dt) < DOT_RADIUS
    c = np.tile([0.12, 0.3, 0.65], (len(p), 1))
    c[dots] = [0.92, 0.92, 0.88]
    inside = (rho < 0.5 * (CUP_R_IN + CUP_R_OUT)) & (q[:, 1] > CUP_FLOOR - 0.06)
    c[inside] = [0.88, 0.8, 0.62]
    rim = q[:, 1] > CUP_HALF_HEIGHT - 0.04
    handle = rho > CUP_R_OUT + 0.02
    c[rim | handle] = [0.06, 0.12, 0.3]
    return c
