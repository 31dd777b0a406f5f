"""Visual hull by space carving from masks, as a signed field for marching cubes.

A voxel is inside the hull when it projects inside the mask in every view whose image it
falls in, and it falls in at least ``min_views`` of the images. Instead of a binary
occupancy the carving keeps, per voxel, the minimum over views of the mask's signed
distance (pixels, positive inside) bilinearly sampled at the voxel's projection, so that
marching cubes at level 0 places the surface between voxels rather than on a staircase.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
from tqdm import tqdm

from ..config import InitConfig
from ..density import sample_bilinear_xy
from ..errors import InputError
from ..io.camera import Camera
from ..io.images import mask_signed_distance
from ..mesh import Mesh
from .extract import clean_mesh, extract_surface
from .grid import (
    VoxelGrid,
    bounds_from_cameras,
    check_config,
    grid_for,
    project_slab,
)

log = logging.getLogger(__name__)

#: Field value of voxels seen by too few views (clearly outside).
OUTSIDE = np.float32(-1e3)


def carve(
    cameras: Sequence[Camera],
    masks: Sequence[np.ndarray],
    grid: VoxelGrid,
    min_views: float = 0.5,
    chunk_voxels: int = 1 << 17,
    progress: bool = False,
) -> np.ndarray:
    """Carve the visual hull of ``masks`` over ``grid``.

    Args:
        cameras: one camera per mask.
        masks: (H, W) bool foreground masks matching the cameras' image sizes.
        grid: voxel layout.
        min_views: fraction of the views whose image a voxel must fall in.
        chunk_voxels: voxels per slab (bounds temporary memory).
        progress: show a tqdm bar over slabs.

    Returns:
        (NX, NY, NZ) float32 field, > 0 inside the hull, < 0 outside (pixels).
    """
    if len(cameras) != len(masks) or not cameras:
        raise InputError(f"visual hull: need one mask per camera, got {len(masks)} masks for "
                         f"{len(cameras)} cameras")  # fmt: skip
    sds = []
    for cam, m in zip(cameras, masks):
        if m is None:
            raise InputError(f"visual hull: view {cam.name!r} has no mask")
        if np.shape(m) != (cam.height, cam.width):
            raise InputError(
                f"visual hull: mask of view {cam.name!r} has shape {np.shape(m)}, "
                f"expected {(cam.height, cam.width)}"
            )
        sds.append(mask_signed_distance(m))
    need = max(1, int(np.ceil(min_views * len(cameras))))
    field = np.empty(grid.shape, dtype=np.float32)
    for i0, i1 in tqdm(list(grid.slabs(chunk_voxels)), desc="hull", disable=not progress):
        n = (i1 - i0) * grid.shape[1] * grid.shape[2]
        best = np.full(n, np.inf, dtype=np.float32)
        seen = np.zeros(n, dtype=np.int32)
        for cam, sd in zip(cameras, sds):
            ok, u, v, _ = project_slab(grid, cam, i0, i1)
            np.minimum(best, sample_bilinear_xy(sd, u, v), out=best, where=ok)
            seen += ok
        best[seen < need] = OUTSIDE
        field[i0:i1] = best.reshape(i1 - i0, grid.shape[1], grid.shape[2])
    inside = int((field > 0).sum())
    log.debug("visual hull %s: %d voxels inside (%.2f%%)", grid.shape, inside,
              100.0 * inside / grid.size)  # fmt: skip
    return field


def mesh_from_masks(
    cameras: Sequence[Camera],
    masks: Sequence[np.ndarray],
    cfg: InitConfig | None = None,
    progress: bool = False,
) -> tuple[Mesh, VoxelGrid, np.ndarray]:
    """Visual hull mesh: carving over ``cfg``'s grid, marching cubes, clean-up.

    Returns:
        (mesh, grid, field): the cleaned hull surface (no colours), the grid and the
        carved field (> 0 inside).
    """
    cfg = cfg or InitConfig()
    check_config(cfg)
    if cfg.bounds is not None:
        b = np.asarray(cfg.bounds, dtype=np.float64)
        grid = grid_for(b[:3], b[3:], cfg, pad=False)
    else:
        lo, hi = hull_bounds(cameras, masks, min_views=cfg.hull_min_views)
        grid = grid_for(lo, hi, cfg)
    log.info("visual hull: %d views over a %s grid", len(cameras), grid.shape)
    field = carve(cameras, masks, grid, cfg.hull_min_views, cfg.chunk_voxels, progress)
    if not (field > 0).any():
        raise InputError("visual hull is empty at this resolution; check masks and cameras")
    mesh = extract_surface(field, grid, level=0.0, inside_above=True)
    mesh, _ = clean_mesh(mesh, cfg.min_component_fraction, cfg.keep_largest)
    return mesh, grid, field


def hull_bounds(
    cameras: Sequence[Camera],
    masks: Sequence[np.ndarray],
    resolution: int = 64,
    min_views: float = 0.5,
    margin_voxels: float = 1.5,
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the visual hull from a coarse carving inside the cameras' common region.

    Raises:
        InputError: the masks carve everything away (inconsistent masks or cameras).
    """
    lo, hi = bounds_from_cameras(cameras)
    grid = VoxelGrid.from_bounds(lo, hi, float((hi - lo).max()) / resolution)
    field = carve(cameras, masks, grid, min_views=min_views)
    inside = np.argwhere(field > 0)
    if inside.size == 0:
        raise InputError(
            "visual hull is empty: no point projects inside the masks of all views that see "
            "it; check that masks are foreground=true and the cameras are right"
        )
    ilo = inside.min(axis=0) - margin_voxels
    ihi = inside.max(axis=0) + margin_voxels
    return grid.origin + grid.voxel_size * ilo, grid.origin + grid.voxel_size * ihi
