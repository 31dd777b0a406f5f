#!/usr/bin/env python
"""Benchmark relighting on the generated lit scene (the columns of the paper's Table 4).

Scene: ``mitremesh make-scene lit`` (the band object; GT base colour / roughness /
metallic per vertex; photos path-traced under ``../shared/data/envmaps/envmap3.exr``, or a
generated sky when the shared folder is absent), 24 views with every 4th held out (6 test
views), resolution 256 (make-scene's default; below ~1 pixel per vertex the photos cannot
resolve per-vertex materials and fine-tuning stops helping). Relit under ``envmap6.exr``
and ``envmap12.exr`` (generated skies turned by 120°/240° when absent; flagged in the JSON).

The mesh is, by default, what a user has: the scene's coarse initial mesh **refined**
against the lit photos (``refine`` with the ``synthetic`` preset, ``--refine-iterations``
steps; ``--mesh gt|init|PATH`` for another mesh). Rows, all on that mesh:

- ``estimate`` (the headline): no material cloud, the path of ``mitremesh relight
  --capture`` (:func:`mitremesh.relight.relight` with photos and their light): albedo and
  roughness initialized per vertex by :func:`mitremesh.relight.shading.shading_init` (a fit
  over the training views against path-traced shading), then fitted to the training photos;
- ``gt_cloud``: a cloud made **from the GT materials** by
  :func:`mitremesh.bench.materials.synthetic_cloud` (a stand-in for R3DG, which cannot run here:
  surface points, logit-space noise 0.25 on base colour and 0.3 on roughness, position
  jitter 0.2% of the diagonal, normal noise 0.1), written in R3DG's PLY layout and read
  back, transferred by k-NN (no fitting);
- ``gt_cloud+ft``: the same, then material fine-tuning against the training photos;
- ``gt_nearest`` (the ceiling of this mesh): the exact GT materials of the nearest GT vertex,
  the ceiling that the mesh's geometry and vertex density allow.

Metrics on the held-out views, inside the GT object mask, on sRGB-encoded values:

- ``relit_psnr_masked_srgb``: ours relit vs the GT mesh and materials relit under the same
  env maps with an **independent** Monte-Carlo seed (so render noise counts, as it would
  against a real photo); target >= 28;
- ``albedo_psnr_masked_srgb``: per-pixel base colour of a ray cast (pixels hit by both
  meshes) after per-channel median-ratio scale alignment; target >= 25;
- ``roughness_mse`` on the same pixels.

Also reported per row: the linear full-frame numbers of earlier versions
(``relit_psnr_linear_full``, ``relit_psnr_linear_masked``, ``albedo_psnr_linear``, raw and
aligned), relit SSIM, NVS PSNR (ours under the training light vs the held-out photos), time.

Where accuracy is lost, stage by stage: ``--mesh gt --rows gt_nearest,estimate`` (GT
materials on the GT mesh = the Monte-Carlo noise floor; estimated on the GT mesh = the
estimator's error) next to the default run (GT / estimated materials on the refined mesh).
The JSON is rewritten after every row (``rows_pending``, ``complete``).

Usage::

    python scripts/bench_relight.py [--json out.json] [--res 256] [--quick]

``--quick``: 64 px, 12 views, 60 refine steps, 30/150 fitting iterations.

Timings on shared machines are noisy; compare rows within one run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from mitremesh import config
from mitremesh.atomic import write_text_atomic
from mitremesh.bench.materials import synthetic_cloud
from mitremesh.config import RelightConfig
from mitremesh.io.images import linear_to_srgb
from mitremesh.io.meshes import load_mesh
from mitremesh.metrics import chamfer, psnr, ssim
from mitremesh.optimize.refine import refine
from mitremesh.pipeline import load_capture
from mitremesh.relight import (
    Envmap,
    fit_materials,
    load_r3dg,
    relight,
    render_relit,
    save_r3dg,
    transfer_materials,
)
from mitremesh.relight.scene import attribute_maps

ROOT = Path(__file__).resolve().parents[1]
ENVMAPS = ROOT.parent / "shared" / "data" / "envmaps"
#: Seed offset of the GT reference renders (independent of the seeds of ours).
REF_SEED = 1_000_003
HEADLINE = ("relit_psnr_masked_srgb", "albedo_psnr_masked_srgb", "roughness_mse")
CONFIG_KEYS = ("iterations", "estimate_iterations", "estimate_init", "lr", "spp_train",
               "spp_render", "smooth_weight", "views_per_iter", "average_from")  # fmt: skip


def make_lit_scene(out: Path, res: int, views: int) -> Path:
    from mitremesh.scenegen import make_scene

    try:
        from mitremesh.config import SceneConfig
    except ImportError:  # older layout
        from mitremesh.scenegen import SceneConfig
    make_scene("lit", out, SceneConfig(views=views, resolution=res, held_out_every=4))
    return out


def relight_envmaps(base: np.ndarray) -> tuple[list[Envmap], bool]:
    envs = []
    for name in ("envmap6", "envmap12"):
        p = ENVMAPS / f"{name}.exr"
        if p.is_file():
            envs.append(Envmap.load(p, base=base))
    if len(envs) == 2:
        return envs, True
    skies = [Envmap.load("sky", rotation_deg=a, base=base) for a in (120.0, 240.0)]
    for e, a in zip(skies, (120, 240)):
        e.name = f"sky_rot{a}"
    return skies, False


def aligned_scale(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """(3,) per-channel median of gt/pred (the usual albedo scale alignment)."""
    ok = pred > 1e-4
    return np.array([np.median(gt[ok[:, c], c] / pred[ok[:, c], c]) for c in range(3)])


def psnr_values(pred: np.ndarray, ref: np.ndarray) -> float:
    """PSNR (dB) of two arrays of values in [0, 1] (any equal shapes)."""
    mse = float(((pred - ref) ** 2).mean())
    return float("inf") if mse == 0 else float(10 * np.log10(1.0 / mse))


def material_metrics(mesh, gt, cams) -> dict:
    """Albedo PSNR (linear raw / aligned, sRGB aligned) and roughness MSE on the pixels of
    the held-out views that both meshes cover."""
    preds, gts, rp, rg = [], [], [], []
    for cam in cams:
        mg, g, _ = attribute_maps(gt, cam, ("base_color", "roughness"))
        mp, p, _ = attribute_maps(mesh, cam, ("base_color", "roughness"))
        m = mg & mp
        preds.append(p["base_color"][m])
        gts.append(g["base_color"][m])
        rp.append(p["roughness"][m])
        rg.append(g["roughness"][m])
    pred, ref = np.concatenate(preds), np.concatenate(gts)
    s = aligned_scale(pred, ref)
    aligned = (pred * s).clip(0, 1)
    return {
        "albedo_psnr_masked_srgb": psnr_values(linear_to_srgb(aligned), linear_to_srgb(ref)),
        "albedo_psnr_linear": psnr_values(pred, ref),
        "albedo_psnr_linear_aligned": psnr_values(aligned, ref),
        "albedo_scale": s.round(4).tolist(),
        "roughness_mse": float(((np.concatenate(rp) - np.concatenate(rg)) ** 2).mean()),
    }


def relit_metrics(pred: dict, ref: dict, masks: list) -> dict:
    """Relit PSNR/SSIM per env map and overall: sRGB inside the GT masks (the headline),
    and the linear full-frame / masked numbers."""
    out, srgb, full, masked, ss = {}, [], [], [], []
    for name in ref:
        for a, b, m in zip(pred[name], ref[name], masks):
            a, b = np.clip(a, 0, 1), np.clip(b, 0, 1)
            sa, sb = linear_to_srgb(a), linear_to_srgb(b)
            srgb.append(psnr(sa, sb, m))
            full.append(psnr(a, b))
            masked.append(psnr(a, b, m))
            ss.append(ssim(sa, sb))
        out[f"relit_psnr_masked_srgb_{name}"] = float(np.mean(srgb[-len(masks) :]))
    out["relit_psnr_masked_srgb"] = float(np.mean(srgb))
    out["relit_psnr_linear_full"] = float(np.mean(full))
    out["relit_psnr_linear_masked"] = float(np.mean(masked))
    out["relit_ssim_srgb"] = float(np.mean(ss))
    return out


def refined_mesh(capture, init, iterations: int) -> tuple:
    """The initial mesh refined against the (lit) photos, as ``mitremesh refine`` does;
    returns (mesh with its vertex colours, seconds)."""
    cfg = config.preset("synthetic")
    cfg.iterations = iterations
    cfg.checkpoint_every = 0
    t0 = time.perf_counter()
    res = refine(capture, init, cfg, progress=False)
    return res.mesh.with_attrs(["color"]), time.perf_counter() - t0


def choose_mesh(arg: str, scene_dir: Path, meta: dict, capture, gt, iterations: int):
    """(mesh, info) for ``--mesh`` gt | init | refined | PATH."""
    if arg == "gt":
        return gt.with_attrs([]), {}
    init = load_mesh(scene_dir / meta["init_mesh"])
    if arg == "init":
        return init.with_attrs([]), {}
    if arg == "refined":
        mesh, sec = refined_mesh(capture, init, iterations)
        info = {"refine_iterations": iterations, "seconds_refine": sec}
        info.update(cd_init=chamfer(init, gt)["mean"], cd_refined=chamfer(mesh, gt)["mean"])
        return mesh, info
    return load_mesh(arg), {}


def gt_nearest_materials(mesh, gt):
    """``mesh`` with the GT materials of the nearest GT vertex (no noise, no fitting)."""
    from scipy.spatial import cKDTree

    _, nn = cKDTree(gt.positions).query(mesh.positions)
    out = mesh.with_attrs([])
    for name in ("base_color", "roughness", "metallic"):
        out.set_attr(name, gt.attrs[name][nn])
    return out


def material_row(row: str, mesh, cloud, train, train_env, cams, envs, cfg, gt) -> tuple:
    """(relit renders, mesh with materials, info) of one row."""
    info: dict = {}
    t = time.perf_counter()
    if row == "estimate":  # the user path without a cloud: mitremesh relight --capture
        res = relight(mesh, envs, cams, None, train, train_env, cfg)
        info.update(
            seconds_fit=res.seconds["fit"],
            iterations=res.fit.iterations,
            albedo_init_scale=res.fit.albedo_scale,
            seconds_render_per_view=res.seconds["render"] / (len(cams) * len(envs)),
        )
        return res.images, res.mesh, info
    if row == "gt_nearest":
        m = gt_nearest_materials(mesh, gt)
    elif row in ("gt_cloud", "gt_cloud+ft"):
        m, rep = transfer_materials(mesh.with_attrs([]), cloud, cfg.knn, cfg.normal_cos)
        info["transfer_method"] = rep.method
        info["seconds_transfer"] = time.perf_counter() - t
    else:
        raise SystemExit(f"unknown row {row!r}")
    if row == "gt_cloud+ft":
        t1 = time.perf_counter()
        m, fit = fit_materials(m, train, train_env, cfg)
        info["seconds_fit"] = time.perf_counter() - t1
        info["iterations"] = fit.iterations
    t1 = time.perf_counter()
    relit = render_relit(m, cams, envs, cfg.spp_render, cfg.max_depth, cfg.seed)
    info["seconds_render_per_view"] = (time.perf_counter() - t1) / (len(cams) * len(envs))
    return relit, m, info


def parse_args():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--scene", type=Path, help="existing lit scene folder (else generated)")
    ap.add_argument("--res", type=int, default=256, help="image size of the generated scene")
    ap.add_argument("--views", type=int, default=24, help="views of the generated scene")
    ap.add_argument(
        "--mesh", default="refined", help="refined | gt | init | PATH: the mesh given materials"
    )
    ap.add_argument("--refine-iterations", type=int, help="refine steps for --mesh refined (300)")
    ap.add_argument("--iterations", type=int, help="fine-tuning iterations (100)")
    ap.add_argument("--estimate-iterations", type=int, help="estimation iterations (300)")
    ap.add_argument("--spp", type=int, default=64, help="relit render spp (ours)")
    ap.add_argument("--ref-spp", type=int, default=256, help="spp of the GT reference renders")
    ap.add_argument(
        "--rows", default="estimate,gt_nearest,gt_cloud,gt_cloud+ft", help="comma-separated"
    )
    ap.add_argument("--smooth", type=float, help="override RelightConfig.smooth_weight")
    ap.add_argument("--quick", action="store_true", help="64 px, 12 views, fewer iterations")
    args = ap.parse_args()
    if args.quick:
        args.res, args.views = 64, 12
    if args.refine_iterations is None:
        args.refine_iterations = 60 if args.quick else 300
    return args


def relight_config(args) -> RelightConfig:
    cfg = RelightConfig(spp_render=args.spp)
    if args.quick:
        cfg.iterations, cfg.estimate_iterations = 30, 150
    if args.iterations is not None:
        cfg.iterations = args.iterations
    if args.estimate_iterations is not None:
        cfg.estimate_iterations = args.estimate_iterations
    if args.smooth is not None:
        cfg.smooth_weight = args.smooth
    return cfg


def main() -> int:
    args = parse_args()
    cfg = relight_config(args)
    t0 = time.perf_counter()
    tmp = tempfile.TemporaryDirectory(prefix="bench_relight_")
    scene_dir = args.scene or make_lit_scene(Path(tmp.name) / "lit", args.res, args.views)
    t_scene = time.perf_counter() - t0
    meta = json.loads((scene_dir / "scene.json").read_text())
    capture = load_capture(scene_dir)
    gt = load_mesh(scene_dir / meta["gt_mesh"])
    base = np.asarray(meta.get("envmap_to_world", np.eye(4)), dtype=np.float64)
    train_env = Envmap.load(scene_dir / meta["envmap"], base=base)
    envs, shared = relight_envmaps(base)
    mesh, mesh_info = choose_mesh(args.mesh, scene_dir, meta, capture, gt, args.refine_iterations)
    train, test = capture.train_views, capture.test_views
    cams = [v.camera for v in test]

    t = time.perf_counter()
    ref = render_relit(gt, cams, envs, args.ref_spp, cfg.max_depth, cfg.seed + REF_SEED)
    t_ref = time.perf_counter() - t
    masks = [attribute_maps(gt, c, ())[0] for c in cams]

    rows: dict[str, dict] = {}
    wanted = args.rows.split(",")
    cloud = None
    if any(r.startswith("gt_cloud") for r in wanted):
        cloud_file = Path(tmp.name) / "cloud_from_gt.ply"
        save_r3dg(cloud_file, synthetic_cloud(gt, seed=1))
        cloud = load_r3dg(cloud_file)
    header = {
        "scene": str(args.scene or "generated lit scene (temporary)"),
        "resolution": int(capture.views[0].camera.width),
        "train_views": len(train),
        "test_views": len(test),
        "mesh": args.mesh,
        **mesh_info,
        "vertices": mesh.V,
        "train_envmap": meta.get("envmap_source", str(train_env.path)),
        "relight_envmaps": [e.name for e in envs],
        "shared_envmaps": shared,
        "reference": f"GT mesh and materials, {args.ref_spp} spp, seed offset {REF_SEED} "
        "(independent of ours)",
        "gt_cloud_input": "synthetic cloud from GT materials (R3DG cannot run here): logit "
        "noise 0.25 (base colour) / 0.3 (roughness), jitter 0.2% of the diagonal, normal "
        "noise 0.1",
        "config": {k: getattr(cfg, k) for k in CONFIG_KEYS},
        "seconds_scene": t_scene,
        "seconds_reference_renders": t_ref,
    }
    result = write_result(args.json, header, rows, wanted)
    for row in wanted:
        t = time.perf_counter()
        relit, m, info = material_row(row, mesh, cloud, train, train_env, cams, envs, cfg, gt)
        nvs = render_relit(m, cams, [train_env], cfg.spp_render, cfg.max_depth, cfg.seed)
        info["nvs_psnr"] = float(
            np.mean([psnr(np.clip(a, 0, 1), v.image) for a, v in zip(nvs[train_env.name], test)])
        )
        info.update(material_metrics(m, gt, cams))
        info.update(relit_metrics(relit, ref, masks))
        info["seconds"] = time.perf_counter() - t
        rows[row] = info
        print(f"[{row}] done in {info['seconds']:.1f} s", flush=True)
        result = write_result(args.json, header, rows, wanted)  # a killed run keeps its rows

    main_row = result["main_row"]
    print_table(rows, result, main_row)
    tmp.cleanup()
    return 0


def write_result(path: Path | None, header: dict, rows: dict, wanted: list[str]) -> dict:
    """The result so far (header, headline keys of the main row once it is done, rows),
    written atomically to ``path`` after every row; ``complete`` says whether all rows are
    in."""
    main_row = "estimate" if "estimate" in wanted else wanted[0]
    result = {
        **header,
        "main_row": main_row,
        **({k: rows[main_row][k] for k in HEADLINE} if main_row in rows else {}),
        "rows": rows,
        "rows_pending": [r for r in wanted if r not in rows],
        "complete": all(r in rows for r in wanted),
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "load_average": list(os.getloadavg()),
    }
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, json.dumps(result, indent=1))
    return result


def print_table(rows: dict, result: dict, main_row: str) -> None:
    cols = [
        ("relit_psnr_masked_srgb", "relit sRGB", "{:.2f}"),
        ("albedo_psnr_masked_srgb", "albedo sRGB", "{:.2f}"),
        ("roughness_mse", "rough MSE", "{:.4f}"),
        ("relit_psnr_linear_full", "relit lin", "{:.2f}"),
        ("albedo_psnr_linear", "albedo lin", "{:.2f}"),
        ("relit_ssim_srgb", "relit SSIM", "{:.4f}"),
        ("nvs_psnr", "NVS PSNR", "{:.2f}"),
        ("seconds", "time s", "{:.1f}"),
    ]
    print(f"{'row':12s} " + " ".join(f"{h:>11s}" for _, h, _ in cols))
    for name, r in rows.items():
        print(f"{name:12s} " + " ".join(f"{f.format(r[k]):>11s}" for k, _, f in cols))
    print(
        f"targets: relit PSNR (masked, sRGB) >= 28, albedo PSNR (masked, sRGB, aligned) >= 25 "
        f"(row {main_row}: {result['relit_psnr_masked_srgb']:.2f}, "
        f"{result['albedo_psnr_masked_srgb']:.2f}; roughness MSE {result['roughness_mse']:.4f})"
    )


if __name__ == "__main__":
    raise SystemExit(main())
