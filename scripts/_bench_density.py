"""The ``density`` and ``real`` sections of ``scripts/bench_refine.py`` (issue 29): what the
paper's mesh density costs per step, and the real DTU scan 65 capture with the dtu preset.

- ``density``: a generated scene at 256², 24 views, good start (TSDF of noisy GT depth;
  ``--density-scene``, default the bumpy sphere, whose bumps and grooves a few pixels wide
  give finer edges something to follow: on the smooth band the two runs tie, Chamfer
  0.00047 against 0.00045, 2026-12-24):
  the dense run (preset ``dtc`` with ``min_edge_pixels`` 0: edges at the paper's knee
  instead of the pixel floor, held to ``--budgets`` vertices per px² of surface) and
  the pixel-floor run (the default limits) for ``--density-iterations`` steps each;
  vertices, seconds per step and their split, Chamfer, masked held-out PSNR. Keys
  ``dense_overhead_ratio`` (the dense run's loop time outside render + backward + loss
  over render + backward + loss) and ``dense_time_ratio`` (dense / pixel-floor seconds).
  Then the same ratio where the issue asks for it, at >= 300k vertices: the dense run's
  mesh grown without a budget in runs of ``--uncapped-steps`` steps until it has 300k
  vertices, refined for ``--uncapped-steps`` more steps from there
  (``overhead_ratio_300k``).
- ``real``: DTU scan 65 (``--dtu``) at ``--downscale 4`` and ``2``, visual-hull start,
  preset ``dtu``, ``--real-steps`` steps: held-out masked PSNR/SSIM before and after,
  vertices, minutes; keys ``real_minutes_400x300``, ``real_minutes_800x600`` and
  ``real_worst_psnr_gain_db``. Skipped with a message when the capture is absent.
"""

from __future__ import annotations

import time
from pathlib import Path

from mitremesh import config
from mitremesh.optimize.refine import refine
from mitremesh.optimize.report import render_metrics
from mitremesh.render.renderer import MeshRenderer

#: Phases of refine's stats["seconds"] that render, differentiate and compare the views.
RENDER_PHASES = ("render", "backward", "loss")
#: Phases of the loop (all but "setup", which includes the density pass before step 1).
LOOP_PHASES = RENDER_PHASES + (
    "scene_update",
    "optimizer",
    "remesh",
    "visibility",
    "density",
    "checkpoint",
)


#: Vertices the uncapped row grows the mesh to before it measures (the issue's >= 300k).
UNCAPPED_VERTICES = 300_000
#: Most growing runs of ``--uncapped-steps`` steps the uncapped row makes to get there.
UNCAPPED_GROW_RUNS = 6


def step_split(stats: dict, steps: int) -> dict:
    """Seconds per step of each loop phase, the render and non-render sums and their ratio."""
    sec = stats["seconds"]
    per = {k: sec.get(k, 0.0) / steps for k in LOOP_PHASES}
    render = sum(per[k] for k in RENDER_PHASES)
    other = sum(per.values()) - render
    return {
        "step_s": render + other,
        "render_backward_loss_s": render,
        "other_s": other,
        "overhead_ratio": other / max(render, 1e-12),
        "split_s": {k: round(v, 4) for k, v in per.items()},
    }


def dense_row(cap, init, gt, cfg, label: str, evaluate) -> dict:
    """One refine with its evaluation and step split."""
    row = evaluate_run(cap, init, gt, cfg, evaluate)
    row["run"] = label
    print(
        f"[density] {label}: {row['vertices']} vertices, {row['step_s']:.3f} s/step "
        f"(other / render {row['overhead_ratio']:.2f}), CD {row['cd_init']:.5f} -> "
        f"{row['cd_refined']:.5f}, PSNR {row['psnr_init']:.2f} -> {row['psnr_refined']:.2f}",
        flush=True,
    )
    return row


