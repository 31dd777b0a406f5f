#!/usr/bin/env python
"""Refinement accuracy and speed on the generated scenes.

Chamfer distances are the exact distances from each mesh's 100k area-weighted samples to
the other mesh's surface (:func:`mitremesh.metrics.chamfer`); measured to the other side's
samples instead they carried a floor of 0.0047-0.0055 (two draws of the same GT mesh), as
large as the refined meshes' whole error, so ratios between methods were pulled toward 1.

Sections (each optional):

- ``scenes``: every generated scene: Chamfer (init vs refined), masked PSNR/SSIM on the
  held-out views (init vs refined), time, vertex count.
- ``ablation`` (band): full, w/o RGB, w/o GEO, w/o TELC — PSNR, SSIM, Chamfer; and TELC vs
  no TELC colour error within a few pixels of the colour boundaries.
- ``good_init`` (band, bumpy, cup): the paper's setting, a *good* initial mesh of the quality
  Gaussian methods give: TSDF fusion (``init --depth``, grid 96 along the longest side) of the
  GT mesh's depth maps with per-pixel Gaussian noise of 0.4 % of the bounding-box diagonal,
  colours from the photos; then the default refine. Chamfer, F-score (1 % of the diagonal)
  and masked held-out PSNR before and after; ``good_init_worst_cd_change`` (max over scenes
  of refined / initial − 1), the same over the surface the training views observe
  (``good_init_worst_cd_observed_change``, :mod:`mitremesh.evaluate.observed`: the cup's
  floor and lower inner wall, 13 % of its surface, are seen by no view) and
  ``good_init_worst_psnr_gain_db`` (min over scenes).
- ``background`` (band): the same scene on black (RGBA), white and ``noise`` backgrounds
  (RGB photos + masks; the background detected by refine), and on white with the masks
  removed: masked PSNR, boundary colour error and Chamfer against the black run.
- ``speed``: N iterations on a ~100k-face initial mesh, 24 views at 256², time split and
  ``step_over_primal_casts`` = mean step time / (views per step x the time of a primal
  ``scene.ray_intersect`` of one view's interior rays, mean of the initial and refined
  mesh, measured in the same run); the same at 800x600 (``--real-iterations`` steps on
  photos rendered from the GT mesh); then Mitsuba's own recipe (direct_projective +
  LargeSteps) for the same wall time on the same scene: Chamfer and PSNR of both.
- ``limits`` (band): a Table 6 analogue: vertex count and Chamfer at four edge-limit pairs,
  without and with the pixel floor, and the active bounds each run reported.
- ``baseline``: band, bumpy and cup at ``--baseline-res`` (256²), the scene's init.ply:
  ours (preset ``synthetic``, ``--iterations`` steps) vs Mitsuba's recipe
  (:mod:`mitremesh.optimize.baseline`) given ours' wall time, tuned per scene on a λ × lr
  grid (``--ls-lambdas``, ``--ls-lrs``, ``--ls-color-lrs``; the lowest Chamfer distance
  wins; the grid is printed); Chamfer and masked PSNR/SSIM of both. Top-level keys
  ``worst_cd_ratio_vs_largesteps`` (max over scenes of ours / theirs),
  ``worst_psnr_gain_vs_largesteps_db`` (min of ours − theirs) and
  ``scale_max_rel_cd_diff`` (ours on band in world units × ``--scales`` vs × 1, Chamfer
  divided by the scale; also ``scale_max_psnr_diff_db``): means over ``--scale-repeats``
  runs per scale (seeds 0..N-1), with the PSNR spread of the × 1 runs
  (``scale_psnr_spread_of_repeats_db``) as the noise floor: a run is chaotic, float
  rounding parts trajectories like different seeds.

- ``density`` and ``real`` (issue 29): the paper's mesh density per step on a generated
  scene (``dense_overhead_ratio``, ``dense_time_ratio``, ``overhead_ratio_300k``) and the
  real DTU scan 65 capture with the dtu preset (``real_minutes_400x300``,
  ``real_minutes_800x600``, ``real_worst_psnr_gain_db``): see ``scripts/_bench_density.py``.
- ``nomask`` (issue 32): DTU scan 65 and a band on a noise background refined without their
  masks, evaluated inside them (``nomask_psnr_gain_db``, ``nomask_vertex_ratio``,
  ``nomask_bbox_growth``): see ``scripts/_bench_nomask.py``.

Usage::

    python scripts/bench_refine.py --json out/bench_refine.json            # scenes + ablation
    python scripts/bench_refine.py --sections speed --json out/speed.json
    python scripts/bench_refine.py --sections good_init --json out/good_init.json
    python scripts/bench_refine.py --sections baseline --json out/baseline.json
    python scripts/bench_refine.py --sections density --json out/density.json
    python scripts/bench_refine.py --sections real --json out/real.json
    python scripts/bench_refine.py --sections nomask --json out/nomask.json
    python scripts/bench_refine.py --quick                                  # < 5 minutes
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import _bench_density
import _bench_nomask
import numpy as np

from mitremesh import config
from mitremesh.evaluate.dtc import chamfer_scaled
from mitremesh.io.meshes import load_mesh
from mitremesh.mesh import Mesh
from mitremesh.metrics import chamfer
from mitremesh.optimize.refine import refine
from mitremesh.optimize.report import render_metrics
from mitremesh.pipeline import load_capture
from mitremesh.render.renderer import MeshRenderer
from mitremesh.scenegen import SceneConfig, make_scene


def scene(name: str, root: Path, views: int, res: int, background="black") -> tuple:
    tag = "" if background == "black" else f"_{background}"
    out = root / f"{name}_{views}v_{res}px{tag}"
    if not (out / "scene.json").is_file():
        make_scene(name, out, SceneConfig(views=views, resolution=res, background=background))
    meta = json.loads((out / "scene.json").read_text())
    cap = load_capture(out)
    return cap, load_mesh(out / meta["init_mesh"]), load_mesh(out / meta["gt_mesh"])


def evaluate(renderer, cap, initial: Mesh, refined: Mesh, gt: Mesh, background=None) -> dict:
    m0, r0 = render_metrics(renderer, cap, initial, cap.test_ids, background=background)
    m1, r1 = render_metrics(renderer, cap, refined, cap.test_ids, background=background)
    train_cams = [cap.views[i].camera for i in cap.train_ids]
    c0, c1 = chamfer(initial, gt), chamfer(refined, gt)  # F-score at 1 % of the GT diagonal
    return {
        "cd_init": c0["mean"],
        "cd_refined": c1["mean"],
        "fscore_init": c0["fscore"],
        "fscore_refined": c1["fscore"],
        "cd_observed_init": chamfer_scaled(initial, gt, cameras=train_cams)["chamfer"],
        "cd_observed_refined": chamfer_scaled(refined, gt, cameras=train_cams)["chamfer"],
        "psnr_init": m0["psnr_masked"],
        "psnr_refined": m1["psnr_masked"],
        "ssim_init": m0["ssim_masked"],
        "ssim_refined": m1["ssim_masked"],
        "psnr_unmasked_init": m0["psnr"],
        "psnr_unmasked_refined": m1["psnr"],
        "vertices_init": initial.V,
        "vertices": refined.V,
        "_renders": r1,
    }


def run_one(cap, init, gt, cfg, renderer=None) -> dict:
    renderer = renderer or MeshRenderer([v.camera for v in cap.views], cfg.render)
    t0 = time.perf_counter()
    res = refine(cap, init, cfg, progress=False, renderer=renderer)
    seconds = time.perf_counter() - t0
    row = evaluate(renderer, cap, res.initial, res.mesh.with_attrs(["color"]), gt, res.background)
    row["background"] = res.stats["background"]
    row["seconds"] = seconds
    row["_refined"] = res.mesh.with_attrs(["color"])
    row["seconds_split"] = {k: round(v, 2) for k, v in res.stats["seconds"].items()}
    return row


def boundary_error(cap, renders: dict, radius: int = 3) -> float:
    """Mean |render - photo| over object pixels within ``radius`` px of a colour edge."""
    import cv2

    errs = []
    for i, img in renders.items():
        photo = cap.views[i].image
        mask = cap.views[i].mask
        gray = photo @ np.array([0.299, 0.587, 0.114], np.float32)
        edges = cv2.Canny((gray * 255).astype(np.uint8), 40, 100) > 0
        inner = cv2.erode(mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        band = cv2.dilate(
            (edges & inner).astype(np.uint8), np.ones((2 * radius + 1,) * 2, np.uint8)
        )
        sel = band.astype(bool) & mask
        if sel.any():
            errs.append(np.abs(img - photo)[sel].mean())
    return float(np.mean(errs))


def public(obj):
    """``obj`` without the dict keys that start with ``_`` (meshes, renders), recursively."""
    if isinstance(obj, dict):
        return {k: public(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, list):
        return [public(v) for v in obj]
    return obj


def table(rows: list[dict], cols: list[str], title: str) -> str:
    head = "| " + " | ".join(cols) + " |\n|" + "---|" * len(cols) + "\n"
    body = ""
    for r in rows:
        cells = []
        for c in cols:
            v = r.get(c, "")
            cells.append(f"{v:.4g}" if isinstance(v, float) else str(v))
        body += "| " + " | ".join(cells) + " |\n"
    return f"\n### {title}\n\n{head}{body}"


def section_scenes(args, root) -> tuple[list, str]:
    rows = []
    for name in args.scenes:
        cap, init, gt = scene(name, root, args.views, args.res)
        cfg = config.preset("synthetic")
        cfg.iterations = args.iterations
        r = run_one(cap, init, gt, cfg)
        r.pop("_renders")
        r["scene"] = name
        r["cd_drop_%"] = 100 * (1 - r["cd_refined"] / r["cd_init"])
        r["psnr_gain_db"] = r["psnr_refined"] - r["psnr_init"]
        rows.append(r)
        print(
            f"[scenes] {name}: CD {r['cd_init']:.4f} -> {r['cd_refined']:.4f}, PSNR "
            f"{r['psnr_init']:.2f} -> {r['psnr_refined']:.2f}, {r['seconds']:.0f} s",
            flush=True,
        )
    cols = [
        "scene",
        "cd_init",
        "cd_refined",
        "cd_drop_%",
        "psnr_init",
        "psnr_refined",
        "psnr_gain_db",
        "ssim_init",
        "ssim_refined",
        "vertices",
        "seconds",
    ]
    return rows, table(rows, cols, "Generated scenes (masked PSNR/SSIM on held-out views)")


def section_ablation(args, root) -> tuple[dict, str]:
    cap, init, gt = scene("band", root, args.views, args.res)
    variants = {
        "full": {},
        "w/o RGB": {"w_rgb": 0.0},
        "w/o GEO": {"w_geo": 0.0},
        "w/o TELC": {"use_density": False},
    }
    renderer = MeshRenderer([v.camera for v in cap.views])
    rows, renders = [], {}
    for label, change in variants.items():
        cfg = config.preset("synthetic")
        cfg.iterations = args.iterations
        if "w_rgb" in change:
            cfg.loss.w_rgb = change["w_rgb"]
        if "w_geo" in change:
            cfg.loss.w_geo = change["w_geo"]
        if "use_density" in change:
            cfg.remesh.use_density = change["use_density"]
        r = run_one(cap, init, gt, cfg, renderer)
        renders[label] = r.pop("_renders")
        r["variant"] = label
        r["boundary_l1"] = boundary_error(cap, renders[label])
        rows.append(r)
        print(
            f"[ablation] {label}: PSNR {r['psnr_refined']:.2f}, SSIM {r['ssim_refined']:.3f}, "
            f"CD {r['cd_refined']:.4f}, boundary L1 {r['boundary_l1']:.4f}, V {r['vertices']}",
            flush=True,
        )
    # w/o TELC again with the edge-length floor lowered so that the vertex count matches
    # the full run (uniform refinement spending the same vertex budget)
    cfg = config.preset("synthetic")
    cfg.iterations = args.iterations
    cfg.remesh.use_density = False
    cfg.min_edge_pixels *= float(np.sqrt(rows[3]["vertices"] / rows[0]["vertices"]))
    r = run_one(cap, init, gt, cfg, renderer)
    r["variant"] = "w/o TELC, matched V"
    r["boundary_l1"] = boundary_error(cap, r.pop("_renders"))
    rows.append(r)
    print(
        f"[ablation] {r['variant']}: PSNR {r['psnr_refined']:.2f}, CD {r['cd_refined']:.4f}, "
        f"boundary L1 {r['boundary_l1']:.4f}, V {r['vertices']}",
        flush=True,
    )
    cols = [
        "variant",
        "psnr_refined",
        "ssim_refined",
        "cd_refined",
        "boundary_l1",
        "vertices",
        "seconds",
    ]
    telc = {
        "boundary_l1_telc": rows[0]["boundary_l1"],
        "boundary_l1_no_telc": rows[3]["boundary_l1"],
        "boundary_l1_no_telc_matched": rows[4]["boundary_l1"],
        "vertices_telc": rows[0]["vertices"],
        "vertices_no_telc": rows[3]["vertices"],
        "vertices_no_telc_matched": rows[4]["vertices"],
    }
    return {"rows": rows, "telc": telc}, table(rows, cols, "Ablation (band scene)")


GOOD_INIT_NOISE = 0.004  # per-pixel depth noise, fraction of the bounding-box diagonal
GOOD_INIT_GRID = 96  # TSDF voxels along the longest side of the grid bounds


def good_initial_mesh(cap, gt: Mesh, out: Path, seed: int = 0) -> Mesh:
    """TSDF of the GT depth maps plus noise (a Gaussian-splatting-quality start)."""
    from mitremesh.config import InitConfig
    from mitremesh.geometry import bbox_diagonal
    from mitremesh.init import initial_mesh

    depth_dir = out / f"good_init_depth_noise{GOOD_INIT_NOISE:g}_seed{seed}"
    if not depth_dir.is_dir():
        rng = np.random.default_rng(seed)
        sigma = GOOD_INIT_NOISE * bbox_diagonal(gt.positions)
        renderer = MeshRenderer([v.camera for v in cap.views])
        renderer.set_mesh(gt.positions, gt.faces, gt.attrs["color"], requires_grad=False)
        tmp = depth_dir.with_suffix(".tmp")
        tmp.mkdir(parents=True, exist_ok=True)
        for i in cap.train_ids:
            z = renderer.render(i, ("depth", "alpha"), spp=4, seed=i)
            d = np.where(z["alpha"] > 0.999, z["depth"] / np.maximum(z["alpha"], 1e-6), 0.0)
            d = np.where(d > 0, d + rng.normal(0.0, sigma, d.shape), 0.0)
            np.save(tmp / f"{cap.views[i].name}.npy", d.astype(np.float32))
        tmp.rename(depth_dir)
    cfg = InitConfig(voxel_size=1.0 / GOOD_INIT_GRID)
    return initial_mesh(cap, "depth", depth_dir=depth_dir, cfg=cfg)


def section_good_init(args, root) -> tuple[dict, str]:
    rows = []
    for name in args.scenes:
        cap, _, gt = scene(name, root, args.views, args.res)
        init = good_initial_mesh(cap, gt, root / f"{name}_{args.views}v_{args.res}px")
        cfg = config.preset("synthetic")
        cfg.iterations = args.iterations
        r = run_one(cap, init, gt, cfg)
        r.pop("_renders")
        r.pop("_refined")
        r["scene"] = name
        r["cd_change_%"] = 100 * (r["cd_refined"] / r["cd_init"] - 1)
        r["cd_observed_change_%"] = 100 * (r["cd_observed_refined"] / r["cd_observed_init"] - 1)
        r["psnr_gain_db"] = r["psnr_refined"] - r["psnr_init"]
        rows.append(r)
        print(
            f"[good_init] {name}: CD {r['cd_init']:.5f} -> {r['cd_refined']:.5f} "
            f"({r['cd_change_%']:+.1f} %), observed surface {r['cd_observed_change_%']:+.1f} %, "
            f"F {r['fscore_init']:.3f} -> {r['fscore_refined']:.3f}, PSNR {r['psnr_init']:.2f} -> "
            f"{r['psnr_refined']:.2f}, {r['seconds']:.0f} s",
            flush=True,
        )
    cols = [
        "scene",
        "cd_init",
        "cd_refined",
        "cd_change_%",
        "cd_observed_init",
        "cd_observed_refined",
        "cd_observed_change_%",
        "fscore_init",
        "fscore_refined",
        "psnr_init",
        "psnr_refined",
        "psnr_gain_db",
        "vertices_init",
        "vertices",
        "seconds",
    ]
    res = {
        "rows": rows,
        "noise_fraction_of_diagonal": GOOD_INIT_NOISE,
        "tsdf_grid": GOOD_INIT_GRID,
        "good_init_worst_cd_change": max(r["cd_refined"] / r["cd_init"] - 1 for r in rows),
        "good_init_worst_cd_observed_change": max(
            r["cd_observed_refined"] / r["cd_observed_init"] - 1 for r in rows
        ),
        "good_init_worst_psnr_gain_db": min(r["psnr_gain_db"] for r in rows),
    }
    title = (
        f"Good initial mesh (TSDF of GT depth + {100 * GOOD_INIT_NOISE:.1f} % noise, grid "
        f"{GOOD_INIT_GRID}); worst CD change {100 * res['good_init_worst_cd_change']:+.1f} %, "
        f"worst PSNR gain {res['good_init_worst_psnr_gain_db']:+.2f} dB"
    )
    return res, table(rows, cols, title)


def section_background(args, root) -> tuple[dict, str]:
    from dataclasses import replace

    from mitremesh.io.background import Background

    rows = []
    black_cap = scene("band", root, args.views, args.res)[0]
    black = Background("constant", (0.0, 0.0, 0.0), "the black scene's photos")
    for bg, masks in (("black", True), ("white", True), ("noise", True), ("white", False)):
        cap, init, gt = scene("band", root, args.views, args.res, bg)
        train = cap
        if not masks:  # refine without masks; evaluate inside the true masks as the others
            train = replace(cap, views=[replace(v, mask=None) for v in cap.views])
        cfg = config.preset("synthetic")
        cfg.iterations = args.iterations
        renderer = MeshRenderer([v.camera for v in cap.views], cfg.render)
        res = refine(train, init, cfg, progress=False, renderer=renderer)
        r = evaluate(renderer, cap, res.initial, res.mesh.with_attrs(["color"]), gt, res.background)
        r["boundary_l1"] = boundary_error(cap, r.pop("_renders"))
        # the same meshes against the black scene's photos (same cameras and GT): what
        # leaked into colours and geometry, free of the background's contrast
        mb, rb = render_metrics(
            renderer, black_cap, res.mesh.with_attrs(["color"]), cap.test_ids, 4, black
        )
        r["psnr_on_black"] = mb["psnr_masked"]
        r["boundary_l1_on_black"] = boundary_error(black_cap, rb)
        r["scene"] = f"band, {bg}" + ("" if masks else ", no masks")
        r["background"] = res.stats["background"]
        r["seconds"] = res.stats["seconds"]["total"]
        rows.append(r)
        print(
            f"[background] {r['scene']}: {r['background']['mode']} "
            f"{r['background']['color']}, CD {r['cd_init']:.4f} -> {r['cd_refined']:.4f}, "
            f"PSNR {r['psnr_init']:.2f} -> {r['psnr_refined']:.2f}, "
            f"boundary L1 {r['boundary_l1']:.4f}",
            flush=True,
        )
    ref = rows[0]
    for r in rows:
        r["psnr_vs_black_db"] = r["psnr_refined"] - ref["psnr_refined"]
        r["boundary_vs_black_%"] = 100 * (r["boundary_l1"] / ref["boundary_l1"] - 1)
        r["on_black_psnr_vs_black_db"] = r["psnr_on_black"] - ref["psnr_on_black"]
        r["on_black_boundary_vs_black_%"] = 100 * (
            r["boundary_l1_on_black"] / ref["boundary_l1_on_black"] - 1
        )
    cols = [
        "scene",
        "cd_init",
        "cd_refined",
        "psnr_init",
        "psnr_refined",
        "psnr_vs_black_db",
        "boundary_l1",
        "boundary_vs_black_%",
        "psnr_on_black",
        "on_black_psnr_vs_black_db",
        "boundary_l1_on_black",
        "on_black_boundary_vs_black_%",
        "seconds",
    ]
    return {"rows": rows}, table(rows, cols, "Backgrounds (band scene, masked PSNR)")


#: Timed phases of the refine loop (refine's stats["seconds"]; "setup" precedes the loop;
#: "density" includes the one refresh before the first step).
STEP_PHASES = (
    "scene_update",
    "render",
    "loss",
    "backward",
    "optimizer",
    "remesh",
    "visibility",
    "density",
    "checkpoint",
)


def subdivided(init: Mesh, faces: int) -> Mesh:
    """``init`` subdivided to at least 0.8 x ``faces`` faces (colours by nearest vertex)."""
    import trimesh
    from scipy.spatial import cKDTree

    v, f = init.positions, init.faces
    while len(f) < 0.8 * faces:
        v, f = trimesh.remesh.subdivide(v, f)
    _, nn = cKDTree(init.positions).query(v)
    return Mesh(np.asarray(v), np.asarray(f), {"color": init.attrs["color"][nn]})


def primal_casts(cap, meshes: list[Mesh], cfg, reps: int = 3) -> list[float]:
    """Median seconds of a primal ``scene.ray_intersect`` of one training view's interior
    rays (``cfg.render.spp`` per pixel, t and primitive id evaluated) for each mesh."""
    from bench_render import primal_cast_time

    renderer = MeshRenderer([v.camera for v in cap.views], cfg.render)
    out = []
    for m in meshes:
        renderer.set_mesh(m.positions, m.faces, m.attrs.get("color"), requires_grad=False)
        views = list(cap.train_ids)[:4]
        for v in views:  # warm-up: compiles per camera
            primal_cast_time(renderer, v, cfg.render.spp, 0)
        t = [
            primal_cast_time(renderer, v, cfg.render.spp, 1 + i) for i in range(reps) for v in views
        ]
        out.append(float(np.median(t)))
    return out


def step_cost(cap, initial: Mesh, refined: Mesh, row: dict, cfg) -> dict:
    """``step_over_primal_casts``: mean refine step time / (views per step x the primal cast
    time of one view), the cast time being the mean over the initial and refined meshes."""
    split = row["seconds_split"]
    step_s = sum(split.get(k, 0.0) for k in STEP_PHASES) / cfg.iterations
    casts = primal_casts(cap, [initial, refined], cfg)
    cast = float(np.mean(casts))
    cam = cap.views[0].camera
    return {
        "step_s": step_s,
        "primal_cast_s": cast,
        "primal_cast_s_initial": casts[0],
        "primal_cast_s_refined": casts[1],
        "views_per_step": cfg.views_per_step,
        "cast_spp": cfg.render.spp,
        "resolution": f"{cam.width}x{cam.height}",
        "step_over_primal_casts": step_s / (cfg.views_per_step * cast),
    }


def real_resolution_capture(cap, gt: Mesh, width: int = 800, height: int = 600, spp: int = 4):
    """The capture's cameras widened to ``width`` x ``height`` (same focal length per
    pixel of the square original, centred crop) and photos/masks rendered from ``gt``."""
    from dataclasses import replace

    from mitremesh.config import RenderConfig
    from mitremesh.io.capture import Capture, View

    cams = []
    for v in cap.views:
        c = v.camera.scaled(width / v.camera.width)
        cams.append(replace(c, cy=c.cy - (c.height - height) / 2.0, height=height))
    r = MeshRenderer(cams, RenderConfig(spp=spp))
    r.set_mesh(gt.positions, gt.faces, gt.attrs["color"], requires_grad=False)
    views = []
    for i, c in enumerate(cams):
        out = r.render(i, channels=("rgb", "alpha"), seed=i)
        views.append(View(cap.views[i].name, c, out["rgb"].astype(np.float32), out["alpha"] > 0.5))
    return Capture(views, list(cap.train_ids), list(cap.test_ids), cap.root, dict(cap.meta))


def speed_row(cap, mesh: Mesh, gt: Mesh, iterations: int, label: str) -> dict:
    """One refine of ``mesh`` (``iterations`` steps) with its step cost."""
    cfg = config.preset("synthetic")
    cfg.iterations = iterations
    cfg.checkpoint_every = 0
    renderer = MeshRenderer([v.camera for v in cap.views], cfg.render)
    t0 = time.perf_counter()
    res = refine(cap, mesh, cfg, progress=False, renderer=renderer)
    seconds = time.perf_counter() - t0
    refined = res.mesh.with_attrs(["color"])
    row = {
        "seconds": seconds,
        "seconds_split": {k: round(v, 2) for k, v in res.stats["seconds"].items()},
        "faces_init": mesh.F,
        "faces": refined.F,
        "iterations": iterations,
    }
    row.update(step_cost(cap, res.initial, refined, row, cfg))
    print(
        f"[speed] {label}: {iterations} it, {mesh.F} -> {refined.F} faces, "
        f"{row['resolution']}: step {row['step_s'] * 1e3:.0f} ms, primal cast "
        f"{row['primal_cast_s'] * 1e3:.1f} ms -> step_over_primal_casts "
        f"{row['step_over_primal_casts']:.1f}; split {row['seconds_split']}",
        flush=True,
    )
    return row


def section_speed(args, root) -> tuple[dict, str]:
    from mitremesh.config import LargeStepsConfig

    cap, init, gt = scene("band", root, 24, 256)
    big = subdivided(init, args.speed_faces)
    cfg = config.preset("synthetic")
    cfg.iterations = args.speed_iterations
    renderer = MeshRenderer([v.camera for v in cap.views], cfg.render)
    ours = run_one(cap, big, gt, cfg, renderer)
    ours.pop("_renders")
    ours.update(step_cost(cap, big, ours["_refined"], ours, cfg))
    budget = ours["seconds"]
    print(
        f"[speed] ours: {args.speed_iterations} it on {big.F} faces in {budget:.0f} s; "
        f"step_over_primal_casts {ours['step_over_primal_casts']:.1f}; "
        f"split {ours['seconds_split']}",
        flush=True,
    )
    real = None
    if args.real_iterations > 0:
        real = speed_row(real_resolution_capture(cap, gt), big, gt, args.real_iterations, "800x600")
    base = None
    if args.largesteps:
        ls_cfg = LargeStepsConfig(iterations=10**7, seconds=budget)
        base = run_baseline(cap, big, gt, ls_cfg, renderer)
        print(f"[speed] LargeSteps: {base['steps']} steps in {base['seconds']:.0f} s", flush=True)
    rows = [dict(ours, method="mitremesh", faces_init=big.F)]
    if base is not None:
        rows.append(dict(base, method="direct_projective + LargeSteps", faces_init=big.F))
    cols = [
        "method",
        "faces_init",
        "vertices",
        "cd_init",
        "cd_refined",
        "psnr_init",
        "psnr_refined",
        "seconds",
    ]
    out = {
        "ours": ours,
        "largesteps": base,
        "step_over_primal_casts": ours["step_over_primal_casts"],
        "real_resolution": real,
    }
    return out, table(rows, cols, "Speed and fixed-topology baseline")


def run_baseline(cap, init, gt, ls_cfg, renderer) -> dict:
    """Mitsuba's recipe (LargeSteps) on ``init``: evaluation row plus time and steps."""
    from mitremesh.optimize.baseline import refine_largesteps

    res = refine_largesteps(cap, init, ls_cfg, renderer=renderer)
    row = evaluate(renderer, cap, res.initial, res.mesh, gt)
    row.pop("_renders")
    row["seconds"] = res.stats["seconds"]["total"]
    row["steps"] = res.stats["iterations_done"]
    return row


