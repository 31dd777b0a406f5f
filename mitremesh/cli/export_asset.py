"""``mitremesh export-asset``: a light textured mesh (GLB or OBJ + MTL + PNG) of a refined mesh.

Examples::

    mitremesh export-asset --mesh run/refined.ply --capture scan/ --faces 20000 --out asset/
    mitremesh export-asset --mesh run/refined.ply --faces 50000 --format obj --out asset/
    mitremesh export-asset --mesh run/refined.ply --capture scan/ --downscale 4 \\
        --finetune 200 --out asset/

Decimates to ``--faces`` (quadric error, boundaries kept, manifold result), cuts a UV atlas
(xatlas), bakes a ``--texture``² texture from the mesh's vertex colours (``--bake mesh``,
the default) or from the capture's photos projected onto the light mesh (``--bake photos``)
and optionally fine-tunes the texels against the photos by differentiable rendering
(``--finetune STEPS``). Writes ``OUT/asset.glb`` (or
``asset.obj``/``.mtl``/``.png``) and ``OUT/asset.json``; with a capture, the held-out
PSNR/SSIM of the asset are printed and stored there too.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

NAME = "export-asset"
HELP = "decimate a refined mesh, UV-unwrap it and bake a texture from the photos (GLB/OBJ)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    # the settings only: the pipeline and its optional packages load in run()
    from ..asset.config import AssetConfig, FinetuneConfig

    d, ft = AssetConfig(), FinetuneConfig()
    p.add_argument("--mesh", type=Path, required=True, help="refined vertex-coloured mesh")
    p.add_argument(
        "--capture", type=Path, help="capture to bake from (default: the vertex colours)"
    )
    p.add_argument("--downscale", type=float, default=1.0, help="photo downscale on load")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--format", choices=["glb", "obj"], default="glb", help="glb (default) or obj")
    p.add_argument("--faces", type=int, default=d.faces, help=f"face budget ({d.faces})")
    p.add_argument(
        "--texture", type=int, default=d.texture, help=f"texture side in texels ({d.texture})"
    )
    p.add_argument(
        "--bake",
        choices=["mesh", "photos"],
        default=d.bake,
        help="texel colours from the mesh's vertex colours (default; measured better on DTU) "
        "or from the capture's photos projected onto the light mesh (needs --capture)",
    )
    p.add_argument(
        "--padding", type=int, default=d.padding, help=f"texels between charts ({d.padding})"
    )
    p.add_argument(
        "--finetune",
        type=int,
        default=0,
        metavar="STEPS",
        help="fine-tune the texels against the photos for STEPS steps (needs --capture)",
    )
    p.add_argument("--finetune-lr", type=float, default=ft.lr, help=f"Adam step ({ft.lr})")
    p.add_argument(
        "--color-space",
        choices=["srgb", "linear"],
        default=d.color_space,
        help="what the mesh's colours hold without --capture (default srgb; with a capture: "
        "the photos')",
    )
    p.add_argument(
        "--background",
        default=d.background,
        help="behind the object in the photos: auto (default), photo, black, white or R,G,B",
    )


def _check(args) -> None:
    from ..errors import InputError
    from ..io.background import parse_background

    if args.faces < 4:
        raise InputError(f"--faces {args.faces}: expected at least 4")
    if not 16 <= args.texture <= 16384:
        raise InputError(f"--texture {args.texture}: expected a side in [16, 16384] texels")
    if args.padding < 0:
        raise InputError(f"--padding {args.padding}: expected >= 0")
    if args.finetune < 0:
        raise InputError(f"--finetune {args.finetune}: expected a step count >= 0")
    if args.finetune > 0 and args.capture is None:
        raise InputError("--finetune needs --capture (the photos to fit the texture to)")
    if args.bake == "photos" and args.capture is None:
        raise InputError("--bake photos needs --capture")
    if not args.finetune_lr > 0:
        raise InputError(f"--finetune-lr {args.finetune_lr}: expected > 0")
    parse_background(args.background)


def run(args) -> int:
    from ..asset.config import AssetConfig
    from ..atomic import check_output_path
    from ..extras import require_extra
    from ..lock import folder_lock

    _check(args)
    for module in ("pymeshlab", "xatlas"):
        require_extra(module, "export-asset")
    from ..asset.export import export_asset

    cfg = AssetConfig(
        bake=args.bake,
        padding=args.padding,
        background=args.background,
        color_space=args.color_space,
    )
    cfg.finetune.lr = args.finetune_lr
    inputs = [args.mesh, args.capture]
    if args.capture is not None and args.capture.is_file():
        inputs.append(args.capture.parent)  # a cameras.npz / transforms.json: its folder
    files = (f"asset.{args.format}", "asset.json")
    check_output_path(args.out, [p for p in inputs if p is not None], files=files)
    with folder_lock(args.out):
        result = export_asset(
            args.mesh,
            args.out,
            capture=args.capture,
            faces=args.faces,
            texture=args.texture,
            format=args.format,
            finetune=args.finetune,
            downscale=args.downscale,
            cfg=cfg,
        )
    rep = result.report
    summary = {
        "faces": rep["light"]["faces"],
        "vertices": rep["asset"]["vertices"],
        "charts": rep["asset"]["charts"],
        "texture": args.texture,
        "color_space": rep["color_space"],
        "seconds": {k: round(v, 2) for k, v in rep["seconds"].items()},
    }
    if "held_out" in rep:
        summary["held_out"] = {k: round(v, 4) for k, v in rep["held_out"].items()}
    print(json.dumps(summary, indent=1))
    for f in result.files:
        print(f"wrote {f} ({f.stat().st_size / 1e6:.2f} MB)")
    return 0
