"""Depth-map files and back-projection (layer 3, numpy only).

A depth map is an (H, W) array of **camera-space z** in scene units; 0, negative, inf, NaN
or values >= :data:`BACKGROUND_DEPTH` (DTC writes 1e10 for the background) mean "no depth".
Files: ``.npy`` (2-D, or 3-D with the depth in channel 0) or a float ``.exr``/``.tif``
image (channel 0). Integer maps (16-bit millimetres) are read only with an explicit scale
(``--depth-scale``, scene units per stored value): a unit is not guessed. How a folder's
files are matched to views is described in :mod:`mitremesh.init.from_depth`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import FormatError
from .camera import Camera

DEPTH_SUFFIXES = (".npy", ".exr", ".tif", ".tiff")
#: depth values at or above this mean "no depth" (DTC's background is 1e10)
BACKGROUND_DEPTH = 1e9


def read_depth(path: str | Path, scale: float | None = None) -> np.ndarray:
    """(H, W) float32 depth map from a .npy, .exr or .tif file (channel 0 of multi-channel maps).

    Args:
        path: the file.
        scale: scene units per stored value (``--depth-scale``; 0.001 reads millimetres
            into a scene in metres). None: the values are scene units, which integer maps
            (16-bit millimetres of depth sensors) cannot be, so they are refused.

    Raises:
        FormatError: unreadable, not (H, W), or integer values without ``scale``.
    """
    path = Path(path)
    if path.suffix == ".npy":
        try:
            d = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as e:
            raise FormatError(f"{path}: not a readable .npy array ({e})") from None
    elif path.suffix in (".exr", ".tif", ".tiff"):
        from .images import read_raw  # imports cv2: only when such a file is read

        d = read_raw(path)
    else:
        raise FormatError(f"{path}: unsupported depth file type; expected {DEPTH_SUFFIXES}")
    if d.ndim == 3:
        d = d[..., 0]
    if d.ndim != 2 or not np.issubdtype(d.dtype, np.number):
        raise FormatError(f"{path}: depth must be an (H, W) numeric array, got {d.shape} {d.dtype}")
    if np.issubdtype(d.dtype, np.integer) and scale is None:
        raise FormatError(
            f"{path}: integer depth ({d.dtype}) has no unit; expected float camera-space z in "
            "scene units, or give --depth-scale S, the scene units per stored value (e.g. "
            "0.001 for millimetres in a scene in metres)"
        )
    d = d.astype(np.float32)
    d[d >= BACKGROUND_DEPTH] = 0.0  # background marker -> no depth
    return d if scale is None else d * np.float32(scale)


def fit_to_camera(depth: np.ndarray, cam: Camera, source: str) -> np.ndarray:
    """Resize ``depth`` to the camera's image size when only the scale differs."""
    h, w = depth.shape
    if (h, w) == (cam.height, cam.width):
        return depth
    if abs(w / cam.width - h / cam.height) > 0.02 * (w / cam.width):
        raise FormatError(
            f"{source}: depth map is {w}x{h} but view {cam.name!r} is "
            f"{cam.width}x{cam.height} (different aspect ratio)"
        )
    import cv2

    return cv2.resize(depth, (cam.width, cam.height), interpolation=cv2.INTER_NEAREST)


def unproject(cam: Camera, z: np.ndarray, flat_index: np.ndarray) -> np.ndarray:
    """(N, 3) world points at camera-space depth ``z`` through pixel centres ``flat_index``."""
    j, i = np.divmod(np.asarray(flat_index, dtype=np.int64), cam.width)
    x = (i + 0.5 - cam.cx) / cam.fx * z
    y = (j + 0.5 - cam.cy) / cam.fy * z
    pc = np.stack([x, y, np.asarray(z, dtype=np.float64)], axis=1)
    return pc @ cam.c2w[:3, :3].T + cam.c2w[:3, 3]


def backproject(
    cameras: Sequence[Camera],
    depths: Sequence[np.ndarray],
    masks: Sequence[np.ndarray | None] | None = None,
    max_points: int = 200_000,
    seed: int = 0,
) -> np.ndarray:
    """(N, 3) world points of the valid (and masked-in) pixels of z-depth maps, subsampled.

    Args:
        cameras: one camera per map (its width/height match the map).
        depths: (H, W) camera-space z maps (<= 0 where there is none; see module doc).
        masks: (H, W) bool foreground per map, or None entries / None for none.
        max_points: total point budget, split evenly over the maps.
        seed: seed of the subsampling.
    """
    per_view = max(1, max_points // max(1, len(depths)))
    rng = np.random.default_rng(seed)
    out = []
    for k, (cam, depth) in enumerate(zip(cameras, depths)):
        ok = np.isfinite(depth) & (depth > 0)
        if masks is not None and masks[k] is not None:
            ok &= masks[k]
        idx = np.flatnonzero(ok)
        if idx.size > per_view:
            idx = rng.choice(idx, per_view, replace=False)
        out.append(unproject(cam, depth.reshape(-1)[idx], idx))
    return np.concatenate(out) if out else np.zeros((0, 3))