def timed_refine(cap, init, cfg, train=None):
    """``refine`` of ``init`` on ``train`` (default ``cap``) with a renderer of ``cap``'s
    cameras: (result, renderer, seconds of the refine)."""
    renderer = MeshRenderer([v.camera for v in cap.views], cfg.render)
    t0 = time.perf_counter()
    res = refine(cap if train is None else train, init, cfg, progress=False, renderer=renderer)
    return res, renderer, time.perf_counter() - t0


def held_out_metrics(renderer, cap, res, refined) -> tuple[dict, dict]:
    """``render_metrics`` (masked PSNR/SSIM, ...) of the initial mesh of ``res`` and of
    ``refined`` (its mesh with the colours) on ``cap``'s held-out views, composited onto
    the run's background."""
    bg = res.background
    m0, _ = render_metrics(renderer, cap, res.initial, cap.test_ids, background=bg)
    m1, _ = render_metrics(renderer, cap, refined, cap.test_ids, background=bg)
    return m0, m1


def evaluate_run(cap, init, gt, cfg, evaluate) -> dict:
    res, renderer, seconds = timed_refine(cap, init, cfg)
    refined = res.mesh.with_attrs(["color"])
    row = evaluate(renderer, cap, res.initial, refined, gt, res.background)
    row.pop("_renders")
    row.update(step_split(res.stats, cfg.iterations))
    row.update(
        seconds=seconds,
        iterations=cfg.iterations,
        max_vertices_during=max(v for _, v in res.stats["vertices"]),
        vertex_budget=res.stats["vertex_budget"],
        edge_limits_active=res.stats["edge_limits_active"],
    )
    row["_refined"] = res.mesh
    return row


def uncapped_overhead(cap, init, steps: int) -> dict:
    """The step split at >= 300k vertices and 4 views: the dtc preset without a budget
    grows the mesh in runs of ``steps`` steps until it has :data:`UNCAPPED_VERTICES`
    (at most :data:`UNCAPPED_GROW_RUNS` runs); a refine from that mesh runs ``steps``
    more, and its loop is what is measured."""
    cfg = config.preset("dtc")
    cfg.vertex_budget, cfg.min_edge_pixels = 0.0, 0.0  # the paper's limits, no cap
    cfg.runaway_vertices = 0.0  # growing past what the photos support is the point here
    cfg.iterations, cfg.checkpoint_every = steps, 0
    grown = init
    for _ in range(UNCAPPED_GROW_RUNS):
        grown = refine(cap, grown, cfg, progress=False).mesh.with_attrs(["color"])
        if grown.V >= UNCAPPED_VERTICES:
            break
    res = refine(cap, grown, cfg, progress=False)
    out = step_split(res.stats, steps)
    out.update(
        vertices_start=grown.V,
        vertices_end=res.mesh.V,
        views_per_step=cfg.views_per_step,
        steps=steps,
    )
    print(
        f"[density] uncapped: {grown.V} -> {res.mesh.V} vertices, {out['step_s']:.3f} s/step, "
        f"other / render {out['overhead_ratio']:.2f}; split {out['split_s']}",
        flush=True,
    )
    return out


