"""Image losses with analytic gradients (numpy), DESIGN §7.

Each loss returns ``(value, grad)`` where ``grad`` has the shape of the rendered image, so
the renderer can push it back through Mitsuba. Filtering uses OpenCV's separable filter
with zero padding, whose adjoint is the same filter, so the SSIM gradient is exact.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..metrics import gaussian_kernel1d

SSIM_C1 = 0.01**2
SSIM_C2 = 0.03**2


_KERNEL = gaussian_kernel1d().astype(np.float32)  # the SSIM window of metrics.ssim


def _blur(img: np.ndarray) -> np.ndarray:
    """Gaussian filter of an (H, W) or (H, W, C) float32 image, zero padding."""
    out = cv2.sepFilter2D(
        np.ascontiguousarray(img, dtype=np.float32),
        -1,
        _KERNEL,
        _KERNEL,
        borderType=cv2.BORDER_CONSTANT,
    )
    return out.reshape(img.shape)


def _weights(shape: tuple[int, ...], mask: np.ndarray | None) -> tuple[np.ndarray, float]:
    """Per-pixel weights (H, W, 1) of a mean over the masked pixels and their count."""
    h, w = shape[:2]
    if mask is None:
        m = np.ones((h, w, 1), np.float32)
    else:
        m = np.asarray(mask, np.float32).reshape(h, w, 1)
    n = float(m.sum()) * (shape[2] if len(shape) == 3 else 1)
    return m, max(n, 1.0)


def l1_loss(img: np.ndarray, ref: np.ndarray, mask: np.ndarray | None = None):
    """Mean absolute error over the masked pixels and channels.

    Args:
        img, ref: (H, W, C) float images. mask: (H, W) bool/float or None.
    """
    m, n = _weights(img.shape, mask)
    diff = img - ref
    value = float((np.abs(diff) * m).sum() / n)
    grad = (np.sign(diff) * m / n).astype(np.float32)
    return value, grad


def ssim_loss(img: np.ndarray, ref: np.ndarray, mask: np.ndarray | None = None):
    """1 - mean SSIM (11×11 Gaussian window, σ 1.5) over the masked pixels, with gradient.

    Args:
        img: (H, W, C) rendered image (the gradient is taken w.r.t. it).
        ref: (H, W, C) reference photo. mask: (H, W) or None.
    """
    x = np.asarray(img, np.float32)
    y = np.asarray(ref, np.float32)
    mx, my = _blur(x), _blur(y)
    pxx, pyy, pxy = _blur(x * x), _blur(y * y), _blur(x * y)
    sxx, syy, sxy = pxx - mx * mx, pyy - my * my, pxy - mx * my
    a1, a2 = 2 * mx * my + SSIM_C1, 2 * sxy + SSIM_C2
    b1, b2 = mx * mx + my * my + SSIM_C1, sxx + syy + SSIM_C2
    s = (a1 * a2) / (b1 * b2)
    m, n = _weights(x.shape, mask)
    value = 1.0 - float((s * m).sum() / n)
    w = -m / n  # d(1 - mean S)/dS
    # partials of S w.r.t. the intermediate variables (mu_x, sigma_x^2, sigma_xy)
    d_sxx = -s / b2
    d_sxy = 2 * s / a2
    d_mx = s * (2 * my / a1 - 2 * mx / b1) + d_sxx * (-2 * mx) + d_sxy * (-my)
    grad = _blur(w * d_mx) + 2 * x * _blur(w * d_sxx) + y * _blur(w * d_sxy)
    return value, grad.astype(np.float32)


def rgb_loss(img: np.ndarray, ref: np.ndarray, mask: np.ndarray | None, ssim_weight: float):
    """(1 - w)·L1 + w·(1 - SSIM) with gradient."""
    v1, g1 = l1_loss(img, ref, mask)
    if ssim_weight <= 0:
        return v1, g1
    v2, g2 = ssim_loss(img, ref, mask)
    return (1 - ssim_weight) * v1 + ssim_weight * v2, (1 - ssim_weight) * g1 + ssim_weight * g2


def masked_l1(img: np.ndarray, ref: np.ndarray, valid: np.ndarray):
    """Mean |img - ref| over pixels where ``valid`` (H, W) holds; img/ref (H, W) or (H, W, C)."""
    if img.ndim == 2:
        v, g = l1_loss(img[..., None], ref[..., None], valid)
        return v, g[..., 0]
    return l1_loss(img, ref, valid)
