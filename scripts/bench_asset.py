#!/usr/bin/env python
"""Benchmark ``export-asset``: what a light textured mesh loses against the dense one.

Scenes (each skipped with a message when it cannot be made):

- ``generated``: ``mitremesh make-scene band`` (24 views at 256², white background with
  masks, every 8th view held out), its initial mesh refined with the ``synthetic`` preset
  (``--generated-iterations`` steps);
- ``dtu``: the real DTU scan 65 capture in ``../shared/data/captures/dtu_scan65`` (49 photos
  1600x1200 with masks, loaded at ``--downscale`` 4, every 8th view held out), a visual hull
  (``mitremesh init --masks``) refined with the ``synthetic`` preset
  (``--dtu-iterations`` steps).

Both refined meshes are made by this script with the command line a user would run and
cached under ``--out`` (reruns reuse them). Rows, per scene, all rendered by the same
integrator at the same spp and seeds and compared with the held-out photos over the
capture's background (masked PSNR/SSIM inside the masks):

- ``dense``: the refined vertex-coloured mesh (a);
- ``vc_<N>``: decimated to N faces (quadric error, pymeshlab), colours of the nearest dense
  surface point (b);
- ``tex_<N>``: the same mesh with a UV atlas and a ``--texture``² texture baked from the
  dense mesh's colours (export-asset's default ``--bake mesh``) (c);
- ``tex_photos_<N>``: the same atlas baked from the training photos projected onto the light
  mesh (``--bake photos``) (c, the other source; ``--no-photos`` skips it);
- ``ft_<N>``: that texture fine-tuned by differentiable rendering, ``--finetune`` steps (d).

Also per row: vertices, faces, the size of its GLB file (vertex colours for a and b, the
textured asset for c and d), the Khronos glTF validator's counts for the textured GLBs
(when node and the npm package are installed) and the seconds spent making it. ``OUT/<scene>/views.png``
shows one held-out view: photo | dense | textured at the smallest face budget. Top-level keys (from the DTU
scene when it ran, else the generated one; ``headline_scene`` says which):
``asset_psnr_gap_20k_db`` = PSNR(a) - max(PSNR(c), PSNR(d)) at 20k faces (target <= 0.1 dB;
both sources of c count),
``asset_ssim_gap_20k`` likewise for SSIM (target <= 0.01).

Usage::

    python scripts/bench_asset.py --json out/bench_asset.json [--scenes generated,dtu]
        [--faces 50000,20000] [--texture 2048] [--finetune 200] [--quick]

``--quick``: generated scene only at 96², 12 views, 30 refine steps, 512² texture, faces
3000,1500, 20 fine-tuning steps (a smoke test of the script, not a measurement).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mitremesh.asset import AssetConfig, FinetuneConfig, asset_metrics, finetune_asset, make_asset
from mitremesh.atomic import write_json_atomic
from mitremesh.io.meshes import load_mesh, save_mesh
from mitremesh.io.textured import save_textured, validate_glb
from mitremesh.optimize.report import before_after_png, render_metrics
from mitremesh.pipeline import load_capture
from mitremesh.render.renderer import MeshRenderer

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("MITREMESH_SHARED_DATA", ROOT.parent / "shared" / "data"))
DTU = SHARED / "captures" / "dtu_scan65"
METRICS = ("psnr_masked", "ssim_masked", "psnr", "ssim")


def _cli(*args: str, log: Path) -> None:
    """Run ``mitremesh ARGS`` (as a user would), its output into ``log``."""
    cmd = [sys.executable, "-m", "mitremesh", *args]
    with open(log, "w") as f:
        r = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed (exit {r.returncode}); see {log}")


def generated_scene(out: Path, res: int, views: int, iterations: int) -> tuple[Path, Path, dict]:
    """(capture folder, refined mesh, info) of the generated scene, cached in ``out``."""
    scene, refined = out / "scene", out / "refine" / "refined.ply"
    if not (scene / "transforms.json").is_file():
        _cli("make-scene", "band", str(scene), "--views", str(views), "--res", str(res),
             "--background", "white", log=out / "make_scene.log")  # fmt: skip
    if not refined.is_file():
        _cli("refine", "--capture", str(scene), "--mesh", str(scene / "init.ply"),
             "--iterations", str(iterations), "--out", str(refined.parent), "--quiet",
             log=out / "refine.log")  # fmt: skip
    return scene, refined, {"scene": "band", "resolution": res, "views": views,
                            "refine_iterations": iterations}  # fmt: skip


def dtu_scene(out: Path, downscale: float, iterations: int) -> tuple[Path, Path, dict]:
    """(capture folder, refined mesh, info) of DTU scan 65, cached in ``out``."""
    init, refined = out / "init.ply", out / "refine" / "refined.ply"
    if not init.is_file():
        _cli("init", "--capture", str(DTU), "--masks", "--downscale", str(downscale),
             "--out", str(init), "--quiet", log=out / "init.log")  # fmt: skip
    if not refined.is_file():
        _cli("refine", "--capture", str(DTU), "--mesh", str(init), "--downscale",
             str(downscale), "--iterations", str(iterations), "--out", str(refined.parent),
             "--quiet", log=out / "refine.log")  # fmt: skip
    return DTU, refined, {"capture": str(DTU), "downscale": downscale,
                          "refine_iterations": iterations}  # fmt: skip


def _metrics(m: dict) -> dict:
    return {k: float(m[k]) for k in METRICS if k in m}


def _glb_size(path: Path, mesh) -> int:
    """Bytes of ``mesh`` written as GLB: a vertex-coloured Mesh or a TexturedMesh."""
    (save_mesh if hasattr(mesh, "attrs") else save_textured)(path, mesh)
    return path.stat().st_size


def _row(metrics: dict, mesh, path: Path, seconds: float, **extra) -> dict:
    """One table row: metrics, counts, the GLB size of ``mesh`` written to ``path`` and,
    for a textured mesh, the Khronos validator's error and warning counts."""
    row = {**_metrics(metrics), "vertices": mesh.V, "faces": mesh.F,
           "glb_bytes": _glb_size(path, mesh), "seconds": seconds, **extra}  # fmt: skip
    if not hasattr(mesh, "attrs"):
        issues = validate_glb(path)
        row["gltf_validator"] = (
            issues if isinstance(issues, str)
            else {k: issues[k] for k in ("numErrors", "numWarnings", "numInfos", "numHints")}
        )  # fmt: skip
    return row