def tune_baseline(args, name, cap, init, gt, budget, renderer) -> tuple[list, dict]:
    """The λ × lr grid of the baseline at ``budget`` seconds each; the best by Chamfer."""
    from mitremesh.config import LargeStepsConfig

    grid = []
    for lam, lr, clr in itertools.product(args.ls_lambdas, args.ls_lrs, args.ls_color_lrs):
        cfg = LargeStepsConfig(iterations=10**7, seconds=budget, lambda_=lam, lr=lr, color_lr=clr)
        row = run_baseline(cap, init, gt, cfg, renderer)
        grid.append(dict(row, scene=name, lambda_=lam, lr=lr, color_lr=clr))
        print(
            f"[baseline] {name} LargeSteps λ={lam:g} lr={lr:g} color_lr={clr:g}: CD "
            f"{row['cd_refined']:.5f}, PSNR {row['psnr_refined']:.2f}, {row['steps']} steps",
            flush=True,
        )

    def key(r):  # a diverged run (NaN Chamfer) never wins
        cd = r["cd_refined"]
        return cd if np.isfinite(cd) else np.inf

    return grid, min(grid, key=key)


def scaled_capture(cap, init: Mesh, gt: Mesh, s: float) -> tuple:
    """The scene in world units × ``s``: camera translations, near/far and both meshes."""
    from dataclasses import replace

    views = [replace(v, camera=v.camera.in_units(s)) for v in cap.views]

    def scale(m: Mesh) -> Mesh:
        out = m.copy()
        out.positions = out.positions * s
        return out

    return replace(cap, views=views), scale(init), scale(gt)


