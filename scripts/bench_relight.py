#!/usr/bin/env python
"""Benchmark relighting on the generated lit scene (the columns of the paper's Table 4).

Scene: ``mitremesh make-scene lit`` (the band object; GT base colour / roughness /
metallic per vertex; photos path-traced under ``../shared/data/envmaps/envmap3.exr``, or a
generated sky when the shared folder is absent), 24 views with every 4th held out (6 test
views), resolution 256 (make-scene's default; below ~1 pixel per vertex the photos cannot
resolve per-vertex materials and fine-tuning stops helping). Materials go onto the
GT geometry by default (``--mesh init|PATH`` for another mesh). Relit under
``envmap6.exr`` and ``envmap12.exr`` (generated skies turned by 120°/240° when absent;
flagged in the JSON).

Rows:

- ``r3dg``: a **synthetic** R3DG cloud (we cannot run R3DG here) made from the GT materials
  by :func:`mitremesh.bench.materials.synthetic_cloud` — surface points (as many as GT vertices,
  not at the vertices), logit-space Gaussian noise (std 0.25 on base colour, 0.3 on
  roughness), position jitter (std 0.2% of the bounding-box diagonal), normal noise (0.1)
  — written in R3DG's PLY layout and read back, then transferred by k-NN (no fitting);
- ``r3dg+ft``: the same, then material fine-tuning against the training photos;
- ``estimate``: no cloud; materials estimated from the photos alone (albedo initialized
  from colours projected from the photos, roughness 0.5).

Metrics on the held-out views: albedo PSNR (per-pixel base colour of a ray cast, inside the
GT mask; raw and after per-channel median-ratio scale alignment, both reported), roughness
MSE (same pixels), relit PSNR/SSIM (GT materials and ours rendered with the same
integrator, spp and seed; full image on the black background, and PSNR inside the mask),
NVS PSNR (ours under the training light vs the held-out photos), time.

Usage::

    python scripts/bench_relight.py [--json out.json] [--res 256] [--quick]

About 11 minutes on 2 busy cores at 256 px (``--quick``: 64 px, about a minute).

Timings on shared machines are noisy; compare rows within one run.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from mitremesh.bench.materials import synthetic_cloud
from mitremesh.config import RelightConfig
from mitremesh.io.meshes import load_mesh
from mitremesh.metrics import psnr, ssim
from mitremesh.pipeline import load_capture
from mitremesh.relight import (
    Envmap,
    estimate_materials,
    fit_materials,
    load_r3dg,
    render_relit,
    save_r3dg,
    transfer_materials,
)
from mitremesh.relight.finetune import colors_from_photos
from mitremesh.relight.scene import attribute_maps

ROOT = Path(__file__).resolve().parents[1]
ENVMAPS = ROOT.parent / "shared" / "data" / "envmaps"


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


def material_metrics(mesh, gt, cams) -> dict:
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
    mse = float(((pred - ref) ** 2).mean())
    mse_al = float((((pred * s).clip(0, 1) - ref) ** 2).mean())
    return {
        "albedo_psnr": float(10 * np.log10(1.0 / mse)),
        "albedo_psnr_aligned": float(10 * np.log10(1.0 / mse_al)),
        "albedo_scale": s.round(4).tolist(),
        "roughness_mse": float(((np.concatenate(rp) - np.concatenate(rg)) ** 2).mean()),
    }


def relit_metrics(pred: dict, ref: dict, masks: list) -> dict:
    out, full, masked, ss = {}, [], [], []
    for name in ref:
        p = [psnr(np.clip(a, 0, 1), np.clip(b, 0, 1)) for a, b in zip(pred[name], ref[name])]
        pm = [
            psnr(np.clip(a, 0, 1), np.clip(b, 0, 1), m)
            for a, b, m in zip(pred[name], ref[name], masks)
        ]
        s = [ssim(np.clip(a, 0, 1), np.clip(b, 0, 1)) for a, b in zip(pred[name], ref[name])]
        out[f"relit_psnr_{name}"] = float(np.mean(p))
        full += p
        masked += pm
        ss += s
    out["relit_psnr"] = float(np.mean(full))
    out["relit_psnr_masked"] = float(np.mean(masked))
    out["relit_ssim"] = float(np.mean(ss))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--scene", type=Path, help="existing lit scene folder (else generated)")
    ap.add_argument("--res", type=int, default=256, help="image size of the generated scene")
    ap.add_argument("--views", type=int, default=24, help="views of the generated scene")
    ap.add_argument("--mesh", default="gt", help="gt | init | PATH: the mesh given materials")
    ap.add_argument("--iterations", type=int, help="fine-tuning iterations (100)")
    ap.add_argument("--estimate-iterations", type=int, help="estimation iterations (300)")
    ap.add_argument("--spp", type=int, default=64, help="relit render spp")
    ap.add_argument("--rows", default="r3dg,r3dg+ft,estimate", help="comma-separated rows")
    ap.add_argument("--smooth", type=float, help="override RelightConfig.smooth_weight")
    ap.add_argument("--quick", action="store_true", help="64 px, 12 views, 30/60 iterations")
    args = ap.parse_args()

    cfg = RelightConfig(spp_render=args.spp)
    if args.quick:
        args.res, args.views = 64, 12
        cfg.iterations, cfg.estimate_iterations = 30, 60
    if args.iterations is not None:
        cfg.iterations = args.iterations
    if args.estimate_iterations is not None:
        cfg.estimate_iterations = args.estimate_iterations
    if args.smooth is not None:
        cfg.smooth_weight = args.smooth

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
    mesh_arg = args.mesh
    if mesh_arg == "gt":
        mesh = gt.with_attrs([])
    elif mesh_arg == "init":
        mesh = load_mesh(scene_dir / meta["init_mesh"]).with_attrs([])
    else:
        mesh = load_mesh(mesh_arg).with_attrs([])
    train, test = capture.train_views, capture.test_views
    cams = [v.camera for v in test]

    t = time.perf_counter()
    ref = render_relit(gt, cams, envs, cfg.spp_render, cfg.max_depth, cfg.seed)
    t_ref = time.perf_counter() - t
    masks = [attribute_maps(gt, c, ())[0] for c in cams]

    rows: dict[str, dict] = {}
    wanted = args.rows.split(",")
    cloud = None
    if any(r.startswith("r3dg") for r in wanted):
        cloud_file = Path(tmp.name) / "r3dg_synthetic.ply"
        save_r3dg(cloud_file, synthetic_cloud(gt, seed=1))
        cloud = load_r3dg(cloud_file)
    for row in wanted:
        t = time.perf_counter()
        info: dict = {}
        if row in ("r3dg", "r3dg+ft"):
            m, rep = transfer_materials(mesh, cloud, cfg.knn, cfg.normal_cos)
            info["transfer_method"] = rep.method
            info["seconds_transfer"] = time.perf_counter() - t
            if row == "r3dg+ft":
                t1 = time.perf_counter()
                m, fit = fit_materials(m, train, train_env, cfg)
                info["seconds_fit"] = time.perf_counter() - t1
                info["iterations"] = fit.iterations
        elif row == "estimate":
            colored = mesh.copy()
            colored.set_attr("color", colors_from_photos(mesh, train, cfg.photo_srgb))
            m, fit = estimate_materials(colored, train, train_env, cfg)
            info["seconds_fit"] = time.perf_counter() - t
            info["iterations"] = fit.iterations
            info["albedo_init_scale"] = fit.albedo_scale
        else:
            raise SystemExit(f"unknown row {row!r}")
        t1 = time.perf_counter()
        relit = render_relit(m, cams, envs, cfg.spp_render, cfg.max_depth, cfg.seed)
        info["seconds_render_per_view"] = (time.perf_counter() - t1) / (len(cams) * len(envs))
        nvs = render_relit(m, cams, [train_env], cfg.spp_render, cfg.max_depth, cfg.seed)
        info["nvs_psnr"] = float(
            np.mean([psnr(np.clip(a, 0, 1), v.image) for a, v in zip(nvs[train_env.name], test)])
        )
        info.update(material_metrics(m, gt, cams))
        info.update(relit_metrics(relit, ref, masks))
        info["seconds"] = time.perf_counter() - t
        rows[row] = info
        print(f"[{row}] done in {info['seconds']:.1f} s", flush=True)

    main_row = "r3dg+ft" if "r3dg+ft" in rows else next(iter(rows))
    result = {
        "scene": str(args.scene or "generated lit scene (temporary)"),
        "resolution": int(capture.views[0].camera.width),
        "train_views": len(train),
        "test_views": len(test),
        "mesh": mesh_arg,
        "vertices": mesh.V,
        "train_envmap": meta.get("envmap_source", str(train_env.path)),
        "relight_envmaps": [e.name for e in envs],
        "shared_envmaps": shared,
        "r3dg_input": "synthetic cloud from GT materials (R3DG cannot run here): logit noise "
        "0.25 (base colour) / 0.3 (roughness), jitter 0.2% of the diagonal, normal noise 0.1",
        "config": {
            k: getattr(cfg, k)
            for k in (
                "iterations",
                "estimate_iterations",
                "lr",
                "spp_train",
                "spp_render",
                "smooth_weight",
                "views_per_iter",
                "average_from",
            )
        },  # fmt: skip
        "seconds_scene": t_scene,
        "seconds_reference_renders": t_ref,
        "main_row": main_row,
        "relit_psnr": rows[main_row]["relit_psnr"],
        "albedo_psnr": rows[main_row]["albedo_psnr"],
        "roughness_mse": rows[main_row]["roughness_mse"],
        "rows": rows,
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
    }
    cols = [
        ("albedo_psnr", "albedo PSNR", "{:.2f}"),
        ("albedo_psnr_aligned", "aligned", "{:.2f}"),
        ("roughness_mse", "rough MSE", "{:.4f}"),
        ("relit_psnr", "relit PSNR", "{:.2f}"),
        ("relit_psnr_masked", "masked", "{:.2f}"),
        ("relit_ssim", "relit SSIM", "{:.4f}"),
        ("nvs_psnr", "NVS PSNR", "{:.2f}"),
        ("seconds", "time s", "{:.1f}"),
    ]
    print(f"{'row':10s} " + " ".join(f"{h:>11s}" for _, h, _ in cols))
    for name, r in rows.items():
        print(f"{name:10s} " + " ".join(f"{f.format(r[k]):>11s}" for k, _, f in cols))
    print(
        f"targets: relit PSNR >= 28, albedo PSNR >= 28, roughness MSE <= 0.01 "
        f"(row {main_row}: {result['relit_psnr']:.2f}, {result['albedo_psnr']:.2f}, "
        f"{result['roughness_mse']:.4f})"
    )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1))
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
