"""The ``nomask`` section of ``scripts/bench_refine.py`` (issue 32): captures without masks.

Each row refines the same initial mesh twice, with the capture's masks and with them left
out (the background then detected outside the initial mesh's coverage, the surface held by
the trust region of :mod:`mitremesh.optimize.trust`), and evaluates both on the held-out
views *with* the masks (masked PSNR, over the run's own background):

- DTU scan 65 (``--dtu``) at ``--nomask-downscale`` (4: 400x300), visual-hull start (from the
  masks, so its outline is right), default preset, ``--nomask-steps`` steps. Keys
  ``nomask_psnr_gain_db`` (refined - initial masked PSNR of the run without masks),
  ``nomask_vertex_ratio`` (its vertices / the masked run's) and ``nomask_bbox_growth``
  (its bounding-box diagonal / the initial mesh's - 1). Skipped with a message when the
  capture is absent.
- A generated band on a cluttered background (``make-scene --background noise``),
  ``--views`` views at ``--res``, its coarse initial mesh, ``--nomask-scene-steps`` steps:
  the same columns, keys ``nomask_scene_*``.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from _bench_density import held_out_metrics, timed_refine

from mitremesh import config


def _diag(positions: np.ndarray) -> float:
    return float(np.linalg.norm(positions.max(axis=0) - positions.min(axis=0)))


def without_masks(cap):
    """``cap`` with every view's mask left out (as loading it without its mask folder)."""
    return replace(cap, views=[replace(v, mask=None) for v in cap.views])


def run_pair(cap, init, steps: int, label: str) -> dict:
    """The masked and the mask-free run of ``init`` on ``cap`` (default preset, ``steps``
    steps), both evaluated on ``cap``'s held-out views inside its masks."""
    row: dict = {"capture": label, "steps": steps, "vertices_init": init.V}
    for tag, train in (("nomask", without_masks(cap)), ("masked", cap)):
        cfg = config.preset("synthetic")
        cfg.iterations, cfg.checkpoint_every = steps, 0
        res, renderer, seconds = timed_refine(cap, init, cfg, train=train)
        refined = res.mesh.with_attrs(["color"])
        m0, m1 = held_out_metrics(renderer, cap, res, refined)
        row[f"{tag}_psnr_init"] = m0["psnr_masked"]
        row[f"{tag}_psnr_refined"] = m1["psnr_masked"]
        row[f"{tag}_psnr_gain_db"] = m1["psnr_masked"] - m0["psnr_masked"]
        row[f"{tag}_vertices"] = refined.V
        row[f"{tag}_max_vertices_during"] = max(v for _, v in res.stats["vertices"])
        row[f"{tag}_bbox_growth"] = _diag(refined.positions) / _diag(init.positions) - 1
        row[f"{tag}_minutes"] = seconds / 60
        row[f"{tag}_background"] = res.stats["background"]["mode"]
        print(
            f"[nomask] {label} {tag}: {init.V} -> {refined.V} vertices, "
            f"masked PSNR {m0['psnr_masked']:.2f} -> {m1['psnr_masked']:.2f} dB, bbox "
            f"growth {row[f'{tag}_bbox_growth']:+.4f}, {seconds / 60:.1f} min",
            flush=True,
        )
    row["vertex_ratio"] = row["nomask_vertices"] / row["masked_vertices"]
    return row


def dtu_row(path: Path, downscale: float, steps: int) -> dict:
    from mitremesh.init import initial_mesh
    from mitremesh.pipeline import load_capture

    cap = load_capture(path, downscale=downscale)
    init = initial_mesh(cap, "visual_hull")
    cam = cap.views[0].camera
    row = run_pair(cap, init, steps, f"DTU scan 65 {cam.width}x{cam.height}")
    row["downscale"] = downscale
    return row


def scene_row(args, root, scene) -> dict:
    cap, init, _ = scene("band", root, args.views, args.res, "noise")
    label = f"band, noise background, {args.views} views {args.res}px"
    return run_pair(cap, init, args.nomask_scene_steps, label)


def section_nomask(args, root, scene, table) -> tuple[dict, str]:
    rows, res = [], {}
    path = Path(args.dtu)
    if (path / "cameras_sphere.npz").is_file():
        dtu = dtu_row(path, args.nomask_downscale, args.nomask_steps)
        rows.append(dtu)
        res["capture"] = str(path)
        res["nomask_psnr_gain_db"] = dtu["nomask_psnr_gain_db"]
        res["nomask_vertex_ratio"] = dtu["vertex_ratio"]
        res["nomask_bbox_growth"] = dtu["nomask_bbox_growth"]
    else:
        msg = f"[nomask] DTU row skipped: no capture at {path} (cameras_sphere.npz missing)"
        print(msg, flush=True)
        res["skipped"] = msg
    if args.nomask_scene_steps > 0:
        sc = scene_row(args, root, scene)
        rows.append(sc)
        res["nomask_scene_psnr_gain_db"] = sc["nomask_psnr_gain_db"]
        res["nomask_scene_vertex_ratio"] = sc["vertex_ratio"]
        res["nomask_scene_bbox_growth"] = sc["nomask_bbox_growth"]
    res["rows"] = rows
    cols = ["capture", "steps", "vertices_init", "masked_vertices", "nomask_vertices"]
    cols += ["vertex_ratio", "masked_psnr_init", "masked_psnr_refined", "nomask_psnr_refined"]
    cols += ["nomask_psnr_gain_db", "nomask_bbox_growth", "nomask_minutes"]
    title = "Captures without masks (held-out views evaluated inside the masks, default preset)"
    md = table(rows, cols, title)
    if "skipped" in res:
        md += f"\n{res['skipped']}\n"
    return res, md


__all__ = ["section_nomask"]
