"""Geometry and image metrics (layer 3, numpy + scipy): Chamfer, F-score, PSNR, SSIM.

Chamfer distance compares two surfaces through area-weighted random samples of each:
*accuracy* is the mean distance from the samples of ``a`` (the reconstruction) to ``b`` (the
ground truth), *completeness* the mean distance from the samples of ``b`` to ``a``, and the
Chamfer distance is their mean. The distance to a mesh is the exact distance to its surface
(:func:`~mitremesh.geometry.distance_to_surface`), so identical meshes score 0; measured to
the other side's samples instead, two independent 100k-sample draws of the same generated
GT mesh already score 0.0047-0.0055 (band, bumpy, cup), the size of the refinement's whole
remaining error. Point sets can be given instead of meshes; then the points themselves are
the samples and the distance to them is the distance to the nearest point.

SSIM follows Wang et al. 2004 with an 11x11 Gaussian window (sigma 1.5) and constants
``C1 = (0.01 L)^2``, ``C2 = (0.03 L)^2``. Local statistics are computed with zero padding
("same" size output, as the 3DGS training loss and ``optimize.losses`` do), so
:func:`ssim_map` has the image's size. Colour images are handled channel by channel and
averaged.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import correlate1d
from scipy.spatial import cKDTree

from .geometry import bbox_diagonal, distance_to_surface, sample_surface
from .mesh import Mesh

SSIM_WINDOW = 11
SSIM_SIGMA = 1.5


# ---------------------------------------------------------------------------------------
# Chamfer distance and F-score
# ---------------------------------------------------------------------------------------


def surface_of(x) -> tuple[np.ndarray, np.ndarray] | None:
    """(positions, faces) of a mesh or ``(positions, faces)`` tuple; None for a point set."""
    if isinstance(x, Mesh):
        return x.positions, x.faces
    if isinstance(x, tuple) and len(x) == 2:
        return x
    return None


def surface_points(x, samples: int, seed: int, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Samples and reference positions of a surface, for Chamfer distances.

    Args:
        x: a :class:`~mitremesh.mesh.Mesh` or a ``(positions (V, 3), faces (F, 3))`` tuple
            (sampled ``samples`` times, area weighted, with ``seed``), or an (N, 3) point
            array (the points themselves are the samples).
        name: how error messages call ``x``.

    Returns:
        (samples (N, 3) float64, reference positions (V, 3): the vertices or the points).
    """
    surf = surface_of(x)
    if surf is not None:
        pos, faces = surf
        pos = np.asarray(pos, dtype=np.float64)
        faces = np.asarray(faces, dtype=np.int64)
        if len(faces) == 0:
            raise ValueError(f"chamfer: {name}: a mesh without faces cannot be sampled")
        return sample_surface(pos, faces, samples, seed)[0], pos
    pts = np.asarray(x, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise ValueError(
            f"chamfer: {name} must be a Mesh, a (positions, faces) tuple or a non-empty "
            f"(N, 3) point array, got shape {pts.shape}"
        )
    if not np.isfinite(pts).all():
        raise ValueError(f"chamfer: {name} contains NaN or inf points")
    return pts, pts


def nearest_distances(
    pa: np.ndarray, pb: np.ndarray, a=None, b=None, scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """(d_ab (Na,), d_ba (Nb,)): distance of each point of ``pa`` to ``b`` and back.

    ``a``/``b`` are what the samples came from: for a mesh (see :func:`surface_of`) the
    distance is to its surface (its positions times ``scale``, the unit factor the samples
    were multiplied by), otherwise to the nearest of the other side's points.
    """

    def dist(p, q, x):
        surf = surface_of(x)
        if surf is None:
            return cKDTree(q).query(p, k=1)[0]
        return distance_to_surface(p, np.asarray(surf[0], dtype=np.float64) * scale, surf[1])

    return dist(pa, pb, b), dist(pb, pa, a)


def capped_mean(
    d: np.ndarray, cap: float | None, mode: str = "clip", squared: bool = False
) -> float:
    """Mean of distances ``d`` (or of their squares), with outliers above ``cap`` clipped
    to it (``"clip"``) or left out (``"drop"``; ``cap`` itself when all are dropped)."""
    if mode not in ("clip", "drop"):
        raise ValueError(f"chamfer: cap_mode must be 'clip' or 'drop', got {mode!r}")
    if cap is not None:
        if mode == "clip":
            d = np.minimum(d, cap)
        else:
            d = d[d <= cap]
            if not len(d):
                return float(cap**2 if squared else cap)
    return float(np.mean(d**2) if squared else np.mean(d))


def precision_recall(d_ab: np.ndarray, d_ba: np.ndarray, threshold: float) -> dict[str, float]:
    """``precision``/``recall`` (fractions of the distances below ``threshold``), ``fscore``."""
    precision = float(np.mean(d_ab < threshold))
    recall = float(np.mean(d_ba < threshold))
    denom = precision + recall
    fscore = 2.0 * precision * recall / denom if denom > 0 else 0.0
    return {"precision": precision, "recall": recall, "fscore": fscore}


def chamfer(
    a,
    b,
    samples: int = 100_000,
    cap: float | None = None,
    threshold: float | None = None,
    seed: int = 0,
    cap_mode: str = "clip",
) -> dict[str, float]:
    """Symmetric Chamfer distance and F-score between two surfaces or point sets.

    Args:
        a: the reconstruction: a :class:`~mitremesh.mesh.Mesh`, a ``(positions (V, 3),
            faces (F, 3))`` tuple (both sampled area-weighted), or an (N, 3) point array.
        b: the ground truth, same kinds as ``a``.
        samples: surface samples drawn per mesh (ignored for point arrays).
        cap: distance cap; None = no cap. See ``cap_mode``.
        threshold: F-score distance threshold; None = 1% of ``b``'s bounding-box diagonal.
        seed: RNG seed of the surface sampling (``a`` uses ``seed``, ``b`` ``seed + 1``).
        cap_mode: ``"clip"`` replaces distances above ``cap`` by ``cap`` (bounded influence
            of outliers); ``"drop"`` leaves them out of the means (the DTU script's choice).

    Returns:
        dict with ``accuracy`` (mean distance a -> b), ``completeness`` (b -> a), ``mean``
        (their average, the Chamfer distance), ``precision``/``recall`` (fractions of a's /
        b's samples within ``threshold``), ``fscore``, ``threshold`` and ``cap`` (inf when
        None).
    """
    if samples <= 0:
        raise ValueError(f"chamfer: samples must be > 0, got {samples}")
    if cap is not None and not cap > 0:
        raise ValueError(f"chamfer: cap must be > 0 or None, got {cap}")
    if cap_mode not in ("clip", "drop"):
        raise ValueError(f"chamfer: cap_mode must be 'clip' or 'drop', got {cap_mode!r}")
    pa, _ = surface_points(a, samples, seed, "a")
    pb, b_ref = surface_points(b, samples, seed + 1, "b")
    if threshold is None:
        threshold = 0.01 * bbox_diagonal(b_ref)
    if not threshold > 0:
        raise ValueError(
            f"chamfer: threshold must be > 0, got {threshold} (the default is 1% of b's "
            "bounding-box diagonal; pass one explicitly for a degenerate b)"
        )
    d_ab, d_ba = nearest_distances(pa, pb, a, b)
    acc, comp = capped_mean(d_ab, cap, cap_mode), capped_mean(d_ba, cap, cap_mode)
    return {
        "accuracy": acc,
        "completeness": comp,
        "mean": 0.5 * (acc + comp),
        **precision_recall(d_ab, d_ba, threshold),
        "threshold": float(threshold),
        "cap": float(cap) if cap is not None else float("inf"),
    }


# ---------------------------------------------------------------------------------------
# Image metrics
# ---------------------------------------------------------------------------------------


def _check_images(img: np.ndarray, ref: np.ndarray, mask, fn: str):
    img = np.asarray(img, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    if img.shape != ref.shape or img.ndim not in (2, 3):
        raise ValueError(
            f"{fn}: img and ref must both be (H, W) or (H, W, C) of the same shape, got "
            f"{img.shape} and {ref.shape}"
        )
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != img.shape[:2]:
            raise ValueError(f"{fn}: mask must have shape {img.shape[:2]}, got {mask.shape}")
        mask = mask.astype(bool)
        if not mask.any():
            raise ValueError(f"{fn}: mask selects no pixel")
    return img, ref, mask


def psnr(
    img: np.ndarray, ref: np.ndarray, mask: np.ndarray | None = None, data_range: float = 1.0
) -> float:
    """Peak signal-to-noise ratio ``10 log10(L^2 / MSE)`` in dB.

    Args:
        img, ref: (H, W) or (H, W, C) images.
        mask: optional (H, W) bool; the MSE is taken over the selected pixels (all channels).
        data_range: L, the peak value (1 for images in [0, 1]).

    Returns:
        PSNR in dB; ``inf`` for identical images.
    """
    img, ref, mask = _check_images(img, ref, mask, "psnr")
    err = (img - ref) ** 2
    mse = float(err[mask].mean() if mask is not None else err.mean())
    if mse == 0.0:
        return float("inf")
    return float(10.0 * np.log10(data_range**2 / mse))


def gaussian_kernel1d(size: int = SSIM_WINDOW, sigma: float = SSIM_SIGMA) -> np.ndarray:
    """(size,) normalized 1-D Gaussian; the SSIM window is its outer product with itself."""
    if size < 1 or size % 2 == 0:
        raise ValueError(f"gaussian window size must be a positive odd number, got {size}")
    x = np.arange(size, dtype=np.float64) - size // 2
    g = np.exp(-(x**2) / (2.0 * sigma**2))
    return g / g.sum()


def gaussian_window(size: int = SSIM_WINDOW, sigma: float = SSIM_SIGMA) -> np.ndarray:
    """(size, size) normalized Gaussian SSIM window (sums to 1)."""
    g = gaussian_kernel1d(size, sigma)
    return np.outer(g, g)


def filter2d(x: np.ndarray, kernel1d: np.ndarray) -> np.ndarray:
    """Separable "same"-size filtering of (H, W) or (H, W, C) ``x`` with zero padding."""
    y = correlate1d(x, kernel1d, axis=0, mode="constant", cval=0.0)
    return correlate1d(y, kernel1d, axis=1, mode="constant", cval=0.0)


def _ssim_terms(img, ref, kernel, data_range):
    c1, c2 = (0.01 * data_range) ** 2, (0.03 * data_range) ** 2
    mu_x, mu_y = filter2d(img, kernel), filter2d(ref, kernel)
    s_xx, s_yy = filter2d(img * img, kernel), filter2d(ref * ref, kernel)
    s_xy = filter2d(img * ref, kernel)
    a1 = 2.0 * mu_x * mu_y + c1
    a2 = 2.0 * (s_xy - mu_x * mu_y) + c2
    b1 = mu_x**2 + mu_y**2 + c1
    b2 = (s_xx - mu_x**2) + (s_yy - mu_y**2) + c2
    return a1, a2, b1, b2


def ssim_map(
    img: np.ndarray,
    ref: np.ndarray,
    data_range: float = 1.0,
    size: int = SSIM_WINDOW,
    sigma: float = SSIM_SIGMA,
) -> np.ndarray:
    """Per-pixel SSIM, same shape as the input ((H, W) or (H, W, C), per channel)."""
    img, ref, _ = _check_images(img, ref, None, "ssim_map")
    a1, a2, b1, b2 = _ssim_terms(img, ref, gaussian_kernel1d(size, sigma), data_range)
    return (a1 * a2) / (b1 * b2)


def _pixel_weights(shape: tuple[int, ...], mask: np.ndarray | None) -> np.ndarray:
    """Weights of the SSIM mean: uniform over (selected pixels x channels), summing to 1."""
    w = np.ones(shape[:2]) if mask is None else mask.astype(np.float64)
    if len(shape) == 3:
        w = np.repeat(w[:, :, None], shape[2], axis=2)
    return w / w.sum()


def ssim(
    img: np.ndarray,
    ref: np.ndarray,
    mask: np.ndarray | None = None,
    data_range: float = 1.0,
) -> float:
    """Mean SSIM (11x11 Gaussian window, sigma 1.5), over the mask's pixels when given.

    Args:
        img, ref: (H, W) or (H, W, C) images.
        mask: optional (H, W) bool selecting the pixels whose SSIM values are averaged (the
            local statistics still use the whole image).
        data_range: L, the dynamic range of the images.
    """
    img, ref, mask = _check_images(img, ref, mask, "ssim")
    s = ssim_map(img, ref, data_range)
    return float((s * _pixel_weights(s.shape, mask)).sum())
