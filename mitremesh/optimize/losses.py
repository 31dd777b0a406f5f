"""Image losses with analytic gradients (numpy), DESIGN §7.

Each loss returns ``(value, grad)`` where ``grad`` has the shape of the rendered image, so
the renderer can push it back through Mitsuba. Filtering uses OpenCV's separable filter
with zero padding, whose adjoint is the same filter, so the SSIM gradient is exact.

With a mask, the work is done on the mask's bounding box only, widened by the window
radius: a masked pixel's SSIM reads pixels at most that far away and its gradient reaches
no farther, so the crop changes neither value nor gradient (zero outside). All arithmetic
is float32.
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


def mask_box(mask: np.ndarray | None, shape: tuple[int, ...], margin: int = 0):
    """(rows, cols) slices of the bounding box of ``mask`` (H, W) widened by ``margin``
    pixels and clipped to the image; the whole image when ``mask`` is None or empty."""
    h, w = shape[:2]
    if mask is None:
        return slice(0, h), slice(0, w)
    m = np.asarray(mask).reshape(h, w)
    rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
    if len(rows) == 0:
        return slice(0, h), slice(0, w)
    return (
        slice(max(rows[0] - margin, 0), min(rows[-1] + 1 + margin, h)),
        slice(max(cols[0] - margin, 0), min(cols[-1] + 1 + margin, w)),
    )


def _uncrop(grad: np.ndarray, shape: tuple[int, ...], box) -> np.ndarray:
    """``grad`` of the crop ``box`` placed into a zero float32 array of ``shape``."""
    if grad.shape == tuple(shape):
        return grad
    full = np.zeros(shape, grad.dtype)
    full[box] = grad
    return full


def l1_loss(img: np.ndarray, ref: np.ndarray, mask: np.ndarray | None = None):
    """Mean absolute error over the masked pixels and channels.

    Args:
        img, ref: (H, W, C) float images. mask: (H, W) bool/float or None.
    """
    box = mask_box(mask, img.shape)
    diff = np.asarray(img[box]) - np.asarray(ref[box])  # float32 for renders
    m, n = _weights(diff.shape, None if mask is None else np.asarray(mask)[box])
    value = float(np.abs(diff).sum(axis=2).ravel() @ m.ravel() / n)
    grad = np.sign(diff, out=diff)
    grad *= m
    grad /= n
    return value, _uncrop(grad, img.shape, box)


def ssim_loss(img: np.ndarray, ref: np.ndarray, mask: np.ndarray | None = None):
    """1 - mean SSIM (11×11 Gaussian window, σ 1.5) over the masked pixels, with gradient.

    Args:
        img: (H, W, C) rendered image (the gradient is taken w.r.t. it).
        ref: (H, W, C) reference photo. mask: (H, W) or None.
    """
    box = mask_box(mask, img.shape, len(_KERNEL) // 2)
    x = np.asarray(img[box], np.float32)
    y = np.asarray(ref[box], np.float32)
    m, n = _weights(x.shape, None if mask is None else np.asarray(mask)[box])
    mx, my = _blur(x), _blur(y)
    mxy = mx * my
    mx2, my2 = mx * mx, my * my
    a1 = 2 * mxy + SSIM_C1
    a2 = _blur(x * y)
    a2 -= mxy
    a2 *= 2
    a2 += SSIM_C2  # 2 sigma_xy + C2
    b1 = mx2 + my2 + SSIM_C1
    b2 = _blur(x * x) + _blur(y * y)
    b2 -= mx2
    b2 -= my2
    b2 += SSIM_C2  # sigma_x^2 + sigma_y^2 + C2
    del mxy, mx2, my2
    s = a1 * a2
    s /= b1 * b2
    value = 1.0 - float(s.sum(axis=2).ravel() @ m.ravel() / n)
    # dS/d(sigma_x^2) = -S/b2 =: -t, dS/d(sigma_xy) = 2 S/a2 =: 2u,
    # dS/d(mu_x) = 2 S (mu_y/a1 - mu_x/b1) + 2 mu_x t - 2 mu_y u; the loss weight is -m/n
    t = np.divide(s, b2, out=b2)
    u = np.divide(s, a2, out=a2)
    d_mx = np.divide(my, a1, out=a1)
    d_mx -= np.divide(mx, b1, out=b1)
    d_mx *= s
    d_mx += mx * t
    d_mx -= my * u
    d_mx *= 2 * m
    t *= m
    u *= m
    grad = _blur(d_mx)
    grad -= 2 * x * _blur(t)
    grad += 2 * y * _blur(u)
    grad *= np.float32(-1.0 / n)
    return value, _uncrop(grad, img.shape, box)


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
