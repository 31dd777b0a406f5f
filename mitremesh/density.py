"""Texture density for texture-based edge length control (TELC, DESIGN §8), numpy only.

Per photo, the density of a pixel is the sum of the magnitudes of the 8 non-DC
coefficients of the 2-D DFT of its 3×3 grayscale neighbourhood. The 3-point DFT is
separable, so the 9 fixed complex kernels reduce to a horizontal and a vertical 3-tap
pass in real arithmetic; conjugate symmetry of a real patch halves the work again
(|F(k, l)| = |F(-k, -l)|). Per vertex, the density is averaged over the views where the
vertex is visible (bilinear lookup at its projection) and min–max normalized to [0, 1].
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .errors import InputError
from .io.camera import Camera

#: Rec. 709 luma weights used to turn RGB photos into grayscale: the primaries of sRGB and of
#: Mitsuba's RGB variants (its luminance() uses the same weights). The one luma of the project.
LUMA = np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)
_S = np.float32(np.sqrt(3.0) / 2.0)


def to_gray(image: np.ndarray) -> np.ndarray:
    """(H, W) float32 grayscale of an (H, W), (H, W, 1), (H, W, 3) or (H, W, 4) image."""
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim == 2:
        return img.astype(np.float32, copy=False)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        return img[:, :, :3].astype(np.float32, copy=False) @ LUMA
    raise InputError(f"image: expected shape (H, W) or (H, W, 1|3|4), got {img.shape}")


def density_map(gray: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Texture density of every pixel.

    Args:
        gray: (H, W) grayscale image (colour images are converted with :func:`to_gray`).
        mask: (H, W) bool foreground, or None. Pixels whose 3×3 patch leaves the mask get
            density 0, so the silhouette itself does not count as texture.

    Returns:
        (H, W) float32: sum of the 8 non-DC 3×3 DFT magnitudes (image borders use edge
        replication).
    """
    g = to_gray(gray)
    H, W = g.shape  # noqa: N806
    p = np.pad(g, 1, mode="edge")  # (H+2, W+2)
    x0, x1, x2 = p[:, :-2], p[:, 1:-1], p[:, 2:]  # horizontal taps, (H+2, W)
    a = x0 + x1 + x2  # k = 0 (real)
    r = x0 - 0.5 * (x1 + x2)  # k = 1: r + i·q
    q = _S * (x2 - x1)

    def rows(z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return z[:-2], z[1:-1], z[2:]

    a0, a1, a2 = rows(a)
    # (l, k) = (1, 0): vertical DFT of the real k = 0 row sums
    out = np.hypot(a0 - 0.5 * (a1 + a2), _S * (a2 - a1))
    del a, a0, a1, a2  # free temporaries early: peak memory is a few image copies
    r0, r1, r2 = rows(r)
    q0, q1, q2 = rows(q)
    # (0, 1): plain vertical sum of the k = 1 coefficients
    out += np.hypot(r0 + r1 + r2, q0 + q1 + q2)
    # (1, 1) and (1, 2) = conj pairs of (2, 2) and (2, 1): z0 + w z1 + w^2 z2
    pp = r0 - 0.5 * (r1 + r2)
    uu = _S * (r1 - r2)
    del r, r0, r1, r2
    qq = _S * (q1 - q2)
    tt = q0 - 0.5 * (q1 + q2)
    del q, q0, q1, q2
    out += np.hypot(pp + qq, tt - uu)
    out += np.hypot(pp - qq, tt + uu)
    out *= 2.0
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != (H, W):
            raise InputError(f"mask: expected shape {(H, W)} like the image, got {m.shape}")
        mp = np.pad(m, 1, mode="edge")
        inner = np.ones((H, W), dtype=bool)
        for dy in range(3):
            for dx in range(3):
                inner &= mp[dy : dy + H, dx : dx + W]
        out[~inner] = 0.0
    return out.astype(np.float32, copy=False)


def box_filter(image: np.ndarray, radius: int) -> np.ndarray:
    """(H, W) mean over the (2r+1)² box around each pixel (edge replication), O(HW)."""
    img = np.asarray(image, dtype=np.float64)
    if radius <= 0:
        return img
    r = int(radius)
    p = np.pad(img, r, mode="edge")
    c = np.zeros((p.shape[0] + 1, p.shape[1] + 1))
    np.cumsum(np.cumsum(p, axis=0), axis=1, out=c[1:, 1:])
    H, W = img.shape  # noqa: N806
    k = 2 * r + 1
    s = c[k : k + H, k : k + W] - c[:H, k : k + W] - c[k : k + H, :W] + c[:H, :W]
    return s / (k * k)


def sample_bilinear(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear lookup at corner-origin pixel coordinates (pixel i has centre i + 0.5).

    Args:
        image: (H, W) map or (H, W, C) image.
        uv: (N, 2) coordinates (x right, y down); outside points clamp to the border.

    Returns:
        (N,) or (N, C) values (see :func:`sample_bilinear_xy`).
    """
    return sample_bilinear_xy(image, uv[:, 0], uv[:, 1])


def sample_bilinear_xy(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """:func:`sample_bilinear` at coordinates ``u`` (N,) (x right) and ``v`` (N,) (y down).

    Computed in the image's precision: float32 for a float32 image, else float64.

    Returns:
        (N,) or (N, C) samples.
    """
    img = np.asarray(image)
    if img.dtype != np.float32:
        img = img.astype(np.float64)
    ft = img.dtype.type
    h, w = img.shape[:2]
    flat = img.reshape(h * w, -1) if img.ndim == 3 else img.reshape(-1)
    x = np.clip(np.asarray(u, dtype=ft) - ft(0.5), 0, max(w - 1, 0))
    y = np.clip(np.asarray(v, dtype=ft) - ft(0.5), 0, max(h - 1, 0))
    x0 = np.minimum(x.astype(np.int64), max(w - 2, 0))
    y0 = np.minimum(y.astype(np.int64), max(h - 2, 0))
    fx = x - x0.astype(ft)
    fy = y - y0.astype(ft)
    dx, dy = int(w > 1), w * int(h > 1)
    base = y0 * w + x0
    if img.ndim == 3:
        fx, fy = fx[:, None], fy[:, None]
    top = np.take(flat, base, axis=0)
    top += (np.take(flat, base + dx, axis=0) - top) * fx
    base += dy
    bot = np.take(flat, base, axis=0)
    bot += (np.take(flat, base + dx, axis=0) - bot) * fx
    top += (bot - top) * fy
    return top


def normalize_density(values: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """Min–max normalize (V,) values to [0, 1] over ``valid`` (others become 0)."""
    v = np.asarray(values, dtype=np.float64)
    valid = np.ones(v.shape, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    out = np.zeros_like(v)
    if not valid.any():
        return out
    lo, hi = v[valid].min(), v[valid].max()
    if hi > lo:
        out[valid] = (v[valid] - lo) / (hi - lo)
    return out


def vertex_density(
    positions: np.ndarray,
    cameras: Sequence[Camera],
    maps: Sequence[np.ndarray],
    visible: Sequence[np.ndarray],
    *,
    enabled: bool = True,
    normalize: bool = True,
    radius: int = 0,
    normals: np.ndarray | None = None,
) -> np.ndarray:
    """Back-project per-image density maps onto the vertices.

    Args:
        positions: (V, 3) vertex positions.
        cameras: one camera per map.
        maps: (H, W) density maps (:func:`density_map`), each of its camera's size.
        visible: (V,) bool per view, computed by the caller (e.g. the renderer's
            ``visibility(view)``); vertices projecting outside the image or behind the
            camera are skipped as well.
        enabled: False returns f ≡ 0 (the TELC ablation).
        normalize: min–max normalize to [0, 1] over the vertices seen at least once.
        radius: box-filter radius in pixels applied to each map before the lookup
            (0 = the plain per-pixel density); lets sparse vertices see nearby texture.
        normals: (V, 3) unit vertex normals, or None. When given, a view's lookup is
            multiplied by c = cos(normal, direction to the camera), undoing the
            foreshortening that makes a grazing view see a surface's texture 1/c times
            denser, and the views are averaged with weights c, so squarely seen views
            count most; views with c <= 0 (facing away) are skipped.

    Returns:
        (V,) float64 density f; vertices seen by no view get 0.

    Raises:
        InputError: when the counts or shapes of cameras, maps and masks disagree.
    """
    P = np.asarray(positions, dtype=np.float64)  # noqa: N806
    if P.ndim != 2 or P.shape[1] != 3:
        raise InputError(f"positions: expected shape (V, 3), got {P.shape}")
    V = P.shape[0]  # noqa: N806
    if not enabled:
        return np.zeros(V)
    if not len(cameras) == len(maps) == len(visible):
        raise InputError(
            f"vertex_density: got {len(cameras)} cameras, {len(maps)} maps and "
            f"{len(visible)} visibility masks; expected one of each per view"
        )
    N = None if normals is None else np.asarray(normals, dtype=np.float64)  # noqa: N806
    if N is not None and N.shape != (V, 3):
        raise InputError(f"normals: expected shape ({V}, 3) like the positions, got {N.shape}")
    total = np.zeros(V)
    count = np.zeros(V)
    for i, (cam, dmap, vis) in enumerate(zip(cameras, maps, visible)):
        dmap = np.asarray(dmap)
        if dmap.shape != (cam.height, cam.width):
            raise InputError(
                f"density map {i}: expected shape {(cam.height, cam.width)} of camera "
                f"{cam.name!r}, got {dmap.shape}"
            )
        vis = np.asarray(vis, dtype=bool)
        if vis.shape != (V,):
            raise InputError(f"visible[{i}]: expected shape ({V},), got {vis.shape}")
        uv, z = cam.project(P)
        ok = vis & (z > 0) & (uv[:, 0] >= 0) & (uv[:, 1] >= 0)
        ok &= (uv[:, 0] < cam.width) & (uv[:, 1] < cam.height)
        weight = 1.0
        if N is not None:
            to_cam = cam.center[None, :] - P
            cos = np.einsum("ij,ij->i", N, to_cam) / np.maximum(
                np.linalg.norm(to_cam, axis=1), 1e-30
            )
            ok &= cos > 0
        idx = np.flatnonzero(ok)
        if N is not None:
            weight = cos[idx]
        lookup = box_filter(dmap, radius) if radius > 0 else dmap  # no float64 copy at r = 0
        total[idx] += weight * weight * sample_bilinear(lookup, uv[idx])
        count[idx] += weight
    seen = count > 0
    mean = np.where(seen, total / np.where(seen, count, 1.0), 0.0)
    return normalize_density(mean, seen) if normalize else mean
