"""``mitremesh eval``: metrics and an HTML report of a mesh against a capture.

Examples::

    mitremesh eval --capture scene/ --mesh run/refined.ply --out run/eval
    mitremesh eval --capture scene/ --mesh run/refined.ply --gt scene/gt.ply \\
        --init scene/init.ply --stats run/stats.json --out run/eval --screenshot shot.png
    mitremesh eval --capture dtu_scan24/ --mesh refined.ply --dtu SampleSet/MVS_Data \\
        --scan 24 --out eval24

Writes ``OUT/metrics.json`` and a self-contained ``OUT/report.html``. Rendering metrics use
the held-out views (the capture's ``held_out`` list, else every 8th view, as 3DGS does).
A DTC capture's GT depth maps give a depth error and a Chamfer distance against the
back-projected GT depth (``geometry.*.gt_depth`` in metrics.json). For a generated scene
(a ``scene.json`` in the capture folder) the GT and initial meshes
are taken from it unless ``--gt``/``--init`` are given or ``--no-scene-meshes`` is set; a
``stats.json`` next to the mesh (a refine run folder) is used for the loss and vertex plots.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

NAME = "eval"
HELP = "evaluate a mesh: held-out PSNR/SSIM, Chamfer / DTU metrics, HTML report"

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--capture", type=Path, required=True, help="capture folder or scene XML")
    p.add_argument("--mesh", type=Path, required=True, help="mesh to evaluate (PLY/OBJ)")
    p.add_argument("--gt", type=Path, help="ground-truth mesh (Chamfer distance)")
    p.add_argument("--init", type=Path, help="initial mesh, shown and measured alongside")
    p.add_argument("--stats", type=Path, help="refine stats.json (default: next to --mesh)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument(
        "--no-scene-meshes",
        action="store_true",
        help="do not take --gt/--init from the capture's scene.json",
    )
    g = p.add_argument_group("settings")
    g.add_argument("--config", type=Path, help="TOML file of EvalConfig")
    g.add_argument("--spp", type=int, help="samples per pixel of the renders (4)")
    g.add_argument("--test-every", type=int, help="every n-th view is held out (0 = capture's)")
    g.add_argument("--report-views", type=int, help="held-out views shown in the report (4)")
    g.add_argument(
        "--background",
        help="auto | photo | black | white | R,G,B (default: the refine run's, else auto)",
    )
    g.add_argument("--downscale", type=float, default=1.0, help="image downscale on load")
    c = p.add_argument_group("Chamfer (with --gt)")
    c.add_argument("--unit", help="scene | m | cm | mm | um | diag (default scene)")
    c.add_argument("--scale", type=float, help="metres per scene unit (metric --unit)")
    c.add_argument("--cap", type=float, help="distance cap in the reported unit")
    c.add_argument("--samples", type=int, help="surface samples per mesh (100000)")
    d = p.add_argument_group("DTU protocol")
    d.add_argument("--dtu", type=Path, help="DTU evaluation folder (ObsMask/, Points/stl/)")
    d.add_argument("--scan", type=int, help="DTU scan number (with --dtu)")
    p.add_argument("--screenshot", type=Path, help="also save a headless-Chromium PNG")
    p.add_argument("--no-report", action="store_true", help="metrics.json only")


def build_config(args):
    from ..config import EvalConfig, load

    cfg = load(EvalConfig, args.config) if args.config else EvalConfig()
    for flag, field in (("spp", "spp"), ("test_every", "test_every")):
        if getattr(args, flag) is not None:
            setattr(cfg, field, getattr(args, flag))
    if args.report_views is not None:
        cfg.report_views = args.report_views
    if args.background is not None:
        cfg.background = args.background
    from ..io.background import parse_background

    parse_background(cfg.background)  # flag or TOML: InputError (exit 2) says what is expected
    for flag in ("unit", "scale", "cap", "samples"):
        if getattr(args, flag) is not None:
            setattr(cfg.chamfer, flag, getattr(args, flag))
    return cfg


def _scene_meshes(capture_dir: Path) -> dict:
    meta_path = capture_dir / "scene.json"
    if not meta_path.is_file():
        return {}
    meta = json.loads(meta_path.read_text())
    out = {}
    for key, field in (("gt", "gt_mesh"), ("init", "init_mesh")):
        if meta.get(field) and (capture_dir / meta[field]).is_file():
            out[key] = capture_dir / meta[field]
    return out


def run(args) -> int:
    from ..atomic import check_output_path
    from ..errors import InputError
    from ..lock import folder_lock

    if (args.dtu is None) != (args.scan is None):
        raise InputError("--dtu DIR and --scan N go together")
    cfg = build_config(args)
    check_output_path(args.out, [args.capture, args.mesh, args.gt, args.init, args.stats])
    with folder_lock(args.out):  # one command per output folder, as refine
        return _evaluate(args, cfg)


def _evaluate(args, cfg) -> int:
    from ..errors import InputError
    from ..evaluate.harness import evaluate_mesh
    from ..io.meshes import load_mesh
    from ..pipeline import load_capture

    capture = load_capture(args.capture, downscale=args.downscale)
    gt_path, init_path = args.gt, args.init
    if not args.no_scene_meshes and args.capture.is_dir():
        found = _scene_meshes(args.capture)
        gt_path = gt_path or found.get("gt")
        init_path = init_path or found.get("init")
    stats_path = args.stats
    if stats_path is None and (args.mesh.parent / "stats.json").is_file():
        stats_path = args.mesh.parent / "stats.json"
    stats = None
    if stats_path is not None:
        try:
            stats = json.loads(Path(stats_path).read_text())
        except json.JSONDecodeError as e:
            raise InputError(f"{stats_path}: not a JSON file ({e})") from None
    dtu_ref = None
    if args.dtu is not None:
        from ..evaluate.dtu import load_reference

        dtu_ref = load_reference(args.dtu, args.scan)
    names = {"mesh": str(args.mesh), "capture": str(args.capture)}
    for k, v in (("gt", gt_path), ("initial", init_path), ("stats", stats_path)):
        if v is not None:
            names[k] = str(v)
    result = evaluate_mesh(
        capture,
        load_mesh(args.mesh),
        args.out,
        cfg,
        gt=load_mesh(gt_path) if gt_path else None,
        initial=load_mesh(init_path) if init_path else None,
        stats=stats,
        dtu_reference=dtu_ref,
        names=names,
        write_report=not args.no_report,
    )
    print(json.dumps(summary(result), indent=1))
    print(f"wrote {args.out}/metrics.json" + ("" if args.no_report else ", report.html"))
    if args.screenshot is not None and not args.no_report:
        from ..evaluate.report import screenshot

        screenshot(args.out / "report.html", args.screenshot)
        print(f"wrote {args.screenshot}")
    return 0


def summary(result: dict) -> dict:
    """The headline numbers of an evaluation (what the command prints)."""
    out = {}
    for key in ("initial", "evaluated"):
        if key not in result["render"]:
            continue
        r = result["render"][key]
        line = {"vertices": result[key]["vertices"], "psnr": r["psnr"], "ssim": r["ssim"]}
        if "psnr_masked" in r:
            line["psnr_masked"] = r["psnr_masked"]
        geo = result["geometry"].get(key, {})
        if "chamfer" in geo:
            line["chamfer"] = geo["chamfer"]["chamfer"]
        if "dtu" in geo:
            line["dtu_overall"] = geo["dtu"]["overall"]
        if "gt_depth" in geo:
            line["chamfer_gt_depth"] = geo["gt_depth"]["chamfer"]["chamfer"]
            line["depth_abs"] = geo["gt_depth"]["depth_abs"]
        out[key] = line
    return out
