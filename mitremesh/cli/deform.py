"""``mitremesh deform``: move a mesh and its bound Gaussians together.

Deformations given together are applied in this order: displacement file, scale, twist,
bend. Twist and bend use ``--axis``; bend curves toward ``--toward`` (default: the next
axis). Centres default to the mesh's bounding-box centre.

Outputs go into a new folder, never next to the inputs: ``--out DIR`` (default: the mesh's
folder name + ``_deformed``, beside it; e.g. ``out/run/refined.ply`` ->
``out/run_deformed/refined.ply``), keeping the input file names (the mesh's stem with the
``--format`` suffix, ply by default); ``--out-mesh`` / ``--out-gaussians`` name single
files instead.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .bind import add_binding_arguments

NAME = "deform"
HELP = "deform a mesh (twist, bend, scale, displacement file) with its bound Gaussians"


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}"
        ) from None


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mesh", type=Path, required=True, help="rest mesh (PLY/OBJ)")
    p.add_argument("--gaussians", type=Path, help="3DGS PLY bound to the mesh (`mitremesh bind`)")
    p.add_argument(
        "--out",
        type=Path,
        help="output folder (default: <mesh folder>_deformed beside the mesh's folder)",
    )
    p.add_argument(
        "--out-mesh", type=Path, help="deformed mesh file (default: OUT/<mesh stem>.<format>)"
    )
    p.add_argument(
        "--format",
        choices=["ply", "obj", "glb"],
        help="mesh file format (default: the --out-mesh suffix, else ply)",
    )
    p.add_argument(
        "--out-gaussians", type=Path, help="deformed Gaussians file (default: OUT/<gaussians name>)"
    )
    d = p.add_argument_group("deformations")
    d.add_argument("--twist", type=float, metavar="DEG", help="twist angle over the extent")
    d.add_argument("--bend", type=float, metavar="DEG", help="bend angle over the extent")
    d.add_argument("--scale", type=_floats, metavar="S|SX,SY,SZ", help="scale factor(s)")
    d.add_argument("--displacement", type=Path, help="per-vertex (V, 3) offsets: .npy or text")
    d.add_argument("--axis", choices=["x", "y", "z"], default="z", help="twist/bend axis")
    d.add_argument("--toward", choices=["x", "y", "z"], help="bend direction")
    d.add_argument("--center", type=_floats, metavar="X,Y,Z", help="deformation centre")
    add_binding_arguments(p)
    r = p.add_argument_group("renders")
    r.add_argument("--renders", type=Path, help="write before/after PNGs into this folder")
    r.add_argument("--views", type=int, default=4, help="orbit views for --renders")
    r.add_argument("--res", type=int, default=256, help="render size for --renders")


def position_map(args: argparse.Namespace, num_vertices: int):
    """The composed (V, 3) -> (V, 3) map of the requested deformations."""
    from ..errors import InputError
    from ..gaussians import bend, displace, load_displacement, scale, twist

    if args.center is not None and len(args.center) != 3:
        raise InputError(f"--center needs 3 numbers, got {len(args.center)}")
    if args.scale is not None and len(args.scale) not in (1, 3):
        raise InputError(f"--scale needs 1 or 3 numbers, got {len(args.scale)}")
    steps = []
    if args.displacement is not None:
        offsets = load_displacement(args.displacement, num_vertices)
        steps.append(lambda p: displace(p, offsets))
    if args.scale is not None:
        factors = args.scale[0] if len(args.scale) == 1 else args.scale
        steps.append(lambda p: scale(p, factors, center=args.center))
    if args.twist is not None:
        steps.append(lambda p: twist(p, args.twist, args.axis, center=args.center))
    if args.bend is not None:
        steps.append(lambda p: bend(p, args.bend, args.axis, args.toward, center=args.center))
    if not steps:
        raise InputError("nothing to do: give --twist, --bend, --scale or --displacement")

    def apply(p):
        for step in steps:
            p = step(p)
        return p

    return apply


def write_renders(folder: Path, pairs: dict, views: int, res: int) -> list[Path]:
    """Render {tag: (mesh, gaussians or None)} from common orbit views into PNGs."""
    import numpy as np

    from ..config import RenderConfig
    from ..geometry import bbox_diagonal
    from ..io.camera import orbit_cameras
    from ..io.images import write_image
    from ..render.gaussians import GaussianRenderer
    from ..render.renderer import MeshRenderer

    pts = np.vstack([m.positions for m, _ in pairs.values()])
    lo, hi = pts.min(0), pts.max(0)
    cams = orbit_cameras(views, 1.4 * bbox_diagonal(pts), res, res, center=(lo + hi) / 2)
    written = []
    for tag, (mesh, g) in pairs.items():
        r = MeshRenderer(cams, RenderConfig(spp=4, spp_silhouette=0))
        colors = mesh.colors if mesh.colors is not None else np.full((mesh.V, 3), 0.5)
        r.set_mesh(mesh.positions, mesh.faces, colors)
        gr = GaussianRenderer(g) if g is not None else None
        for i, cam in enumerate(cams):
            row = [r.render(i, channels=("rgb",))["rgb"]]
            if gr is not None:
                row.append(gr.render(cam, channels=("rgb",))["rgb"])
            path = folder / f"{tag}_{i:02d}.png"
            write_image(path, np.clip(np.concatenate(row, axis=1), 0, 1))
            written.append(path)
    return written


def output_paths(args: argparse.Namespace) -> list[Path]:
    """[mesh output] (+ [Gaussians output]): in ``--out`` or the default new folder,
    checked (writable, not an input) before any work."""
    from ..atomic import check_output_path
    from ..errors import InputError

    fmt = args.format or (args.out_mesh.suffix[1:].lower() if args.out_mesh else "ply")
    if args.out_mesh is not None and args.out_mesh.suffix.lower() != f".{fmt}":
        raise InputError(f"--out-mesh {args.out_mesh}: suffix does not match --format {fmt}")
    folder = args.out
    if folder is None:
        parent = args.mesh.resolve().parent
        folder = parent.with_name(f"{parent.name}_deformed")
    check_output_path(folder, [args.mesh, args.gaussians])
    outs = [args.out_mesh or folder / f"{args.mesh.stem}.{fmt}"]
    if args.gaussians is not None:
        outs.append(args.out_gaussians or folder / args.gaussians.name)
    for o, flag in zip(outs, ("--out-mesh", "--out-gaussians")):
        check_output_path(o, [args.mesh, args.gaussians], folder=False, flag=flag)
    return outs


def run(args: argparse.Namespace) -> int:
    from ..atomic import check_output_path
    from ..errors import InputError
    from ..gaussians import deform
    from ..io.gaussian_ply import load_gaussians, save_gaussians
    from ..io.meshes import load_mesh, save_mesh

    outs = output_paths(args)
    out_mesh = outs[0]
    if args.renders is not None:
        check_output_path(args.renders, [args.mesh, args.gaussians], flag="--renders")
    mesh = load_mesh(args.mesh)
    g = load_gaussians(args.gaussians) if args.gaussians else None
    fn = position_map(args, mesh.V)
    try:
        moved_mesh, moved_g = deform(mesh, g, fn, normal_scale=args.normal_scale)
    except ValueError as e:
        if isinstance(e, InputError):
            raise
        raise InputError(f"deform: {e}") from None
    print(f"writing into {out_mesh.parent}/ (inputs are left where they are)")
    save_mesh(out_mesh, moved_mesh)
    print(f"{out_mesh}: deformed mesh ({moved_mesh.V} vertices)")
    if moved_g is not None:
        save_gaussians(outs[1], moved_g)
        print(f"{outs[1]}: {moved_g.N} Gaussians moved with their vertices")
    if args.renders:
        paths = write_renders(
            args.renders,
            {"before": (mesh, g), "after": (moved_mesh, moved_g)},
            args.views,
            args.res,
        )
        print(f"{args.renders}: {len(paths)} before/after renders (mesh | Gaussians)")
    return 0
