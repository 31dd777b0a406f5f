"""``mitremesh bind``: one Gaussian per mesh vertex, written as a standard 3DGS PLY."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "bind"
HELP = "bind one Gaussian per mesh vertex and write a standard 3DGS PLY"


def normal_scale_arg(text: str) -> float | str:
    """``mean`` or a positive number (argparse type of ``--normal-scale``)."""
    if text == "mean":
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'mean' or a number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value}")
    return value


def add_binding_arguments(p: argparse.ArgumentParser) -> None:
    from ..gaussians.binding import DEFAULT_NORMAL_SCALE

    p.add_argument(
        "--normal-scale",
        type=normal_scale_arg,
        default=DEFAULT_NORMAL_SCALE,
        help="normal-axis std dev: 'mean' = (s2+s3)/2, or a fraction of s3 "
        f"(default {DEFAULT_NORMAL_SCALE}: thin surfels)",
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ..gaussians.binding import DEFAULT_OPACITY, DEFAULT_SCALE_FACTOR

    p.add_argument("--mesh", type=Path, required=True, help="vertex-coloured mesh (PLY/OBJ)")
    p.add_argument("--out", type=Path, required=True, help="output 3DGS PLY")
    p.add_argument("--opacity", type=float, default=DEFAULT_OPACITY, help="Gaussian opacity")
    add_binding_arguments(p)
    p.add_argument(
        "--scale-factor",
        type=float,
        default=DEFAULT_SCALE_FACTOR,
        help=f"std dev / projected edge length (default {DEFAULT_SCALE_FACTOR}; 1 = DESIGN §9)",
    )
    p.add_argument("--sh-degree", type=int, default=3, help="SH degree written (default 3)")
    p.add_argument(
        "--no-materials",
        action="store_true",
        help="do not write base_color/roughness/metallic extra fields",
    )


def run(args: argparse.Namespace) -> int:
    from ..atomic import check_output_path
    from ..errors import InputError
    from ..gaussians import bind_gaussians
    from ..io.gaussian_ply import save_gaussians
    from ..io.meshes import load_mesh

    if args.out.suffix.lower() != ".ply":
        raise InputError(f"--out {args.out}: a 3DGS file must end in .ply")
    check_output_path(args.out, [args.mesh], folder=False)
    mesh = load_mesh(args.mesh)
    try:
        g = bind_gaussians(
            mesh,
            opacity=args.opacity,
            normal_scale=args.normal_scale,
            scale_factor=args.scale_factor,
            sh_degree=args.sh_degree,
            extra_attrs=() if args.no_materials else ("base_color", "roughness", "metallic"),
        )
    except ValueError as e:
        raise InputError(f"bind: {e}") from None
    save_gaussians(args.out, g)
    extras = ", ".join(g.extra) or "none"
    print(f"{args.out}: {g.N} Gaussians (one per vertex of {args.mesh}), SH degree "
          f"{g.sh_degree}, extra fields: {extras}")  # fmt: skip
    return 0