def scale_rows(args, root, ours_band: dict) -> tuple[list[dict], float]:
    """Ours on ``band`` in world units × 1 and × each of ``args.scales``, ``args.scale_repeats``
    runs each, run k with view and remesh seed k (the × 1 row reuses ``ours_band``, seed 0,
    as its first run); Chamfer divided by the scale. A run is chaotic: the first steps at
    × 0.1 and × 10 match × 1 to float rounding (tests/test_smoothing.py), but rounding (and
    the LLVM backend's parallel sums, whose order varies) parts the trajectories like
    different seeds within tens of steps, so the rows compare means over seeds and the PSNR
    spread of the × 1 runs is returned as the noise floor."""
    cap, init, gt = scene("band", root, args.views, args.baseline_res)
    runs = {1.0: [(ours_band["cd_refined"], ours_band["psnr_refined"])]}
    for s in [1.0, *args.scales]:
        runs.setdefault(s, [])
        while len(runs[s]) < args.scale_repeats:
            cfg = config.preset("synthetic")
            cfg.iterations = args.iterations
            cfg.seed = cfg.remesh.seed = len(runs[s])  # run k: seed k (the × 1 reuse: 0)
            c, i, g = scaled_capture(cap, init, gt, s)
            r = run_one(c, i, g, cfg)
            runs[s].append((r["cd_refined"] / s, r["psnr_refined"]))
            print(
                f"[baseline] band ×{s:g} (ours) run {len(runs[s])}: CD/scale "
                f"{runs[s][-1][0]:.5f}, PSNR {r['psnr_refined']:.2f}",
                flush=True,
            )
    rows = []
    for s, rs in runs.items():
        cd, psnr = np.mean(rs, axis=0)
        rows.append(dict(scale=s, runs=len(rs), cd=cd, psnr=psnr, psnr_runs=[r[1] for r in rs]))
    for r in rows:
        r["rel_cd_diff"] = abs(r["cd"] / rows[0]["cd"] - 1.0)
        r["psnr_diff_db"] = abs(r["psnr"] - rows[0]["psnr"])
    one = [r[1] for r in runs[1.0]]
    return rows, (max(one) - min(one) if len(one) > 1 else float("nan"))


