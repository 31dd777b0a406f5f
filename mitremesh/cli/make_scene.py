"""``mitremesh make-scene``: render a procedural object into a NeRF-format scene folder.

Examples::

    mitremesh make-scene --list
    mitremesh make-scene band out/band                      # 24 views at 256², ~10 s
    mitremesh make-scene bumpy out/bumpy --views 48 --res 512 --gt-faces 100000
    mitremesh make-scene lit out/lit --envmap ../shared/data/envmaps/museum.exr

The folder holds ``transforms.json`` (with ``held_out`` views), RGBA PNGs in ``images/``,
``gt.ply``, ``init.ply`` and ``scene.json`` (Chamfer of the initial mesh, bbox diagonal,
seed, ...); see scenes/README.md.
"""

from __future__ import annotations

import argparse
from dataclasses import fields
from pathlib import Path

from ..config import SceneConfig
from ..errors import InputError

NAME = "make-scene"
HELP = "render a procedural GT object + coarse initial mesh into a NeRF scene folder"


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = SceneConfig()
    p.add_argument("name", nargs="?", help="scene name (see --list)")
    p.add_argument("out", nargs="?", type=Path, help="output folder")
    p.add_argument("--list", action="store_true", help="list the scenes and exit")
    p.add_argument("--views", type=int, default=d.views, help=f"number of views ({d.views})")
    p.add_argument(
        "--res",
        type=int,
        dest="resolution",
        default=d.resolution,
        help=f"image width = height ({d.resolution})",
    )
    p.add_argument("--seed", type=int, default=d.seed, help="camera jitter / initial mesh seed")
    p.add_argument("--gt-faces", type=int, help="GT face budget (default: per scene, 40k-60k)")
    p.add_argument("--spp", type=int, default=d.spp, help=f"unlit samples per pixel ({d.spp})")
    p.add_argument(
        "--lit-spp", type=int, default=d.lit_spp, help=f"path-tracer spp, lit ({d.lit_spp})"
    )
    p.add_argument("--envmap", type=str, help="light of the lit scene, an EXR file")
    p.add_argument(
        "--background",
        nargs="+",
        default=["black"],
        metavar="BG",
        help="behind the object: black (default: RGBA photos), white, noise (random colour "
        "texture) or R,G,B; non-black gives RGB photos plus masks/",
    )
    p.add_argument(
        "--held-out-every",
        type=int,
        default=d.held_out_every,
        help=f"hold out every k-th view, 0 = none ({d.held_out_every})",
    )


def run(args: argparse.Namespace) -> int:
    from ..procedural import OBJECTS

    if args.list:
        width = max(len(n) for n in OBJECTS)
        for name, spec in OBJECTS.items():
            print(f"{name:<{width}}  {spec.description}")
        return 0
    if not args.name or args.out is None:
        raise InputError("make-scene needs NAME and OUT (or --list)")
    if args.name not in OBJECTS:
        raise InputError(f"unknown scene {args.name!r}; known: {', '.join(OBJECTS)}")
    given = {f.name: getattr(args, f.name) for f in fields(SceneConfig) if hasattr(args, f.name)}
    from ..scenegen import make_scene, scene_background

    given["background"] = scene_background(",".join(given["background"]))
    cfg = SceneConfig(**given)
    meta = make_scene(args.name, args.out, cfg)
    print(
        f"{args.out}: {args.name}, {cfg.views} views {cfg.resolution}x{cfg.resolution} "
        f"(held out {meta['held_out']}), GT {meta['gt_faces']} faces, init "
        f"{meta['init_faces']} faces, Chamfer(init, GT) {meta['cd_init']:.4g} = "
        f"{100 * meta['cd_init_fraction']:.2f}% of the diagonal, {meta['seconds']:.1f} s"
    )
    return 0
