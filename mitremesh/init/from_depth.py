"""Initial meshes from depth maps: depth-folder loading, TSDF fusion, marching cubes.

Depth folder format (``mitremesh init --depth DIR``): one file per view holding an (H, W)
map of **camera-space z** (distance along the camera's viewing axis, not along the ray) in
scene units; 0, negative, inf, NaN or values >= 1e9 (DTC writes 1e10 for the background)
mean "no depth". A view named ``NAME`` (its image file stem, e.g. ``view_003``) is
matched, in this order, to ``NAME``, ``depth_NAME`` or ``NAME_depth``, then ``depthDIGITS``
with the trailing digits of ``NAME`` (DTC: ``rgb0000012`` -> ``depth0000012``), and
otherwise by its position ``i`` in the capture to ``depth_{i:03d}`` or ``{i:03d}``; each
with the suffix ``.npy`` (2-D float array, or 3-D with the depth in channel 0), or a float
``.exr``/``.tif`` image (channel 0); integer maps need ``InitConfig.depth_scale``
(``--depth-scale``). A map whose size differs from the view's image by a common scale
factor (e.g. a downscaled capture) is resized with nearest-neighbour sampling. Views
without a file are skipped.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..config import InitConfig
from ..errors import InputError
from ..io.camera import Camera
from ..io.depth import DEPTH_SUFFIXES, fit_to_camera, read_depth
from ..mesh import Mesh
from .extract import clean_mesh, colors_from_volume, extract_surface
from .grid import VoxelGrid, bounds_from_points, check_config, grid_for
from .tsdf import DepthFrame, TSDFVolume, depth_points, fuse_tsdf, ray_to_z

log = logging.getLogger(__name__)


def depth_file_for(depth_dir: Path, name: str, index: int) -> Path | None:
    """The depth file of a view (see the module doc for the matching rules), or None."""
    stems = [name, f"depth_{name}", f"{name}_depth"] if name else []
    digits = re.search(r"(\d+)$", name or "")
    if digits:
        stems.append(f"depth{digits.group(1)}")
    stems += [f"depth_{index:03d}", f"{index:03d}"]
    for stem in stems:
        for suffix in DEPTH_SUFFIXES:
            p = depth_dir / f"{stem}{suffix}"
            if p.is_file():
                return p
    return None


def load_depth_maps(
    depth_dir: str | Path,
    cameras: Sequence[Camera],
    indices: Sequence[int],
    scale: float | None = None,
) -> dict[int, np.ndarray]:
    """Read the depth maps of the views ``indices`` from ``depth_dir``.

    Args:
        depth_dir: the folder (format in the module doc).
        cameras: cameras of the views to load, in the order of ``indices``.
        indices: the views' positions in the capture (for index-named files).
        scale: scene units per stored value (:func:`mitremesh.io.depth.read_depth`).

    Returns:
        {capture index: (H, W) float32 z-depth}; views without a file are absent.

    Raises:
        InputError: the folder does not exist or matches no view.
    """
    depth_dir = Path(depth_dir)
    if not depth_dir.is_dir():
        raise InputError(f"{depth_dir}: depth folder not found")
    out = {}
    for cam, i in zip(cameras, indices):
        p = depth_file_for(depth_dir, cam.name, i)
        if p is None:
            log.info("depth: no file for view %s (index %d); skipped", cam.name, i)
            continue
        out[i] = fit_to_camera(read_depth(p, scale), cam, str(p))
    if not out:
        example = cameras[0].name if cameras else "NAME"
        raise InputError(
            f"{depth_dir}: no depth file matches any view (expected e.g. {example}.npy, "
            f"depth_{example}.exr or depth_{indices[0] if indices else 0:03d}.npy)"
        )
    return out


def depth_grid(frames: Sequence[DepthFrame], cfg: InitConfig) -> VoxelGrid:
    """The fusion grid: ``cfg.bounds`` or the robust bounds of the depth points."""
    if cfg.bounds is not None:
        b = np.asarray(cfg.bounds, dtype=np.float64)
        return grid_for(b[:3], b[3:], cfg, pad=False)
    pts = depth_points(frames)
    if len(pts) < 4:
        raise InputError("depth maps hold no valid depth inside the masks")
    lo, hi = bounds_from_points(pts)
    return grid_for(lo, hi, cfg)


def mesh_from_tsdf(volume: TSDFVolume, cfg: InitConfig) -> Mesh:
    """Marching cubes at TSDF 0, clean-up, optional volume colours.

    Voxels in some view's frustum that no view observed (occluded everywhere) count as
    inside (-1); voxels outside every frustum produce no triangles.
    """
    observed = volume.weight > 0
    field = np.where(observed, volume.tsdf, np.float32(-1.0))
    mesh = extract_surface(field, volume.grid, level=0.0, valid=observed | volume.in_view)
    mesh, _ = clean_mesh(mesh, cfg.min_component_fraction, cfg.keep_largest)
    if cfg.color == "volume" and volume.color is not None:
        mesh.set_attr(
            "color", colors_from_volume(mesh, volume.grid, volume.color, volume.color_weight)
        )
    return mesh


def mesh_from_depth(
    frames: Sequence[DepthFrame], cfg: InitConfig | None = None, progress: bool = False
) -> tuple[Mesh, TSDFVolume]:
    """TSDF-fuse depth frames and extract the cleaned surface.

    Args:
        frames: views with z-depth (or ray distance if ``cfg.depth_is_ray_distance``),
            optional masks (pixels outside carve free space) and images (colour volume).
        cfg: grid, truncation and clean-up settings.
        progress: show progress bars.

    Returns:
        (mesh, volume); the mesh has a "color" attribute when ``cfg.color == "volume"``
        and every frame has an image.
    """
    cfg = cfg or InitConfig()
    check_config(cfg)
    if cfg.depth_is_ray_distance:
        frames = [
            DepthFrame(f.camera, ray_to_z(f.depth, f.camera), f.mask, f.image) for f in frames
        ]
    grid = depth_grid(frames, cfg)
    fuse_color = cfg.color == "volume" and all(f.image is not None for f in frames)
    log.info("TSDF: %d views into a %s grid (voxel %.4g)", len(frames), grid.shape,
             grid.voxel_size)  # fmt: skip
    volume = fuse_tsdf(
        frames,
        grid,
        truncation_voxels=cfg.truncation,
        fuse_color=fuse_color,
        carve_missing_depth=cfg.carve_missing_depth,
        chunk_voxels=cfg.chunk_voxels,
        progress=progress,
    )
    return mesh_from_tsdf(volume, cfg), volume