def section_density(args, root, scene, good_initial_mesh, evaluate, table) -> tuple[dict, str]:
    cap, _, gt = scene(args.density_scene, root, 24, 256)
    init = good_initial_mesh(cap, gt, root / f"{args.density_scene}_24v_256px")
    runs = [(f"dense (dtc limits kept, vertex_budget {b:g})", "dtc", b) for b in args.budgets]
    runs.append(("pixel floor (default)", "synthetic", None))
    rows = []
    for label, name, budget in runs:
        cfg = config.preset(name)
        cfg.iterations, cfg.checkpoint_every = args.density_iterations, 0
        if budget is not None:  # the paper's limits, not moved up to the pixel floor
            cfg.vertex_budget, cfg.min_edge_pixels = budget, 0.0
        row = dense_row(cap, init, gt, cfg, label, evaluate)
        row.pop("_refined")
        rows.append(row)
    dense, floor = rows[0], rows[-1]  # the first budget is the default's
    res = {
        "rows": rows,
        "scene": args.density_scene,
        "dense_overhead_ratio": dense["overhead_ratio"],
        "dense_time_ratio": dense["seconds"] / floor["seconds"],
        "dense_cd_below_pixel_floor": dense["cd_refined"] < floor["cd_refined"],
    }
    if args.uncapped_steps > 0:
        res["uncapped"] = uncapped_overhead(cap, init, args.uncapped_steps)
        res["overhead_ratio_300k"] = res["uncapped"]["overhead_ratio"]
    cols = ["run", "vertices", "step_s", "render_backward_loss_s", "other_s", "overhead_ratio"]
    cols += ["cd_init", "cd_refined", "psnr_init", "psnr_refined", "seconds"]
    title = (
        f"Mesh density ({args.density_scene}, 24 views 256², good start, "
        f"{args.density_iterations} steps): dense_overhead_ratio "
        f"{res['dense_overhead_ratio']:.2f}, dense_time_ratio {res['dense_time_ratio']:.2f}"
    )
    return res, table(rows, cols, title)


def real_row(path: Path, downscale: float, steps: int) -> dict:
    from mitremesh.init import initial_mesh
    from mitremesh.pipeline import load_capture

    cap = load_capture(path, downscale=downscale)
    t0 = time.perf_counter()
    init = initial_mesh(cap, "visual_hull")
    init_s = time.perf_counter() - t0
    cfg = config.preset("dtu")
    cfg.iterations, cfg.checkpoint_every = steps, 0
    res, renderer, seconds = timed_refine(cap, init, cfg)
    refined = res.mesh.with_attrs(["color"])
    m0, m1 = held_out_metrics(renderer, cap, res, refined)
    cam = cap.views[0].camera
    row = {
        "resolution": f"{cam.width}x{cam.height}",
        "downscale": downscale,
        "train_views": len(cap.train_ids),
        "test_views": len(cap.test_ids),
        "steps": steps,
        "vertices_init": init.V,
        "vertices": refined.V,
        "psnr_masked_init": m0["psnr_masked"],
        "psnr_masked_refined": m1["psnr_masked"],
        "ssim_masked_init": m0["ssim_masked"],
        "ssim_masked_refined": m1["ssim_masked"],
        "psnr_gain_db": m1["psnr_masked"] - m0["psnr_masked"],
        "init_seconds": init_s,
        "minutes": seconds / 60.0,
        "vertex_budget": res.stats["vertex_budget"],
        "edge_limits_active": res.stats["edge_limits_active"],
        **step_split(res.stats, steps),
    }
    print(
        f"[real] {row['resolution']}: {init.V} -> {refined.V} vertices, masked PSNR "
        f"{row['psnr_masked_init']:.2f} -> {row['psnr_masked_refined']:.2f} dB, "
        f"{row['minutes']:.1f} min ({row['step_s']:.3f} s/step)",
        flush=True,
    )
    return row


def section_real(args, root, table) -> tuple[dict, str]:
    path = Path(args.dtu)
    if not (path / "cameras_sphere.npz").is_file():
        msg = f"[real] skipped: no DTU capture at {path} (cameras_sphere.npz missing)"
        print(msg, flush=True)
        return {"skipped": msg}, f"\n{msg}\n"
    rows = [real_row(path, d, args.real_steps) for d in args.real_downscales]
    res: dict = {"rows": rows, "capture": str(path)}
    for r in rows:
        res[f"real_minutes_{r['resolution']}"] = r["minutes"]
    res["real_worst_psnr_gain_db"] = float(min(r["psnr_gain_db"] for r in rows))
    cols = ["resolution", "vertices_init", "vertices", "psnr_masked_init"]
    cols += ["psnr_masked_refined", "ssim_masked_init", "ssim_masked_refined", "minutes"]
    title = f"Real capture DTU scan 65, preset dtu, {args.real_steps} steps, visual-hull start"
    return res, table(rows, cols, title)


__all__ = ["section_density", "section_real", "step_split"]
