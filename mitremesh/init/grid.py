"""Voxel grids for fusion and carving: layout, chunking, per-view projection, bounds.

A :class:`VoxelGrid` stores samples at voxel *centres*: voxel ``(i, j, k)`` sits at
``origin + voxel_size * (i, j, k)`` (axis 0 = world x). Work is done in slabs of whole
``i``-slices (:meth:`VoxelGrid.slabs`) so the temporaries of one step stay below
``chunk_voxels`` voxels whatever the grid size.

Projection exploits the regular layout: camera-space coordinates are affine in the voxel
index, so one slab costs three broadcast additions per coordinate instead of a matrix
product per voxel.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from ..config import ConfigError, InitConfig
from ..errors import InputError
from ..io.camera import Camera

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class VoxelGrid:
    """A regular grid of voxel centres.

    Attributes:
        origin: (3,) world position of the centre of voxel (0, 0, 0).
        voxel_size: voxel edge length in world units.
        shape: (NX, NY, NZ) voxel counts.
    """

    origin: np.ndarray
    voxel_size: float
    shape: tuple[int, int, int]

    @classmethod
    def from_bounds(cls, lo: np.ndarray, hi: np.ndarray, voxel_size: float) -> VoxelGrid:
        """The grid of voxels of edge ``voxel_size`` (world units) covering [lo, hi]."""
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        if lo.shape != (3,) or hi.shape != (3,) or not (hi > lo).all():
            raise InputError(f"grid bounds: expected lo < hi (3 values each), got {lo}, {hi}")
        if not voxel_size > 0:
            raise InputError(f"grid: voxel_size must be > 0, got {voxel_size}")
        shape = np.maximum(np.ceil((hi - lo) / voxel_size).astype(np.int64), 2)
        centre = 0.5 * (lo + hi)
        origin = centre - 0.5 * (shape - 1) * voxel_size
        return cls(origin, float(voxel_size), tuple(int(s) for s in shape))

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    @property
    def lo(self) -> np.ndarray:
        """(3,) lower corner of the covered box (outer faces of the first voxels)."""
        return self.origin - 0.5 * self.voxel_size

    @property
    def hi(self) -> np.ndarray:
        return self.origin + (np.asarray(self.shape) - 0.5) * self.voxel_size

    def slabs(self, chunk_voxels: int) -> Iterator[tuple[int, int]]:
        """Yield ``(i0, i1)`` slice ranges of at most ``chunk_voxels`` voxels (>= 1 slice)."""
        per_slice = self.shape[1] * self.shape[2]
        step = max(1, int(chunk_voxels) // per_slice)
        for i0 in range(0, self.shape[0], step):
            yield i0, min(self.shape[0], i0 + step)

    def points(self, i0: int = 0, i1: int | None = None) -> np.ndarray:
        """(N, 3) world positions of the voxel centres of slices ``i0:i1`` (C order)."""
        i1 = self.shape[0] if i1 is None else i1
        idx = np.stack(
            np.meshgrid(
                np.arange(i0, i1), np.arange(self.shape[1]), np.arange(self.shape[2]), indexing="ij"
            ),
            axis=-1,
        ).reshape(-1, 3)
        return self.origin + self.voxel_size * idx

    def to_index(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world points -> (N, 3) continuous voxel index coordinates."""
        return (np.asarray(points, dtype=np.float64) - self.origin) / self.voxel_size