def _face_rows(dense, capture, renderer, n: int, args, out: Path, rows: dict, shots: dict):
    """Rows vc_n, tex_n, ft_n (and dense, the first time) into ``rows``; the first held-out
    view's renders into ``shots``."""
    t0 = time.perf_counter()
    res = make_asset(dense, capture, AssetConfig(faces=n, texture=args.texture))
    made = time.perf_counter() - t0
    ids, bg, v = capture.test_ids, res.background, capture.test_ids[0]
    if "dense" not in rows:  # over the same background as the assets
        m, r = render_metrics(renderer, capture, dense, ids, background=bg)
        rows["dense"], shots["dense"] = _row(m, dense, out / "dense.glb", 0.0), r[v]
        shots["photo"] = bg.photo(capture.views[v])
    m, r = render_metrics(renderer, capture, res.light, ids, background=bg)
    sec = res.report["seconds"]
    rows[f"vc_{n}"] = _row(m, res.light, out / f"vc_{n}.glb", sec["decimate"])
    shots[f"vc_{n}"] = r[v]
    m, r = asset_metrics(res, capture)
    split = dict(sec)
    rows[f"tex_{n}"] = _row(m, res.asset, out / f"tex_{n}.glb", made, seconds_split=split)
    shots[f"tex_{n}"] = r[v]
    if args.photos:
        t0 = time.perf_counter()
        cfg = AssetConfig(faces=n, texture=args.texture, bake="photos")
        photo = make_asset(dense, capture, cfg)
        m, _ = asset_metrics(photo, capture)
        path, sec = out / f"tex_photos_{n}.glb", time.perf_counter() - t0
        rows[f"tex_photos_{n}"] = _row(
            m, photo.asset, path, sec, seconds_split=photo.report["seconds"]
        )
    if args.finetune > 0:
        tune = finetune_asset(res, capture, FinetuneConfig(steps=args.finetune))
        m, r = asset_metrics(res, capture)
        extra = {"finetune_steps": tune.steps, "loss_first": tune.losses[0],
                 "loss_last": tune.losses[-1]}  # fmt: skip
        rows[f"ft_{n}"] = _row(m, res.asset, out / f"ft_{n}.glb", made + tune.seconds, **extra)
        shots[f"ft_{n}"] = r[v]


def _picture(path: Path, shots: dict, rows: dict, n: int, mask) -> None:
    """photo | dense | textured (fine-tuned when run) of one held-out view, cropped to
    the object."""
    best = f"ft_{n}" if f"ft_{n}" in shots else f"tex_{n}"
    ys, xs = np.nonzero(mask)
    pad = 8
    box = (
        slice(max(ys.min() - pad, 0), ys.max() + pad),
        slice(max(xs.min() - pad, 0), xs.max() + pad),
    )
    tuned = ", fine-tuned" if best.startswith("ft_") else ""
    labels = ("photo (held out)", f"dense {rows['dense']['faces'] // 1000}k faces",
              f"textured {n // 1000}k faces{tuned}")  # fmt: skip
    before_after_png(path, [shots["photo"][box]], [shots["dense"][box]], [shots[best][box]], labels)


def bench_scene(capture_dir: Path, refined: Path, downscale: float, args, out: Path) -> dict:
    """Rows a-d of one scene (see the module doc) and ``out/views.png``."""
    capture = load_capture(capture_dir, downscale=downscale)
    dense = load_mesh(refined).with_attrs(["color"])
    rows, shots = {}, {}
    renderer = MeshRenderer(capture.cameras)
    for n in args.faces:
        _face_rows(dense, capture, renderer, n, args, out, rows, shots)
        print_rows(rows)
    mask = capture.views[capture.test_ids[0]].mask
    if mask is not None:
        _picture(out / "views.png", shots, rows, min(args.faces), mask)
    return rows


