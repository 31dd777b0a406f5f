"""Evaluate one mesh against a capture: metrics JSON and the HTML report (layer 8).

:func:`evaluate_mesh` renders the mesh (and, when given, the initial mesh it was refined
from) at the held-out views, compares the renders with the photos (PSNR/SSIM, masked and
unmasked), measures the geometry against a GT mesh (:mod:`.dtc` Chamfer) and/or the DTU
reference (:mod:`.dtu`) and/or the capture's GT depth maps (:mod:`.gt_depth`, DTC), and
writes ``metrics.json`` and ``report.html`` into a folder.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from pathlib import Path

import numpy as np

from ..atomic import write_json_atomic
from ..config import EvalConfig, RenderConfig, to_dict
from ..mesh import Mesh
from ..optimize.refine import prepare_initial
from ..optimize.report import capture_background, render_metrics
from ..render.renderer import MeshRenderer
from . import report
from .dtc import chamfer_scaled
from .dtu import DTUReference, evaluate_dtu
from .gt_depth import depth_metrics, load_gt_depth

log = logging.getLogger(__name__)

METRICS = "metrics.json"
REPORT = "report.html"


def held_out_views(capture, every: int = 0) -> list[int]:
    """Held-out view indices: every ``every``-th view, or the capture's split when 0.

    The capture's split is its ``held_out`` list or every 8th view (3DGS); a capture of
    one view is evaluated on that view.
    """
    n = len(capture.views)
    if every < 0:
        raise ValueError(f"test_every must be >= 0, got {every}")
    if every > 0:
        return list(range(0, n, every))
    return list(capture.test_ids) or list(range(n))


def _colored(capture, mesh: Mesh, renderer: MeshRenderer, train: list[int]) -> Mesh:
    if "color" in mesh.attrs:
        return mesh.with_attrs(["color"])
    log.info("mesh has no colours: estimating them from %d training views", len(train))
    return prepare_initial(capture, mesh, renderer, train)


def evaluate_mesh(
    capture,
    mesh: Mesh,
    out_dir: str | os.PathLike,
    cfg: EvalConfig | None = None,
    gt: Mesh | None = None,
    initial: Mesh | None = None,
    stats: dict | None = None,
    dtu_reference: DTUReference | None = None,
    names: dict | None = None,
    write_report: bool = True,
) -> dict:
    """Evaluate ``mesh`` and write ``metrics.json`` (+ ``report.html``) into ``out_dir``.

    Args:
        capture: a :class:`~mitremesh.io.capture.Capture`.
        mesh: the mesh to evaluate (colours estimated from the training photos if absent).
        out_dir: output folder (created).
        cfg: settings (default :class:`~mitremesh.config.EvalConfig`).
        gt: ground-truth mesh for the Chamfer distance.
        initial: the mesh before refinement, evaluated alongside for comparison.
        stats: a refinement run's ``stats.json`` (loss curve, vertex counts, timings).
        dtu_reference: DTU STL points/ObsMask/plane; the mesh is culled by the capture's
            masks and mapped to mm with ``capture.meta["scale_mats"][0]`` when present.
        names: labels for the report header (e.g. file paths).
        write_report: also write the HTML report.

    Returns:
        The metrics dict stored in ``metrics.json``.
    """
    cfg = cfg or EvalConfig()
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    test = held_out_views(capture, cfg.test_every)
    train = [i for i in range(len(capture.views)) if i not in set(test)] or test
    renderer = MeshRenderer(capture.cameras, RenderConfig(spp=cfg.spp))
    meshes = {"evaluated": _colored(capture, mesh, renderer, train)}
    if initial is not None:
        meshes["initial"] = _colored(capture, initial, renderer, train)

    gt_depth = load_gt_depth(capture)  # DTC: per-view GT z, {} for other captures
    spec = _background_spec(cfg, stats)
    first = meshes.get("initial", meshes["evaluated"])
    bg = capture_background(capture, spec, renderer, first, train, cfg.spp)
    result: dict = {"test_views": test, "views": len(capture.views), "render": {}}
    result["background"] = bg.summary()
    result["geometry"] = {}
    renders: dict[str, dict[int, np.ndarray]] = {}
    train_cams = [capture.views[i].camera for i in train]
    for key, m in meshes.items():
        result[key] = {"vertices": m.V, "faces": m.F}
        metrics, renders[key] = render_metrics(renderer, capture, m, test, cfg.spp, bg)
        for row in metrics["per_view"]:
            row["name"] = capture.views[row["view"]].name
        result["render"][key] = metrics
        geo: dict = {}
        if gt is not None:
            geo["chamfer"] = chamfer_scaled(m, gt, cfg.chamfer)
            geo["chamfer_observed"] = chamfer_scaled(m, gt, cfg.chamfer, cameras=train_cams)
        if dtu_reference is not None:
            geo["dtu"] = _dtu(capture, m, dtu_reference, cfg)
        if gt_depth:
            geo["gt_depth"] = depth_metrics(capture, m, renderer, gt_depth, cfg.chamfer, cfg.spp)
        if geo:
            result["geometry"][key] = geo
    if stats is not None:
        result["refine"] = {
            k: stats[k]
            for k in ("seconds", "final_vertices", "final_faces", "coverage")
            if k in stats
        }
        if "summary" in stats:
            result["refine"]["summary"] = stats["summary"]
    result["config"] = to_dict(cfg)
    result["seconds"] = time.perf_counter() - t0
    result["names"] = dict(names or {})
    write_json_atomic(out / METRICS, result)
    if write_report:
        page = _page(capture, result, renders, stats or {}, cfg)
        report.write_html(out / REPORT, page)
    log.info("wrote %s (%.1f s)", out / METRICS, result["seconds"])
    return result


def _background_spec(cfg: EvalConfig, stats: dict | None):
    """cfg's background when set, else the refine run's (its stats.json), else auto."""
    bg = (stats or {}).get("background")
    if not bg or cfg.background != "auto":
        return cfg.background
    return "photo" if bg["mode"] == "photo" else ",".join(str(c) for c in bg["color"])


def _dtu(capture, mesh: Mesh, ref: DTUReference, cfg: EvalConfig) -> dict:
    with_mask = [v for v in capture.views if v.mask is not None]
    cams = [v.camera for v in with_mask] or None
    masks = [v.mask for v in with_mask] or None
    scale_mats = capture.meta.get("scale_mats")
    scale = scale_mats[0] if scale_mats else None
    return evaluate_dtu(mesh, ref, cfg.dtu, cams, masks, scale)


#: key of :func:`~mitremesh.evaluate.dtc.chamfer_scaled` -> report label.
CHAMFER_LABELS = {
    "accuracy": "Chamfer accuracy",
    "completeness": "Chamfer completeness",
    "chamfer": "Chamfer distance (mean)",
}


def _rows(result: dict) -> list[tuple]:
    """(name, initial, evaluated, higher_is_better) rows of the report's metrics table."""
    r, g = result["render"], result["geometry"]
    has_init = "initial" in r
    rows = []

    def add(name, get, higher):
        try:
            b = get("evaluated")
        except KeyError:
            return
        a = None
        if has_init:
            try:
                a = get("initial")
            except KeyError:
                a = None
        rows.append((name, a, b, higher))

    for k, higher in (("psnr", True), ("ssim", True), ("psnr_masked", True)):
        add(k.replace("_", " "), lambda m, k=k: r[m][k], higher)
    add("ssim masked", lambda m: r[m]["ssim_masked"], True)
    for k, label in CHAMFER_LABELS.items():
        add(label, lambda m, k=k: g[m]["chamfer"][k], False)
    add("F-score", lambda m: g[m]["chamfer"]["fscore"], True)
    add(
        "Chamfer, observed surface (mean)",
        lambda m: g[m]["chamfer_observed"]["chamfer"],
        False,
    )
    add("Chamfer vs GT depth", lambda m: g[m]["gt_depth"]["chamfer"]["chamfer"], False)
    add("depth error / diagonal", lambda m: g[m]["gt_depth"]["depth_abs_diag"], False)
    for k in ("accuracy", "completeness", "overall"):
        add(f"DTU {k} (mm)", lambda m, k=k: g[m]["dtu"][k], False)
    add("vertices", lambda m: result[m]["vertices"], None)
    add("faces", lambda m: result[m]["faces"], None)
    return rows


