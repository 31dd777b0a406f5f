"""``mitremesh init``: build an initial mesh from Gaussian splats, depth maps or masks.

Examples::

    mitremesh init --capture scene/ --masks --out init.ply
    mitremesh init --capture scene/ --gaussians point_cloud.ply --out init.ply
    mitremesh init --capture scene/ --depth depth/ --resolution 256 --out init.ply

Depth folder: one file per view, camera-space z in scene units (0 = none; integer maps,
e.g. 16-bit millimetres, need ``--depth-scale``, the scene units per stored value), named after the
view (``view_003.npy``, ``depth_view_003.exr``, ...) or by index (``depth_003.npy``); see
:mod:`mitremesh.init.from_depth`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

NAME = "init"
HELP = "initial mesh from a 3DGS PLY, depth maps (TSDF) or masks (visual hull)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--capture", type=Path, required=True, help="capture folder or file")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--gaussians", type=Path, help="3DGS/2DGS PLY: render depth, TSDF-fuse")
    src.add_argument("--depth", type=Path, help="folder of per-view z-depth maps: TSDF-fuse")
    src.add_argument("--masks", action="store_true", help="visual hull of the capture's masks")
    p.add_argument("--out", type=Path, required=True, help="output mesh (.ply or .obj)")
    p.add_argument("--config", type=Path, help="TOML file holding InitConfig fields")
    p.add_argument("--downscale", type=float, default=1.0, help="image downscale on load")
    p.add_argument("--resolution", type=int, help="voxels along the longest side of the grid")
    p.add_argument("--truncation", type=float, help="TSDF truncation in voxels")
    p.add_argument("--bounds", type=float, nargs=6, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"),
                   help="world-space grid box (default: estimated)")  # fmt: skip
    p.add_argument("--color", choices=["photos", "volume", "none"], help="vertex colours")
    p.add_argument("--keep-largest", action="store_true", help="keep only the largest piece")
    p.add_argument("--min-component", type=float, help="drop pieces below this face fraction")
    p.add_argument("--ray-distance", action="store_true",
                   help="depth maps hold distance along the ray, not camera-space z")  # fmt: skip
    p.add_argument("--depth-scale", type=float, metavar="S",
                   help="scene units per stored depth value (integer maps need it; 0.001 "
                   "reads millimetres into metres)")  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def build_config(args):
    """InitConfig from ``--config`` (or defaults) with the command-line overrides applied."""
    from ..config import ConfigError, InitConfig, load
    from ._options import apply_overrides

    cfg = load(InitConfig, args.config) if args.config else InitConfig()
    if args.resolution is not None:
        if args.resolution < 2:
            raise ConfigError(f"--resolution must be >= 2, got {args.resolution}")
        cfg.voxel_size = 1.0 / args.resolution
    if args.bounds is not None:
        cfg.bounds = tuple(args.bounds)
    apply_overrides(cfg, args, [
        ("truncation", "truncation"),
        ("color", "color"),
        ("keep_largest", "keep_largest"),
        ("min_component", "min_component_fraction"),
        ("ray_distance", "depth_is_ray_distance"),
        ("depth_scale", "depth_scale"),
    ])  # fmt: skip
    if cfg.depth_scale is not None and args.depth is None:
        raise ConfigError("--depth-scale applies to --depth maps only")
    return dataclasses.replace(cfg)


def run(args) -> int:
    from ..atomic import check_output_path
    from ..init import initial_mesh
    from ..init.initial import choose_method, mesh_summary
    from ..io.meshes import save_mesh
    from ..pipeline import load_capture

    cfg = build_config(args)
    inputs = [p for p in (args.capture, args.gaussians, args.depth) if p is not None]
    check_output_path(args.out, inputs, folder=False)
    method = "gaussians" if args.gaussians else "depth" if args.depth else "auto"
    if args.masks:
        method = "visual_hull"
    t0 = time.perf_counter()
    capture = load_capture(args.capture, downscale=args.downscale)
    method = choose_method(capture, method, args.gaussians, args.depth)
    mesh = initial_mesh(
        capture, method, gaussians_path=args.gaussians, depth_dir=args.depth, cfg=cfg,
        progress=not args.quiet,
    )  # fmt: skip
    save_mesh(args.out, mesh)
    summary = {"out": str(args.out), "method": method, **mesh_summary(mesh)}
    summary["seconds"] = round(time.perf_counter() - t0, 2)
    print(json.dumps(summary, indent=1))
    return 0
