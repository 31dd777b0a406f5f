"""``mitremesh export-scene``: a capture + mesh as a Mitsuba scene XML (for ``refine --scene``).

Writes ``OUT.xml``, ``<OUT folder>/images/<sensor id>.png`` (the photos as loaded, alpha =
mask) and ``<OUT stem>_mesh.ply``. Sensor ids are the view names; ``refine --scene`` and
``load_capture`` match each sensor to the image file whose stem is its id. See
:mod:`mitremesh.render.scene_xml` for the format.
"""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "export-scene"
HELP = "write a capture and a mesh as a Mitsuba scene XML with images/ (refine --scene input)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--capture", type=Path, required=True, help="capture (NeRF/COLMAP/DTU)")
    p.add_argument("--mesh", type=Path, required=True, help="vertex-coloured mesh (PLY/OBJ)")
    p.add_argument("--out", type=Path, required=True, help="scene file to write (.xml)")
    p.add_argument("--downscale", type=float, default=1.0, help="photo downscale on load")
    p.add_argument(
        "--float-colors",
        action="store_true",
        help="float red/green/blue in the PLY (texture scale 1) instead of uchar (scale 1/255)",
    )
    p.add_argument(
        "--background", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("R", "G", "B")
    )
    p.add_argument("--spp", type=int, default=4, help="default sample count of the sensors")


def run(args) -> int:
    from ..atomic import check_output_path
    from ..errors import InputError
    from ..io.meshes import load_mesh
    from ..lock import folder_lock
    from ..pipeline import load_capture
    from ..render.scene_xml import export_capture_scene

    if args.out.suffix.lower() != ".xml":
        raise InputError(f"--out {args.out}: expected a .xml file name")
    check_output_path(args.out, [args.capture, args.mesh], folder=False)
    with folder_lock(args.out.parent):  # one command per output folder, as refine
        capture = load_capture(args.capture, downscale=args.downscale)
        mesh = load_mesh(args.mesh)
        xml = export_capture_scene(
            capture, mesh, args.out, args.float_colors, tuple(args.background), args.spp
        )
    kind = "float" if args.float_colors else "uchar (texture scale 1/255)"
    print(f"wrote {xml}: {len(capture.views)} sensors, {mesh.V} vertices, {kind} colours")
    print(f"photos in {xml.parent / 'images'}/ named <sensor id>.png; next: "
          f"mitremesh refine --scene {xml} --out OUT")  # fmt: skip
    return 0
