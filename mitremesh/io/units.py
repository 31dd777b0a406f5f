"""Scene units: the size of a capture in its own (arbitrary) units (layer 3, numpy only).

COLMAP reconstructions come in whatever unit the reconstruction chose (often the first
baseline = 1), DTU in millimetres, DTC in metres. mitremesh keeps the scene in its own
units and makes every setting scale-free instead of normalizing: edge limits, voxel sizes,
depth and Laplacian losses are fractions of the mesh's bounding-box diagonal or of the
grid (see :mod:`mitremesh.config`); the only absolute lengths a loader has to choose are
the cameras' clip distances, which :func:`clip_range` derives from :func:`scene_scale`.

:func:`scene_scale` is the median distance from the camera centres to the object centre:
the median of the sparse points when a capture has them (COLMAP ``points3D``), else the
point nearest to all optical axes (least squares; cameras of an object capture look at it),
else the centroid of the centres. ``mitremesh inspect`` prints it.
"""

from __future__ import annotations

import numpy as np

#: clip distances as multiples of the scene scale (camera-object distance)
NEAR_FRACTION = 1e-3
FAR_MULTIPLE = 1e3


def axes_center(centers: np.ndarray, forwards: np.ndarray) -> np.ndarray | None:
    """(3,) least-squares point nearest to the lines ``centers + s·forwards``, or None.

    None when the axes are (nearly) parallel, e.g. a forward-facing capture.
    """
    d = forwards / np.linalg.norm(forwards, axis=1, keepdims=True)  # (N, 3)
    proj = np.eye(3)[None] - d[:, :, None] * d[:, None, :]  # (N, 3, 3) I - d dᵀ
    a, b = proj.sum(axis=0), np.einsum("nij,nj->i", proj, centers)
    if np.linalg.cond(a) > 1e6:
        return None
    return np.linalg.solve(a, b)


def scene_scale(
    centers: np.ndarray, points: np.ndarray | None = None, forwards: np.ndarray | None = None
) -> tuple[np.ndarray, float]:
    """(object centre (3,), scale) of a capture in its own units (see the module doc).

    Args:
        centers: (N, 3) camera centres.
        points: (M, 3) sparse scene points, or None / empty.
        forwards: (N, 3) viewing directions (used when there are no points).
    """
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    if not len(centers):
        raise ValueError("scene_scale: no cameras")
    center = None
    if points is not None and len(points):
        center = np.median(np.asarray(points, dtype=np.float64), axis=0)
    elif forwards is not None and len(centers) > 1:
        center = axes_center(centers, np.asarray(forwards, dtype=np.float64))
    if center is None:
        center = centers.mean(axis=0)
    dist = np.linalg.norm(centers - center, axis=1)
    scale = float(np.median(dist))
    if not scale > 0:  # one camera on the centre: fall back to the spread of the points
        spread = np.ptp(points, axis=0) if points is not None and len(points) else np.ones(3)
        scale = float(np.linalg.norm(spread)) or 1.0
    return center, scale


def clip_range(scale: float) -> tuple[float, float]:
    """(near, far) clip distances for a scene of this scale."""
    return NEAR_FRACTION * scale, FAR_MULTIPLE * scale