def gaps(rows: dict, n: int) -> dict:
    """PSNR/SSIM gap of the best textured row at ``n`` faces to the dense row."""
    best = [rows[k] for k in (f"tex_{n}", f"tex_photos_{n}", f"ft_{n}") if k in rows]
    if "dense" not in rows or not best:
        return {}
    return {
        "psnr_gap_db": rows["dense"]["psnr_masked"] - max(r["psnr_masked"] for r in best),
        "ssim_gap": rows["dense"]["ssim_masked"] - max(r["ssim_masked"] for r in best),
        "vc_psnr_gap_db": rows["dense"]["psnr_masked"]
        - rows.get(f"vc_{n}", {}).get("psnr_masked", float("nan")),
    }


def print_rows(rows: dict) -> None:
    head = f"{'row':<16} {'PSNRm':>7} {'SSIMm':>7} {'verts':>8} {'faces':>8} {'GLB MB':>7} {'s':>7}"
    print(head)
    for name, r in rows.items():
        print(f"{name:<16} {r['psnr_masked']:7.3f} {r['ssim_masked']:7.4f} {r['vertices']:8d} "
              f"{r['faces']:8d} {r['glb_bytes'] / 1e6:7.2f} {r['seconds']:7.1f}")  # fmt: skip
    sys.stdout.flush()


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--json", type=Path, help="write the results here")
    p.add_argument("--out", type=Path, default=ROOT / "out" / "bench_asset", help="cache folder")
    p.add_argument("--scenes", default="generated,dtu", help="comma list: generated, dtu")
    p.add_argument("--faces", default="50000,20000", help="face budgets (comma list)")
    p.add_argument("--texture", type=int, default=2048)
    p.add_argument("--finetune", type=int, default=200, help="fine-tuning steps (0 = row d off)")
    p.add_argument("--no-photos", dest="photos", action="store_false",
                   help="skip the tex_photos rows (--bake photos)")  # fmt: skip
    p.add_argument("--downscale", type=float, default=4.0, help="DTU photo downscale")
    p.add_argument("--dtu-iterations", type=int, default=300)
    p.add_argument("--generated-iterations", type=int, default=200)
    p.add_argument("--res", type=int, default=256, help="generated scene resolution")
    p.add_argument("--views", type=int, default=24, help="generated scene views")
    p.add_argument("--quick", action="store_true", help="smoke test (module doc)")
    args = p.parse_args(argv)
    if args.quick:
        args.scenes, args.faces, args.texture, args.finetune = "generated", "3000,1500", 512, 20
        args.res, args.views, args.generated_iterations = 96, 12, 30
        args.out = Path(tempfile.mkdtemp(prefix="bench_asset_quick_"))
    args.faces = [int(f) for f in str(args.faces).split(",")]
    args.scenes = [s.strip() for s in args.scenes.split(",") if s.strip()]
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    result = {"machine": platform.machine(), "cpus": os.cpu_count(), "faces": args.faces,
              "texture": args.texture, "finetune_steps": args.finetune, "scenes": {}}  # fmt: skip
    for name in args.scenes:
        out = args.out / name
        out.mkdir(parents=True, exist_ok=True)
        if name == "dtu" and not (DTU / "cameras_sphere.npz").is_file():
            print(f"[dtu] skipped: {DTU} not present")
            result["scenes"]["dtu"] = {"skipped": f"{DTU} not present"}
            continue
        t0 = time.perf_counter()
        if name == "dtu":
            capture_dir, refined, info = dtu_scene(out, args.downscale, args.dtu_iterations)
            downscale = args.downscale
        else:
            capture_dir, refined, info = generated_scene(
                out, args.res, args.views, args.generated_iterations
            )
            downscale = 1.0
        info["seconds_prepare"] = time.perf_counter() - t0
        print(f"[{name}] {refined}")
        rows = bench_scene(capture_dir, refined, downscale, args, out)
        result["scenes"][name] = {**info, "rows": rows,
                                  **{f"gap_{n}": gaps(rows, n) for n in args.faces}}  # fmt: skip
        if args.json:
            write_json_atomic(args.json, result)
    head = next((s for s in ("dtu", "generated") if "rows" in result["scenes"].get(s, {})), None)
    n = 20000 if 20000 in args.faces else min(args.faces)
    if head is not None:
        g = result["scenes"][head][f"gap_{n}"]
        result.update(headline_scene=head, headline_faces=n,
                      asset_psnr_gap_20k_db=g.get("psnr_gap_db"), asset_ssim_gap_20k=g.get("ssim_gap"),
                      vertex_color_psnr_gap_20k_db=g.get("vc_psnr_gap_db"))  # fmt: skip
        print(json.dumps({k: result[k] for k in result if k.startswith(("asset_", "headline"))},
                         indent=1))  # fmt: skip
    if args.json:
        write_json_atomic(args.json, result)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
