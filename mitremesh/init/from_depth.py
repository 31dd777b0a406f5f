"""Initial meshes from depth maps: depth-folder loading, TSDF fusion, marching cubes.

Depth folder format (``mitremesh init --depth DIR``): one file per view holding an (H, W)
map of **camera-space z** (distance along the camera's viewing axis, not along the ray) in
scene units; 0, negative, inf or NaN mean "no depth". A view named ``NAME`` (its image file
stem, e.g. ``view_003``) is matched, in this order, to ``NAME``, ``depth_NAME`` or
``NAME_depth``, and otherwise by its position ``i`` in the capture to ``depth_{i:03d}``
or ``{i:03d}``; each with the suffix ``.npy`` (2-D float array, or 3-D with the depth in
channel 0), or a float ``.exr``/``.tif`` image (channel 0). A map whose size differs from the view's image by a
common scale factor (e.g. a downscaled capture) is resized with nearest-neighbour
sampling. Views without a file are skipped.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..config import InitConfig
from ..errors import FormatError, InputError
from ..io.camera import Camera
from ..mesh import Mesh
from .extract import clean_mesh, colors_from_volume, extract_surface
from .grid import VoxelGrid, bounds_from_points, check_config, grid_for
from .tsdf import DepthFrame, TSDFVolume, depth_points, fuse_tsdf, ray_to_z

log = logging.getLogger(__name__)

DEPTH_SUFFIXES = (".npy", ".exr", ".tif", ".tiff")


def depth_file_for(depth_dir: Path, name: str, index: int) -> Path | None:
    """The depth file of a view (see the module doc for the matching rules), or None."""
    stems = [name, f"depth_{name}", f"{name}_depth"] if name else []
    stems += [f"depth_{index:03d}", f"{index:03d}"]
    for stem in stems:
        for suffix in DEPTH_SUFFIXES:
            p = depth_dir / f"{stem}{suffix}"
            if p.is_file():
                return p
    return None


def read_depth(path: str | Path) -> np.ndarray:
    """(H, W) float32 depth map from a .npy or .exr file (channel 0 of multi-channel maps)."""
    path = Path(path)
    if path.suffix == ".npy":
        try:
            d = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as e:
            raise FormatError(f"{path}: not a readable .npy array ({e})") from None
    elif path.suffix in (".exr", ".tif", ".tiff"):
        from ..io.images import read_raw  # imports cv2: only when such a file is read

        d = read_raw(path)
        if not np.issubdtype(d.dtype, np.floating):
            raise FormatError(f"{path}: depth images must hold float values, got {d.dtype}")
    else:
        raise FormatError(f"{path}: unsupported depth file type; expected {DEPTH_SUFFIXES}")
    if d.ndim == 3:
        d = d[..., 0]
    if d.ndim != 2 or not np.issubdtype(d.dtype, np.number):
        raise FormatError(f"{path}: depth must be an (H, W) numeric array, got {d.shape} {d.dtype}")
    return d.astype(np.float32)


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


def load_depth_maps(
    depth_dir: str | Path, cameras: Sequence[Camera], indices: Sequence[int]
) -> dict[int, np.ndarray]:
    """Read the depth maps of the views ``indices`` from ``depth_dir``.

    Args:
        depth_dir: the folder (format in the module doc).
        cameras: cameras of the views to load, in the order of ``indices``.
        indices: the views' positions in the capture (for index-named files).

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
        out[i] = fit_to_camera(read_depth(p), cam, str(p))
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