def slab_camera_coords(
    grid: VoxelGrid, cam: Camera, i0: int, i1: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera-space coordinates of the voxel centres of slices ``i0:i1``.

    Returns:
        x, y, z: each (i1 - i0, NY, NZ) float32, OpenCV camera axes.
    """
    w2c = cam.w2c
    r, t = w2c[:3, :3], w2c[:3, 3]
    base = r @ grid.origin + t  # (3,)
    step = grid.voxel_size * r  # column a = camera-space step along grid axis a
    ii = np.arange(i0, i1, dtype=np.float64)
    jj = np.arange(grid.shape[1], dtype=np.float64)
    kk = np.arange(grid.shape[2], dtype=np.float64)
    out = []
    for c in range(3):
        a = (base[c] + step[c, 0] * ii).astype(np.float32)[:, None, None]
        b = (step[c, 1] * jj).astype(np.float32)[None, :, None]
        d = (step[c, 2] * kk).astype(np.float32)[None, None, :]
        out.append((a + b) + d)  # (a + b) is small; one full-size add after it
    return out[0], out[1], out[2]


def project_slab(
    grid: VoxelGrid, cam: Camera, i0: int, i1: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Project the voxel centres of slices ``i0:i1`` into ``cam`` (dense, no compaction).

    Returns:
        ok: (N,) bool, the voxel is in front of the near plane and projects into the image.
        u, v: (N,) float32 corner-origin pixel coordinates, clamped into the image (values
            where ``ok`` is false are meaningless but safe to sample with).
        z: (N,) float32 camera-space depth.
    """
    x, y, z = slab_camera_coords(grid, cam, i0, i1)
    x, y, z = x.reshape(-1), y.reshape(-1), z.reshape(-1)
    # max() keeps 1/z finite; voxels behind the camera fail the near test below.
    iz = np.reciprocal(np.maximum(z, np.float32(1e-12)))
    x *= iz
    x *= np.float32(cam.fx)
    x += np.float32(cam.cx)
    y *= iz
    y *= np.float32(cam.fy)
    y += np.float32(cam.cy)
    ok = z > np.float32(cam.near)
    ok &= x >= 0
    ok &= x < np.float32(cam.width)
    ok &= y >= 0
    ok &= y < np.float32(cam.height)
    # The largest float32 below width truncates to width - 1: every index stays inside.
    np.clip(x, 0, np.nextafter(np.float32(cam.width), np.float32(0)), out=x)
    np.clip(y, 0, np.nextafter(np.float32(cam.height), np.float32(0)), out=y)
    return ok, x, y, z


def pixel_index(u: np.ndarray, v: np.ndarray, cam: Camera) -> np.ndarray:
    """Flat row-major int32 index of the pixel containing each (u, v).

    The coordinates must lie inside the image, as :func:`project_slab` returns them.
    """
    return v.astype(np.int32) * np.int32(cam.width) + u.astype(np.int32)


def check_config(cfg: InitConfig) -> None:
    """Raise ConfigError for out-of-range InitConfig values (names the field)."""
    if not 0 < cfg.voxel_size <= 0.5:
        raise ConfigError(f"init.voxel_size must lie in (0, 0.5], got {cfg.voxel_size}")
    if not cfg.truncation >= 1:
        raise ConfigError(f"init.truncation must be >= 1 voxel, got {cfg.truncation}")
    if cfg.chunk_voxels < 1:
        raise ConfigError(f"init.chunk_voxels must be >= 1, got {cfg.chunk_voxels}")
    if not 0 <= cfg.min_component_fraction <= 1:
        raise ConfigError(
            f"init.min_component_fraction must lie in [0, 1], got {cfg.min_component_fraction}"
        )
    if not 0 <= cfg.hull_min_views <= 1:
        raise ConfigError(f"init.hull_min_views must lie in [0, 1], got {cfg.hull_min_views}")
    if cfg.color not in ("photos", "volume", "none"):
        raise ConfigError(f"init.color must be 'photos', 'volume' or 'none', got {cfg.color!r}")
    if cfg.gaussian_depth not in ("median", "expected"):
        raise ConfigError(
            f"init.gaussian_depth must be 'median' or 'expected', got {cfg.gaussian_depth!r}"
        )
    if not 0 <= cfg.gaussian_alpha < 1:
        raise ConfigError(f"init.gaussian_alpha must lie in [0, 1), got {cfg.gaussian_alpha}")
    if cfg.gaussian_spp < 1:
        raise ConfigError(f"init.gaussian_spp must be >= 1, got {cfg.gaussian_spp}")
    ds = cfg.depth_scale
    if ds is not None and not (ds > 0 and np.isfinite(ds)):
        raise ConfigError(f"init.depth_scale (--depth-scale) must be a number > 0, got {ds}")
    if cfg.bounds is not None:
        b = np.asarray(cfg.bounds, dtype=np.float64)
        if b.shape != (6,) or not np.isfinite(b).all() or not (b[3:] > b[:3]).all():
            raise ConfigError(
                f"init.bounds must be (x0, y0, z0, x1, y1, z1) with x0 < x1 etc., got {cfg.bounds}"
            )


def grid_for(lo: np.ndarray, hi: np.ndarray, cfg: InitConfig, pad: bool = True) -> VoxelGrid:
    """The grid over [lo, hi] (padded by ``cfg.padding``) with ``cfg.voxel_size``."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    if pad:
        margin = cfg.padding * (hi - lo).max()
        lo, hi = lo - margin, hi + margin
    extent = float((hi - lo).max())
    return VoxelGrid.from_bounds(lo, hi, cfg.voxel_size * extent)


def bounds_from_points(
    points: np.ndarray, weights: np.ndarray | None = None, quantile: float = 0.001
) -> tuple[np.ndarray, np.ndarray]:
    """Robust axis-aligned bounds of (N, 3) points (outer ``quantile`` trimmed per axis)."""
    pts = np.asarray(points, dtype=np.float64)
    if weights is not None:
        pts = pts[np.asarray(weights) > 0]
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < 4:
        raise InputError(f"cannot estimate grid bounds from {len(pts)} points")
    lo = np.quantile(pts, quantile, axis=0)
    hi = np.quantile(pts, 1 - quantile, axis=0)
    hi = np.maximum(hi, lo + 1e-6 * max(1.0, float(np.abs(pts).max())))
    return lo, hi


def bounds_from_cameras(cameras: Sequence[Camera]) -> tuple[np.ndarray, np.ndarray]:
    """A box around the region all cameras look at.

    The centre is the least-squares closest point to all optical axes; the half-size is the
    largest half-width of the field of view at that point's distance, so an object that
    fills any one view fits inside.
    """
    if len(cameras) < 2:
        raise InputError("cannot estimate grid bounds from fewer than 2 cameras; set bounds")
    a = np.zeros((3, 3))
    b = np.zeros(3)
    for cam in cameras:
        d = cam.forward / np.linalg.norm(cam.forward)
        p = np.eye(3) - np.outer(d, d)  # projector orthogonal to the axis
        a += p
        b += p @ cam.center
    centre = np.linalg.lstsq(a, b, rcond=None)[0]
    half = 0.0
    for cam in cameras:
        dist = float((centre - cam.center) @ cam.forward)
        if dist <= 0:
            continue
        tan = max(cam.width / 2 / cam.fx, cam.height / 2 / cam.fy)
        half = max(half, dist * tan)
    if half <= 0:
        raise InputError("cameras do not look at a common region; set init bounds explicitly")
    return centre - half, centre + half
