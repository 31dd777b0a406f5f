"""``mitremesh refine``: refine an initial mesh against a capture."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

NAME = "refine"
HELP = "refine an initial mesh against calibrated photos (writes refined.ply, stats, renders)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_argument_group("input")
    src.add_argument("--capture", type=Path, help="capture folder (NeRF, COLMAP text, DTU npz)")
    src.add_argument("--scene", type=Path, help="Mitsuba scene XML (sensors + mesh + images)")
    src.add_argument("--mesh", type=Path, help="initial mesh (PLY/OBJ); default: from --init")
    src.add_argument(
        "--init",
        choices=["visual_hull", "depth", "gaussians", "auto"],
        help="build the initial mesh first (see `mitremesh init`)",
    )
    src.add_argument("--gaussians", type=Path, help="3DGS PLY for --init gaussians")
    src.add_argument("--depth", type=Path, help="depth-map folder for --init depth")
    src.add_argument(
        "--depth-scale",
        type=float,
        metavar="S",
        help="scene units per stored depth value (integer maps need it; 0.001: mm -> m)",
    )
    src.add_argument("--gt", type=Path, help="ground-truth mesh: report Chamfer distances")
    src.add_argument("--downscale", type=float, default=1.0, help="image downscale on load")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument(
        "--format",
        choices=["ply", "obj", "glb"],
        default="ply",
        help="also write the refined mesh as refined.obj / refined.glb (refined.ply always)",
    )
    cfg = p.add_argument_group("configuration")
    cfg.add_argument(
        "--method",
        choices=["mitremesh", "largesteps"],
        default="mitremesh",
        help="mitremesh (default): remeshing refinement; largesteps: Mitsuba's own "
        "fixed-topology recipe (direct_projective + LargeSteps + Adam), for comparison",
    )
    cfg.add_argument("--config", type=Path, help="TOML config (see config.toml of a run)")
    cfg.add_argument(
        "--preset", help="synthetic (default) | dtu | dtc | fast (--method mitremesh only)"
    )
    cfg.add_argument("--iterations", type=int, help="override the number of steps")
    cfg.add_argument(
        "--background",
        help="behind the object in the photos: auto (detect from the photos outside the "
        "masks; default), photo (the photo itself, for clutter), black, white or R,G,B",
    )
    cfg.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.npz")
    cfg.add_argument(
        "--deterministic",
        action="store_true",
        help="single-threaded Dr.Jit: runs and resumed runs repeat bit for bit",
    )
    abl = p.add_argument_group("ablations")
    abl.add_argument("--no-rgb", action="store_true", help="no photometric loss")
    abl.add_argument("--no-geo", action="store_true", help="no pseudo-GT depth/normal loss")
    abl.add_argument("--no-telc", action="store_true", help="texture density f = 0")
    abl.add_argument("--no-remesh", action="store_true", help="fixed topology")
    abl.add_argument("--no-flips", action="store_true", help="no edge flips")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


#: Options that only apply to ``--method mitremesh``.
_MITREMESH_ONLY = (
    "preset",
    "background",
    "deterministic",
    "no_rgb",
    "no_geo",
    "no_telc",
    "no_remesh",
    "no_flips",
    "resume",
)


def build_config(args):
    """The run's settings: a RefineConfig, or a LargeStepsConfig for ``--method largesteps``."""
    from ..config import LargeStepsConfig, RefineConfig, load, preset
    from ..errors import InputError
    from ._options import apply_overrides

    if args.iterations is not None and args.iterations < 1:
        raise InputError(f"--iterations must be >= 1, got {args.iterations}")
    method = getattr(args, "method", "mitremesh")
    if method == "largesteps":
        for name in _MITREMESH_ONLY:
            if getattr(args, name, None):
                flag = "--" + name.replace("_", "-")
                raise InputError(f"{flag} applies to --method mitremesh only")
        cfg = load(LargeStepsConfig, args.config) if args.config else LargeStepsConfig()
        apply_overrides(cfg, args, [("iterations", "iterations")])
        return cfg
    cfg = load(RefineConfig, args.config) if args.config else preset(args.preset or "synthetic")
    apply_overrides(cfg, args, [
        ("iterations", "iterations"),
        ("deterministic", "deterministic"),
        ("background", "background"),
        ("no_rgb", "loss.w_rgb", 0.0),
        ("no_geo", "loss.w_geo", 0.0),
        ("no_telc", "remesh.use_density", False),
        ("no_remesh", "remesh_every", 0),
        ("no_flips", "remesh.flip_every", 0),
    ])  # fmt: skip
    from ..io.background import parse_background

    parse_background(cfg.background)  # flag or TOML: InputError (exit 2) says what is expected
    return dataclasses.replace(cfg)


def run(args) -> int:
    from ..atomic import check_output_path
    from ..errors import InputError
    from ..lock import folder_lock
    from ..pipeline import RESULT_FILES

    if (args.capture is None) == (args.scene is None):
        raise InputError("give exactly one of --capture DIR or --scene scene.xml")
    cfg = build_config(args)
    if args.method == "largesteps":
        from ..extras import require_extra

        require_extra("cholespy", "--method largesteps")
    inputs = [args.capture, args.scene, args.mesh, args.gt, args.gaussians, args.depth]
    source = args.capture if args.capture is not None else args.scene
    if source.is_file():  # a transforms.json / cameras.npz / scene.xml: its folder holds inputs
        inputs.append(source.parent)
    extra = (f"refined.{args.format}",) if args.format != "ply" else ()
    check_output_path(args.out, inputs, files=(*RESULT_FILES, *extra))
    with folder_lock(args.out):  # before loading: a second run is refused at once
        summary = _refine(args, cfg, [p for p in inputs if p is not None])
    keys = [
        "vertices_init",
        "vertices",
        "psnr_init",
        "psnr_refined",
        "cd_init",
        "cd_refined",
        "seconds",
    ]
    print(json.dumps({k: summary[k] for k in keys if k in summary}, indent=1))
    if args.format != "ply":
        print(f"wrote {args.out}/refined.{args.format}")
    print(f"wrote {args.out}/refined.ply, stats.json, before_after.png, loss.png")
    return 0


def _refine(args, cfg, inputs: list[Path]) -> dict:
    """Load the inputs and refine them into ``args.out``; the summary."""
    from ..io.meshes import load_mesh
    from ..pipeline import load_inputs, refine_to_folder

    capture, mesh = load_inputs(
        capture=args.capture,
        scene=args.scene,
        mesh=args.mesh,
        init=args.init,
        gaussians=args.gaussians,
        depth=args.depth,
        downscale=args.downscale,
        depth_scale=args.depth_scale,
    )
    gt = load_mesh(args.gt) if args.gt else None
    return refine_to_folder(
        capture,
        mesh,
        args.out,
        cfg,
        gt=gt,
        resume=args.resume,
        progress=not args.quiet,
        inputs=inputs,
        formats=(args.format,),
    )
