"""Undistortion of photos and masks onto their pinhole camera (layer 3, numpy + OpenCV).

COLMAP's SIMPLE_RADIAL / RADIAL / OPENCV / FULL_OPENCV models use OpenCV's distortion
polynomial. :func:`undistort` resamples an image so that it is what the *same* pinhole
camera (same fx, fy, cx, cy and size) would have seen without distortion; masks go
through the same map (nearest neighbour), so image, mask and camera stay consistent.
Pixels whose source lies outside the photo are black in the image and background in the
mask.
"""

from __future__ import annotations

import cv2
import numpy as np

from .camera import Camera


def _maps(cam: Camera, coeffs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    k = cam.K.copy()
    k[:2, 2] -= 0.5  # our corner-origin principal point -> OpenCV pixel-centre origin
    dist = np.asarray(coeffs, dtype=np.float64)
    return cv2.initUndistortRectifyMap(k, dist, None, k, (cam.width, cam.height), cv2.CV_32FC1)


def undistort(
    cam: Camera, coeffs: np.ndarray, image: np.ndarray, mask: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Undistort one view.

    Args:
        cam: the pinhole camera (intrinsics of the distorted COLMAP camera).
        coeffs: (4,) or (8,) OpenCV coefficients k1, k2, p1, p2[, k3, k4, k5, k6].
        image: (H, W, C) float photo.
        mask: (H, W) bool mask, or None.

    Returns:
        (image (H, W, C) float32, mask (H, W) bool or None) on the pinhole camera.
    """
    if image.shape[:2] != (cam.height, cam.width):
        raise ValueError(f"undistort: image {image.shape[:2]} does not match camera {cam.name}")
    mx, my = _maps(cam, coeffs)
    out = cv2.remap(image.astype(np.float32), mx, my, cv2.INTER_LINEAR, cv2.BORDER_CONSTANT)
    if out.ndim == 2:
        out = out[..., None]
    if mask is not None:
        m = cv2.remap(mask.astype(np.uint8), mx, my, cv2.INTER_NEAREST, cv2.BORDER_CONSTANT)
        mask = m.astype(bool)
    return out, mask