def section_baseline(args, root) -> tuple[dict, str]:
    """Ours (preset synthetic) vs Mitsuba's recipe tuned on a grid, at equal wall time."""
    rows, grid = [], []
    for name in args.scenes:
        cap, init, gt = scene(name, root, args.views, args.baseline_res)
        renderer = MeshRenderer([v.camera for v in cap.views])
        cfg = config.preset("synthetic")
        cfg.iterations = args.iterations
        ours = run_one(cap, init, gt, cfg, renderer)
        ours.pop("_renders")
        g, best = tune_baseline(args, name, cap, init, gt, ours["seconds"], renderer)
        grid += g
        row = {"scene": name, "seconds": ours["seconds"]}
        row.update({k: best[k] for k in ("lambda_", "lr", "color_lr")})
        for k in ("cd_refined", "psnr_refined", "ssim_refined", "vertices"):
            row[f"ours_{k}"], row[f"ls_{k}"] = ours[k], best[k]
        row.update(cd_init=ours["cd_init"], psnr_init=ours["psnr_init"], ls_steps=best["steps"])
        row["cd_ratio"] = ours["cd_refined"] / best["cd_refined"]
        row["psnr_gain_db"] = ours["psnr_refined"] - best["psnr_refined"]
        rows.append(row)
        print(
            f"[baseline] {name}: ours CD {ours['cd_refined']:.5f} PSNR {ours['psnr_refined']:.2f} "
            f"in {ours['seconds']:.0f} s; LargeSteps (λ={best['lambda_']:g}, lr={best['lr']:g}) "
            f"CD {best['cd_refined']:.5f} PSNR {best['psnr_refined']:.2f}",
            flush=True,
        )
    ours_band = next((r for r in rows if r["scene"] == "band"), None)
    if ours_band is None:
        raise SystemExit("the baseline section's scale rows need 'band' in --scenes")
    ours_band = {k[5:]: v for k, v in ours_band.items() if k[:5] == "ours_"}
    scales, spread = scale_rows(args, root, ours_band)
    res = {
        "worst_cd_ratio_vs_largesteps": max(r["cd_ratio"] for r in rows),
        "worst_psnr_gain_vs_largesteps_db": min(r["psnr_gain_db"] for r in rows),
        "scale_max_rel_cd_diff": max(r["rel_cd_diff"] for r in scales),
        "scale_max_psnr_diff_db": max(r["psnr_diff_db"] for r in scales),
        "scale_psnr_spread_of_repeats_db": spread,
        "selection": "best Chamfer over the λ × lr grid, per scene",
        "rows": rows,
        "grid": grid,
        "scale": scales,
    }
    cols = ["scene", "seconds", "cd_init", "ours_cd_refined", "ls_cd_refined", "cd_ratio"]
    cols += ["psnr_init", "ours_psnr_refined", "ls_psnr_refined", "psnr_gain_db"]
    cols += ["ours_ssim_refined", "ls_ssim_refined", "ours_vertices", "lambda_", "lr", "ls_steps"]
    md = table(rows, cols, "Ours vs Mitsuba's recipe (LargeSteps) at equal wall time")
    gcols = [
        "scene",
        "lambda_",
        "lr",
        "color_lr",
        "cd_refined",
        "psnr_refined",
        "ssim_refined",
        "steps",
    ]
    md += table(grid, gcols, "LargeSteps grid (chosen: lowest Chamfer per scene)")
    md += table(
        scales,
        ["scale", "runs", "cd", "rel_cd_diff", "psnr", "psnr_diff_db"],
        f"Scale (band, ours; means; PSNR spread of the × 1 runs {spread:.2f} dB)",
    )
    top = [k for k in res if k.startswith(("worst_", "scale_"))]
    md += "\n" + "\n".join(f"- {k}: {res[k]:.4g}" for k in top) + "\n"
    return res, md


