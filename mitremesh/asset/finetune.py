"""Texture fine-tuning by differentiable rendering against the training photos.

The texels are the only unknowns: each step renders a few training views of the textured
mesh (:class:`~mitremesh.asset.render.TexturedRenderer`), compares them with the photos
exactly as refinement does (the capture's :class:`~mitremesh.io.background.Background`:
renders composited onto a constant colour or onto the per-pixel photo background; the
photometric loss ``(1 - w)·L1 + w·(1 - SSIM)`` of :func:`mitremesh.optimize.losses.rgb_loss`
inside the mask eroded by ``rgb_mask_erode``, or inside the rendered coverage without
masks), back-propagates the image gradients to the texture and takes one ``mi.ad.Adam``
step (updates masked to the texels that received a gradient), clamped to [0, 1]. The
result is the mean of the iterates of the last part of the run
(``FinetuneConfig.average_from``), as in :mod:`mitremesh.relight.finetune`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from ..io.background import Background, composite
from ..optimize.losses import rgb_loss
from ..optimize.refine import erode
from .config import FinetuneConfig
from .render import TEXTURE_KEY, TexturedRenderer

log = logging.getLogger(__name__)


@dataclass
class FinetuneReport:
    """Losses per step and wall time of a fine-tuning run."""

    steps: int = 0
    losses: list[float] = field(default_factory=list)
    seconds: float = 0.0


def _view_loss(renderer, view, background: Background, i: int, cfg, seed: int, w: float) -> float:
    """Render view ``i``, accumulate its texel gradient times ``w``; returns its loss."""
    out = renderer.render(i, spp=cfg.spp, seed=seed)
    bg = background.image(i)
    rgb = out["rgb"] if bg is None else composite(out["rgb"], out["alpha"], bg)
    mask = erode(view.mask, cfg.rgb_mask_erode)
    if mask is None:
        mask = erode(out["alpha"] > 0.5, cfg.rgb_mask_erode)
    val, g = rgb_loss(rgb, background.photo(view), mask, cfg.ssim_weight)
    renderer.backward(i, g * w)
    return float(val)


def finetune_texture(
    renderer: TexturedRenderer,
    capture,
    background: Background,
    cfg: FinetuneConfig,
    train_ids=None,
) -> FinetuneReport:
    """Optimize ``renderer``'s texture against the training photos of ``capture``.

    Args:
        renderer: over the capture's cameras (view index = capture view index), its
            background set to ``background.render_color``.
        background: the capture's background (see :func:`mitremesh.optimize.report.capture_background`).
        train_ids: the views to fit (default ``capture.train_ids``).

    Returns:
        A :class:`FinetuneReport`; the texture stays in ``renderer``.
    """
    import drjit as dr
    import mitsuba as mi

    ids = [int(i) for i in (capture.train_ids if train_ids is None else train_ids)]
    if not ids:
        raise ValueError("finetune_texture: no training views")
    report = FinetuneReport()
    if cfg.steps <= 0:
        return report
    t0 = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    params = renderer.params
    opt = mi.ad.Adam(lr=cfg.lr, mask_updates=True)
    opt[TEXTURE_KEY] = params[TEXTURE_KEY]
    params.update(opt)
    k = min(cfg.views_per_step, len(ids))
    first_avg = min(int(cfg.average_from * cfg.steps), cfg.steps - 1)
    mean, n_avg = None, 0
    for step in range(cfg.steps):
        picked = rng.choice(ids, size=k, replace=False)
        loss = 0.0
        for j, i in enumerate(picked):
            seed = step * 1000 + j
            view = capture.views[i]
            loss += _view_loss(renderer, view, background, int(i), cfg, seed, 1.0 / k) / k
        opt.step()
        opt[TEXTURE_KEY] = dr.clip(opt[TEXTURE_KEY], 0.0, 1.0)
        params.update(opt)
        if step >= first_avg:
            x = params[TEXTURE_KEY].numpy()  # sync
            mean = x.astype(np.float64) if mean is None else mean + x
            n_avg += 1
        report.losses.append(loss)
        report.steps += 1
        if step % 20 == 0 or step == cfg.steps - 1:
            log.info("texture fine-tuning step %d/%d: loss %.5f", step + 1, cfg.steps, loss)
    renderer.set_texture((mean / n_avg).astype(np.float32))
    report.seconds = time.perf_counter() - t0
    return report