def _page(capture, result: dict, renders: dict, stats: dict, cfg: EvalConfig) -> str:
    ev = result["render"]["evaluated"]["per_view"]
    per_view = []
    for i, row in enumerate(ev):
        init = result["render"]["initial"]["per_view"][i] if "initial" in result["render"] else {}
        line = {"view": row["view"], "name": row["name"]}
        if "psnr" in init:
            line["psnr initial"] = init["psnr"]
        line["psnr"], line["ssim"] = row["psnr"], row["ssim"]
        if "psnr_masked" in init:
            line["psnr masked initial"] = init["psnr_masked"]
        if "psnr_masked" in row:
            line["psnr masked"] = row["psnr_masked"]
        per_view.append(line)
    panels = []
    for i in result["test_views"][: cfg.report_views]:
        photo = capture.views[i].image
        p = {"name": capture.views[i].name, "photo": photo}
        p["refined"] = renders["evaluated"][i]
        p["err_refined"] = report.error_map(p["refined"], photo, cfg.error_max)
        if "initial" in renders:
            p["initial"] = renders["initial"][i]
            p["err_initial"] = report.error_map(p["initial"], photo, cfg.error_max)
        panels.append(p)
    meta = {**result["names"], "views": f"{result['views']} ({len(result['test_views'])} held out)"}
    if "refine" in result and "seconds" in result["refine"]:
        sec = result["refine"]["seconds"]
        # refine sums the segments of a resumed / extended run into its total
        meta["refinement time"] = f"{sec.get('total', float('nan')):.1f} s"
    cover = result.get("refine", {}).get("coverage")
    if cover:
        meta["initial vertices seen by no training view"] = (
            f"{cover['unseen']} of {cover['vertices']} ({100 * cover['unseen_fraction']:.1f} %; "
            f"{100 * cover['below_two_fraction']:.1f} % by fewer than two)"
        )
    plots = {"loss terms per step": report.loss_plot(stats)}
    plots["vertex count per step"] = report.vertex_plot(stats)
    details = {"eval": dataclasses.asdict(cfg)}
    return report.build_html(
        "mitremesh evaluation", meta, _rows(result), per_view, panels, plots, cfg.error_max, details
    )
