"""A trust region for views without masks: the initial mesh's own silhouette, grown a little.

Without a mask nothing in a view tells the object from its background. With a ``photo``
background (:mod:`mitremesh.io.background`) the photo outside the initial coverage is
matched exactly whether a surface covers it or not, so the photometric loss costs nothing
where the mesh spreads over the background; on a textured one (DTU scan 65's table) a
vertex colour fits it better than the smeared background fill inside the initial silhouette,
and the rgb gradient pushes the outer vertices outward (measured: 5-10x the pull of the
pseudo-GT and regularizer terms on them), so the surface grows into the table.

The trust region keeps a run near its initial silhouette: in each view without a mask, the
pixels within ``trust_px`` of the initial mesh's rendered coverage are free; beyond them a
weight ramps from 0 to 1 over the next ``trust_px`` pixels (a soft mask). The rendered
coverage is penalised with that weight (``alpha·w``, weighted like the silhouette term) and
the photometric loss is limited to the free pixels. Shrinking is never penalised.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..mesh import Mesh
from ..render.renderer import MeshRenderer


def trust_weights(alpha: np.ndarray, trust_px: float) -> np.ndarray:
    """(H, W) float32 penalty weight outside the coverage ``alpha`` (H, W) > 0.5 grown by
    ``trust_px`` pixels: 0 within that distance, ramping linearly to 1 at ``2·trust_px``.

    Raises:
        ValueError: ``alpha`` not 2-D or ``trust_px`` not > 0.
    """
    alpha = np.asarray(alpha)
    if alpha.ndim != 2:
        raise ValueError(f"trust_weights: alpha must be (H, W), got {alpha.shape}")
    if not trust_px > 0:
        raise ValueError(f"trust_weights: trust_px must be > 0, got {trust_px}")
    outside = (alpha <= 0.5).astype(np.uint8)
    if not outside.any():
        return np.zeros(alpha.shape, np.float32)
    if outside.all():  # the initial mesh is not in this view: trust nothing
        return np.ones(alpha.shape, np.float32)
    dist = cv2.distanceTransform(outside, cv2.DIST_L2, 5)  # px to the nearest covered pixel
    return np.clip((dist - trust_px) / trust_px, 0.0, 1.0).astype(np.float32)


def trust_maps(
    renderer: MeshRenderer, mesh: Mesh, masks: dict, trust_px: float, spp: int, pseudo=None
) -> dict:
    """View -> :func:`trust_weights` of ``mesh``'s coverage for the views whose mask is
    None (views with a mask, and every view when ``trust_px`` is 0, map to None).

    Args:
        renderer: renders ``mesh``'s alpha (loaded here unless ``pseudo`` has every view).
        masks: view -> (H, W) bool mask or None (the training views).
        pseudo: view -> pseudo-GT maps with an ``alpha`` of ``mesh`` at this size, if any.
    """
    free = [i for i, m in masks.items() if m is None] if trust_px > 0 else []
    out = {i: None for i in masks}
    if not free:
        return out
    pseudo = pseudo or {}
    if any(i not in pseudo for i in free):
        colors = mesh.attrs.get("color", np.full((mesh.V, 3), 0.5))
        renderer.set_mesh(mesh.positions, mesh.faces, colors, requires_grad=False)
    for i in free:
        if i in pseudo:
            alpha = pseudo[i]["alpha"]
        else:
            alpha = renderer.render(i, channels=("alpha",), spp=spp, seed=10_000 + i)["alpha"]
        out[i] = trust_weights(alpha, trust_px)
    return out


def trust_penalty(alpha: np.ndarray, weights: np.ndarray) -> tuple[float, np.ndarray]:
    """Mean ``alpha·weights`` over the image and its (H, W) gradient w.r.t. ``alpha``."""
    n = max(alpha.size, 1)
    val = float((np.asarray(alpha, np.float64) * weights).sum() / n)
    return val, (weights / n).astype(np.float32)


__all__ = ["trust_maps", "trust_penalty", "trust_weights"]
