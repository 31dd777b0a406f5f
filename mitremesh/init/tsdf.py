"""Truncated signed distance fusion of z-depth maps (vectorized numpy, chunked).

For every voxel and view the voxel centre is projected into the view's depth map; with
``sdf = depth(pixel) - z(voxel)`` (positive in front of the surface) the view contributes

- ``min(sdf / trunc, 1)`` when the pixel has a depth and ``sdf >= -trunc`` (voxels further
  behind the surface are occluded and left alone),
- ``+1`` (free space) when the pixel lies outside the view's mask, or, without a mask, when
  the pixel has no depth and ``carve_missing_depth`` is set,

and the volume keeps the running mean of those values and the observation count. A voxel
that lies inside some view's frustum but that no view updated is occluded everywhere: the
extraction treats it as inside (space carving: what was never seen empty is solid), so
surfaces close behind what the cameras saw; voxels outside every frustum are unknown and
produce no surface. Colours, when fused, are the mean photo colour over the views that saw
the voxel within the truncation band (``|sdf| < trunc``).

The grid is processed in slabs of ``cfg.chunk_voxels`` voxels, so the temporaries stay
bounded; the result volumes themselves take 8 bytes per voxel (16 more with colour).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from ..errors import InputError
from ..io.camera import Camera
from ..io.depth import backproject
from .grid import VoxelGrid, pixel_index, project_slab

log = logging.getLogger(__name__)


@dataclass
class DepthFrame:
    """One view's fusion input.

    Attributes:
        camera: the view's camera; its width/height match the maps.
        depth: (H, W) camera-space z; 0, inf or NaN where nothing was measured.
        mask: (H, W) bool foreground mask, or None.
        image: (H, W, 3) colours in [0, 1] for colour fusion, or None.
    """

    camera: Camera
    depth: np.ndarray
    mask: np.ndarray | None = None
    image: np.ndarray | None = None

    def __post_init__(self) -> None:
        hw = (self.camera.height, self.camera.width)
        name = self.camera.name or "view"
        depth = np.asarray(self.depth, dtype=np.float32)
        if depth.shape != hw:
            raise InputError(f"{name}: depth map has shape {depth.shape}, expected (H, W)={hw}")
        depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.float32(0))
        self.depth = np.ascontiguousarray(depth)
        if self.mask is not None:
            mask = np.asarray(self.mask).astype(bool)
            if mask.shape != hw:
                raise InputError(f"{name}: mask has shape {mask.shape}, expected {hw}")
            self.mask = np.ascontiguousarray(mask)
        if self.image is not None:
            img = np.asarray(self.image, dtype=np.float32)
            if img.shape[:2] != hw or img.ndim != 3 or img.shape[2] < 3:
                raise InputError(f"{name}: image has shape {img.shape}, expected {hw + (3,)}")
            self.image = np.ascontiguousarray(img[..., :3])


@dataclass
class TSDFVolume:
    """Fused volume.

    Attributes:
        grid: the voxel layout.
        tsdf: (NX, NY, NZ) float32 mean truncated SDF in [-1, 1] (positive outside).
        weight: (NX, NY, NZ) float32 number of observations (0 = never seen).
        in_view: (NX, NY, NZ) bool, inside the frustum of at least one view.
        color: (NX, NY, NZ, 3) float32 mean colour, or None when not fused.
        color_weight: (NX, NY, NZ) float32 colour observations, or None.
        truncation: truncation distance in world units.
    """

    grid: VoxelGrid
    tsdf: np.ndarray
    weight: np.ndarray
    in_view: np.ndarray
    color: np.ndarray | None
    color_weight: np.ndarray | None
    truncation: float

    @property
    def nbytes(self) -> int:
        arrays = [self.tsdf, self.weight, self.in_view, self.color, self.color_weight]
        return int(sum(a.nbytes for a in arrays if a is not None))


def fuse_tsdf(
    frames: Sequence[DepthFrame],
    grid: VoxelGrid,
    truncation_voxels: float = 4.0,
    fuse_color: bool = False,
    carve_missing_depth: bool = True,
    chunk_voxels: int = 1 << 17,
    progress: bool = False,
) -> TSDFVolume:
    """Fuse depth maps into a TSDF over ``grid``.

    Args:
        frames: the views (cameras, z-depth, optional masks and images).
        grid: voxel layout.
        truncation_voxels: truncation distance in voxels.
        fuse_color: also average the frames' images into a colour volume.
        carve_missing_depth: without a mask, pixels without depth carve free space.
        chunk_voxels: voxels per slab (bounds temporary memory).
        progress: show a tqdm bar over slabs.

    Returns:
        The fused :class:`TSDFVolume`.
    """
    if not frames:
        raise InputError("TSDF fusion needs at least one depth frame")
    if fuse_color and any(f.image is None for f in frames):
        raise InputError("colour fusion needs an image for every depth frame")
    trunc = float(truncation_voxels) * grid.voxel_size
    tsdf = np.zeros(grid.shape, dtype=np.float32)
    weight = np.zeros(grid.shape, dtype=np.float32)
    in_view = np.zeros(grid.shape, dtype=bool)
    color = np.zeros(grid.shape + (3,), dtype=np.float32) if fuse_color else None
    cweight = np.zeros(grid.shape, dtype=np.float32) if fuse_color else None
    flat = [_flat_maps(f) for f in frames]
    slabs = list(grid.slabs(chunk_voxels))
    for i0, i1 in tqdm(slabs, desc="tsdf", disable=not progress, leave=False):
        t_s = tsdf[i0:i1].reshape(-1)  # views into the volumes
        w_s = weight[i0:i1].reshape(-1)
        v_s = in_view[i0:i1].reshape(-1)
        c_s = color[i0:i1].reshape(-1, 3) if fuse_color else None
        cw_s = cweight[i0:i1].reshape(-1) if fuse_color else None
        for frame, (depth, mask, image) in zip(frames, flat):
            _fuse_view(
                grid, frame.camera, i0, i1, depth, mask, image, trunc,
                carve_missing_depth, t_s, w_s, v_s, c_s, cw_s,
            )  # fmt: skip
    if fuse_color:
        seen = cweight > 0
        color[seen] /= cweight[seen][:, None]
    log.debug(
        "tsdf %s voxels (%.1f MB), %.1f%% observed",
        grid.shape,
        (tsdf.nbytes + weight.nbytes) / 1e6,
        100.0 * float((weight > 0).mean()),
    )
    return TSDFVolume(grid, tsdf, weight, in_view, color, cweight, trunc)


def _flat_maps(frame: DepthFrame):
    depth = frame.depth.reshape(-1)
    mask = None if frame.mask is None else frame.mask.reshape(-1)
    image = None if frame.image is None else frame.image.reshape(-1, 3)
    return depth, mask, image


def _fuse_view(
    grid, cam, i0, i1, depth, mask, image, trunc, carve_missing, t_s, w_s, v_s, c_s, cw_s
):
    """Fold one view into the slab ``i0:i1`` (dense over the slab: no compaction)."""
    ok, u, v, z = project_slab(grid, cam, i0, i1)
    v_s |= ok
    pix = pixel_index(u, v, cam)
    d = depth.take(pix)
    has = d > 0
    sdf = d - z
    sdf *= np.float32(1.0 / trunc)  # in units of the truncation distance
    if mask is not None:
        free = ~mask.take(pix)
        near = has & ~free & (sdf >= -1)
    else:
        free = ~has if carve_missing else np.zeros_like(has)
        near = has & (sdf >= -1)
    upd = free | near
    upd &= ok
    if c_s is not None:
        band = near & ok & (sdf < 1)
        cidx = np.flatnonzero(band)
        c_s[cidx] += image[pix[cidx]]
        cw_s[cidx] += 1
    np.minimum(sdf, np.float32(1.0), out=sdf)
    sdf[free] = 1.0
    # Running mean: t += (value - t) / count, only where this view observes the voxel.
    w_s += upd
    sdf -= t_s
    sdf /= np.maximum(w_s, np.float32(1.0))
    np.add(t_s, sdf, out=t_s, where=upd)


def depth_points(frames: Sequence[DepthFrame], max_points: int = 200_000) -> np.ndarray:
    """(N, 3) world points of the frames' valid (and masked-in) depth pixels, subsampled."""
    return backproject(
        [f.camera for f in frames], [f.depth for f in frames], [f.mask for f in frames], max_points
    )


def ray_to_z(distance: np.ndarray, cam: Camera) -> np.ndarray:
    """Convert an (H, W) map of distances along pixel rays into camera-space z."""
    j, i = np.mgrid[0 : cam.height, 0 : cam.width]
    x = (i + 0.5 - cam.cx) / cam.fx
    y = (j + 0.5 - cam.cy) / cam.fy
    return np.asarray(distance) / np.sqrt(1.0 + x * x + y * y)
