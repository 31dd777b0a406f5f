"""``mitremesh demo``: generate the default scene, refine its coarse mesh, report."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

NAME = "demo"
HELP = "generate the default scene (band), refine its coarse mesh and write a report"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    p.add_argument("--scene", default="band", help="generated scene name (make-scene --list)")
    p.add_argument("--views", type=int, default=24, help="views of the generated scene")
    p.add_argument("--res", type=int, default=192, help="image resolution of the scene")
    p.add_argument("--iterations", type=int, help="refinement steps (default: demo preset)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    from ..pipeline import run_demo

    summary = run_demo(
        args.out,
        scene=args.scene,
        views=args.views,
        resolution=args.res,
        iterations=args.iterations,
        progress=not args.quiet,
    )
    print(json.dumps(summary, indent=1))
    print(f"report: {args.out}/refine (refined.ply, stats.json, before_after.png, loss.png)")
    return 0
