"""The refinement loop (DESIGN §2): render → loss → gradients → adaptive step → remesh.

:func:`refine` is the public entry point. Everything random is derived from
``(cfg.seed, step)``, so a run resumed from a checkpoint continues exactly where it stopped.
"""

from __future__ import annotations

import logging
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .. import backend
from ..config import RefineConfig
from ..geometry import bbox_diagonal, mean_edge_length
from ..mesh import Mesh
from ..remesh import remesh
from ..render.renderer import MeshRenderer
from .checkpoint import load_checkpoint, save_checkpoint
from .losses import masked_l1, rgb_loss
from .optimizer import AdaptiveOptimizer, init_state
from .regularizers import Regularizer
from .views import density_maps, estimate_colors, render_pseudo_gt, vertex_texture_density

log = logging.getLogger(__name__)

CHECKPOINT = "checkpoint.npz"


@dataclass
class RefineResult:
    """Result of :func:`refine`.

    Attributes:
        mesh: the refined mesh (positions, faces, ``color`` and the optimizer columns).
        initial: the initial mesh as used (with estimated colours if it had none).
        stats: per-step losses, vertex counts, remesh reports and timings (JSON-ready).
    """

    mesh: Mesh
    initial: Mesh
    stats: dict = field(default_factory=dict)


class _Timer:
    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)

    def __call__(self, name: str):
        timer = self

        class _Ctx:
            def __enter__(self):
                self.t = time.perf_counter()

            def __exit__(self, *exc):
                timer.seconds[name] += time.perf_counter() - self.t

        return _Ctx()


def prepare_initial(capture, mesh: Mesh, renderer: MeshRenderer, train_ids) -> Mesh:
    """A copy of ``mesh`` with colours (estimated from the photos when it has none)."""
    mesh = mesh.with_attrs(["color"]).copy()
    if "color" not in mesh.attrs:
        renderer.set_mesh(
            mesh.positions, mesh.faces, np.full((mesh.V, 3), 0.5), requires_grad=False
        )
        mesh.set_attr("color", estimate_colors(renderer, capture, train_ids, mesh.positions))
    return mesh


def refine(capture, mesh: Mesh, cfg: RefineConfig | None = None, **kwargs) -> RefineResult:
    """Refine ``mesh`` against the photos of ``capture``.

    Args:
        capture: a :class:`mitremesh.io.capture.Capture` (views with images, masks, cameras).
        mesh: the initial mesh; colours are estimated from the photos when absent.
        cfg: settings (default :class:`RefineConfig`).
        out_dir: where checkpoints go (none are written when None).
        resume: continue from ``out_dir/checkpoint.npz``.
        progress: show a tqdm progress bar.
        renderer: an existing renderer over the capture's cameras (to share compiled kernels).

    Returns:
        A :class:`RefineResult`.
    """
    cfg = cfg or RefineConfig()
    with backend.single_threaded(cfg.deterministic):
        return _refine(capture, mesh, cfg, **kwargs)