EDGE_LIMITS = ((0.016, 0.16), (0.008, 0.08), (0.004, 0.04), (0.002, 0.02))


def section_limits(args, root) -> tuple[list, str]:
    """Table 6 analogue (band): vertex count and Chamfer vs the edge limits, without and
    with the pixel bounds (``min_edge_pixels`` and ``telc_min_pixels`` 0, and the preset's),
    active bounds from stats.json's ``edge_limits_active``; the reference length starts at
    the pair's geometric mean so that the limits act within a short run."""
    cap, init, gt = scene("band", root, args.views, args.res)
    renderer = MeshRenderer([v.camera for v in cap.views])
    rows = []
    for floor in (0.0, config.preset("synthetic").min_edge_pixels):
        for lo, hi in EDGE_LIMITS:
            cfg = config.preset("synthetic")
            cfg.iterations, cfg.min_edge_pixels = args.iterations, floor
            if not floor:  # without pixel bounds: texture may shorten edges below a pixel too
                cfg.telc_min_pixels = 0.0
            cfg.edge_limits, cfg.init_edge = (lo, hi), (lo * hi) ** 0.5
            res = refine(cap, init, cfg, progress=False, renderer=renderer)
            act = res.stats["edge_limits_active"]
            row = {"edge_limits": f"{lo:g}-{hi:g}", "min_edge_pixels": floor}
            row["telc_min_pixels"] = cfg.telc_min_pixels
            row.update(active_lo=act["lo_frac"], active_hi=act["hi_frac"], lo_from=act["lo_source"])
            row.update(vertices=res.mesh.V, cd=chamfer(res.mesh, gt)["mean"])
            rows.append(row)
            print(f"[limits] {row}", flush=True)
    cols = ["edge_limits", "min_edge_pixels", "telc_min_pixels", "active_lo", "active_hi"]
    cols += ["lo_from", "vertices", "cd"]
    return rows, table(rows, cols, "Edge limits (band; fractions of the diagonal)")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument(
        "--sections",
        nargs="+",
        default=["scenes", "ablation"],
        choices=[
            "scenes",
            "ablation",
            "good_init",
            "background",
            "speed",
            "baseline",
            "limits",
            "density",
            "real",
            "nomask",
        ],
    )
    p.add_argument("--scenes", nargs="+", default=["band", "bumpy", "cup"])
    p.add_argument("--views", type=int, default=24)
    p.add_argument("--res", type=int, default=128)
    p.add_argument("--iterations", type=int, default=300)
    p.add_argument("--speed-iterations", type=int, default=1000)
    p.add_argument("--speed-faces", type=int, default=100_000)
    p.add_argument(
        "--real-iterations", type=int, default=50, help="steps of the 800x600 row (0: skip)"
    )
    p.add_argument(
        "--no-largesteps",
        dest="largesteps",
        action="store_false",
        help="speed: skip the direct_projective + LargeSteps baseline",
    )
    p.add_argument("--baseline-res", type=int, default=256, help="baseline section resolution")
    p.add_argument("--ls-lambdas", type=float, nargs="+", default=[5.0, 10.0, 25.0, 50.0])
    p.add_argument("--ls-lrs", type=float, nargs="+", default=[0.001, 0.002, 0.005])
    p.add_argument("--ls-color-lrs", type=float, nargs="+", default=[0.005])
    p.add_argument("--scales", type=float, nargs="+", default=[0.1, 10.0])
    p.add_argument(
        "--scale-repeats",
        type=int,
        default=4,
        help="runs per scale row, seeds 0..N-1 (their mean compared)",
    )
    p.add_argument(
        "--density-scene",
        default="bumpy",
        help="density section: the scene (bumpy: bumps and grooves a few pixels wide)",
    )
    p.add_argument("--density-iterations", type=int, default=1000, help="density: steps per run")
    p.add_argument(
        "--budgets",
        type=float,
        nargs="+",
        default=[config.RefineConfig().vertex_budget],
        help="density: vertex_budget of the dense runs (the first gives the keys)",
    )
    p.add_argument(
        "--uncapped-steps", type=int, default=30, help="density: steps of the >= 300k row (0: skip)"
    )
    p.add_argument(
        "--dtu", default="../shared/data/captures/dtu_scan65", help="real: the DTU scan 65 capture"
    )
    p.add_argument("--real-steps", type=int, default=1000, help="real: refine steps")
    p.add_argument("--real-downscales", type=float, nargs="+", default=[4.0, 2.0])
    p.add_argument("--nomask-downscale", type=float, default=4.0, help="nomask: DTU downscale")
    p.add_argument("--nomask-steps", type=int, default=1000, help="nomask: DTU refine steps")
    p.add_argument(
        "--nomask-scene-steps", type=int, default=300, help="nomask: noise-scene steps (0: skip)"
    )
    p.add_argument("--root", type=Path, default=Path("out/bench_scenes"))
    p.add_argument("--json", type=Path, help="write results as JSON")
    p.add_argument("--quick", action="store_true", help="small settings (< 5 minutes)")
    args = p.parse_args(argv)
    if args.scale_repeats < 1:
        p.error(f"--scale-repeats must be >= 1, got {args.scale_repeats}")
    if args.quick:
        args.views, args.res, args.iterations, args.scenes = 24, 64, 80, ["band"]
        args.speed_iterations, args.speed_faces, args.real_iterations = 30, 20_000, 5
        args.baseline_res, args.ls_lambdas, args.ls_lrs = 48, [10.0], [0.002, 0.005]
        args.scale_repeats = 1
        args.density_iterations, args.uncapped_steps = 30, 0
        args.real_steps, args.real_downscales = 20, [8.0]
        args.nomask_steps, args.nomask_downscale, args.nomask_scene_steps = 20, 8.0, 20
    results: dict = {"settings": {k: str(v) for k, v in vars(args).items()}}
    text = ""
    for sec in args.sections:
        fn = {
            "scenes": section_scenes,
            "ablation": section_ablation,
            "good_init": section_good_init,
            "background": section_background,
            "speed": section_speed,
            "baseline": section_baseline,
            "limits": section_limits,
            "density": lambda a, r: _bench_density.section_density(
                a, r, scene, good_initial_mesh, evaluate, table
            ),
            "real": lambda a, r: _bench_density.section_real(a, r, table),
            "nomask": lambda a, r: _bench_nomask.section_nomask(a, r, scene, table),
        }[sec]
        res, md = fn(args, args.root)
        results[sec] = res
        if sec == "baseline":  # its headline keys also at the top level
            results.update({k: v for k, v in res.items() if k.startswith(("worst_", "scale_"))})
        if sec in ("density", "real"):
            heads = ("dense_", "overhead_ratio_", "real_")
            results.update({k: v for k, v in res.items() if k.startswith(heads)})
        if sec == "nomask":
            heads = ("nomask_",)
            results.update({k: v for k, v in res.items() if k.startswith(heads)})
        text += md
    print(text)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(public(results), indent=1, default=float))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