def _refine(
    capture,
    mesh: Mesh,
    cfg: RefineConfig | None = None,
    out_dir: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
    renderer: MeshRenderer | None = None,
) -> RefineResult:
    timer = _Timer()
    train_ids = list(capture.train_ids)
    if not train_ids:
        raise ValueError("capture has no training views")
    cams = [v.camera for v in capture.views]
    renderer = renderer or MeshRenderer(cams, cfg.render)
    rend_cfg = cfg.render
    t0 = time.perf_counter()

    with timer("setup"):
        initial = prepare_initial(capture, mesh, renderer, train_ids)
        diag = bbox_diagonal(initial.positions)
        lo_lim, hi_lim = (float(x) * diag for x in cfg.edge_limits)
        if cfg.min_edge_pixels > 0:
            foot = pixel_footprint(initial, [cams[i] for i in train_ids])
            lo_lim = max(lo_lim, cfg.min_edge_pixels * foot)
            hi_lim = max(hi_lim, lo_lim)
        use_geo = cfg.loss.w_geo > 0
        pseudo = render_pseudo_gt(renderer, initial, train_ids, rend_cfg.spp) if use_geo else {}
        use_density = cfg.remesh.use_density and cfg.remesh_every > 0 and cfg.optimize_positions
        dmaps = density_maps(capture, train_ids) if use_density else {}

    def update_density(mesh: Mesh) -> None:
        renderer.set_mesh(mesh.positions, mesh.faces, mesh.attrs["color"])
        mesh.set_attr("density", vertex_texture_density(renderer, capture, dmaps, mesh.positions))

    ckpt_path = Path(out_dir) / CHECKPOINT if out_dir is not None else None
    if resume:
        if ckpt_path is None:
            raise ValueError("resume needs out_dir")
        state, start, extra = load_checkpoint(ckpt_path)
        stats = extra["stats"]
        call_index = int(extra["call_index"])
        log.info("resuming from %s at step %d", ckpt_path, start)
    else:
        state = initial.copy()
        ref = (
            cfg.init_edge * diag
            if cfg.init_edge > 0
            else mean_edge_length(state.positions, state.faces)
        )
        init_state(state, float(np.clip(ref, lo_lim, hi_lim)))
        start, call_index = 0, 0
        stats = {"steps": [], "remesh": [], "vertices": [[0, state.V]]}
        if use_density:
            with timer("density"):
                update_density(state)

    opt = AdaptiveOptimizer(cfg.optim, step=start, total_steps=cfg.iterations)
    reg = Regularizer(state.V, state.faces)
    channels = ["rgb", "alpha"]
    if use_geo:
        channels += ["depth", "normal"]
    images = {i: capture.views[i].image for i in train_ids}
    masks = {i: capture.views[i].mask for i in train_ids}
    rgb_masks = {i: erode(m, cfg.loss.rgb_mask_erode) for i, m in masks.items()}

    def checkpoint(step: int) -> None:
        if ckpt_path is not None:
            save_checkpoint(ckpt_path, state, step, {"stats": stats, "call_index": call_index})

    bar = tqdm(
        range(start, cfg.iterations),
        initial=start,
        total=cfg.iterations,
        disable=not progress,
        desc="refine",
        unit="step",
    )
    step = start
    try:
        for step in bar:
            opt.advance()
            rng = np.random.default_rng([cfg.seed, step])
            views = rng.choice(
                train_ids, size=min(cfg.views_per_step, len(train_ids)), replace=False
            )
            with timer("scene_update"):
                renderer.set_mesh(state.positions, state.faces, state.attrs["color"])
            terms: dict[str, float] = defaultdict(float)
            for j, v in enumerate(views):
                v = int(v)
                seed = int(step * 64 + j)
                with timer("render"):
                    out = renderer.render(v, channels=channels, seed=seed)
                with timer("loss"):
                    grads = _image_losses(
                        out,
                        images[v],
                        masks[v],
                        rgb_masks[v],
                        pseudo.get(v),
                        cfg,
                        diag,
                        terms,
                        len(views),
                    )
                with timer("backward"):
                    renderer.backward(v, grads, seed=seed)
            with timer("backward"):
                d_pos, d_col = renderer.gradients()
            with timer("optimizer"):
                if cfg.loss.w_reg > 0 and cfg.optimize_positions:
                    scale = reg.mean_edge_length(state.positions)
                    r_val, r_grad, _ = reg(state.positions, scale, cfg.loss.w_normal_consistency)
                    terms["reg"] = cfg.loss.w_reg * r_val
                    d_pos = d_pos + cfg.loss.w_reg * r_grad
                if cfg.optimize_positions:
                    opt.step_positions(state, d_pos, reg.lap)
                if cfg.optimize_colors:
                    opt.step_colors(state, d_col)
            terms["total"] = sum(v for k, v in terms.items() if k != "total")
            stats["steps"].append({"step": step + 1, **{k: float(v) for k, v in terms.items()}})
            bar.set_postfix(loss=f"{terms['total']:.4f}", V=state.V)

            done = step + 1
            if (
                cfg.remesh_every > 0
                and cfg.optimize_positions
                and done % cfg.remesh_every == 0
                and done < cfg.iterations
            ):
                with timer("remesh"):
                    opt.update_ref_len(state, lo_lim, hi_lim)
                    state, report = remesh(state, cfg.remesh, call_index=call_index)
                    call_index += 1
                    reg = Regularizer(state.V, state.faces)
                stats["remesh"].append({"step": done, **report.counts()})
                stats["vertices"].append([done, state.V])
                if use_density and cfg.density_every > 0 and call_index % cfg.density_every == 0:
                    with timer("density"):
                        update_density(state)
            if cfg.checkpoint_every > 0 and done % cfg.checkpoint_every == 0:
                with timer("checkpoint"):
                    checkpoint(done)
    except KeyboardInterrupt:
        checkpoint(step)
        log.warning("interrupted at step %d; checkpoint written to %s", step, ckpt_path)
        raise
    finally:
        bar.close()
    stats["vertices"].append([cfg.iterations, state.V])
    stats["seconds"] = dict(timer.seconds)
    stats["seconds"]["total"] = time.perf_counter() - t0
    stats["final_vertices"] = state.V
    stats["final_faces"] = state.F
    checkpoint(cfg.iterations)
    return RefineResult(mesh=state, initial=initial, stats=stats)


def pixel_footprint(mesh: Mesh, cams) -> float:
    """Median over ``cams`` of the size of one pixel at the mesh centre's depth."""
    c = mesh.positions.mean(axis=0, keepdims=True)
    sizes = [float(cam.to_camera(c)[0, 2]) / cam.fx for cam in cams]
    return float(np.median(np.abs(sizes)))


def erode(mask, pixels: int):
    """``mask`` (H, W) bool eroded by ``pixels`` (None stays None)."""
    if mask is None or pixels <= 0:
        return mask
    import cv2

    k = np.ones((2 * pixels + 1, 2 * pixels + 1), np.uint8)
    return cv2.erode(mask.astype(np.uint8), k).astype(bool)


def _image_losses(out, image, mask, rgb_mask, pgt, cfg: RefineConfig, diag, terms, nviews):
    """Losses of one rendered view; returns the image-space gradients by channel."""
    lc = cfg.loss
    grads = {}
    w = 1.0 / nviews
    if lc.w_rgb > 0:
        val, g = rgb_loss(out["rgb"], image, rgb_mask, lc.ssim_weight)
        terms["rgb"] += w * lc.w_rgb * val
        grads["rgb"] = (w * lc.w_rgb) * g
    if mask is not None and lc.w_mask > 0:
        target = mask.astype(np.float32)
        val, g = masked_l1(out["alpha"], target, np.ones_like(target, dtype=bool))
        terms["mask"] += w * lc.w_mask * val
        grads["alpha"] = (w * lc.w_mask) * g
    if pgt is not None and lc.w_geo > 0:
        valid = (pgt["alpha"] > 0.5) & (out["alpha"] > 0.5)
        vd, gd = masked_l1(out["depth"] / diag, pgt["depth"] / diag, valid)
        vn, gn = masked_l1(out["normal"], pgt["normal"], valid)
        terms["geo"] += w * lc.w_geo * (vd + vn)
        grads["depth"] = (w * lc.w_geo / diag) * gd
        grads["normal"] = (w * lc.w_geo) * gn
    return grads
