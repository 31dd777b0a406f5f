"""Pictures and numbers of a refinement run: held-out metrics, before/after renders, plots."""

from __future__ import annotations

import io
import logging
from pathlib import Path

import numpy as np

from ..atomic import write_bytes_atomic
from ..io.background import Background, composite, parse_background, resolve_background
from ..mesh import Mesh
from ..metrics import psnr, ssim
from ..render.renderer import MeshRenderer

log = logging.getLogger(__name__)


def capture_background(
    capture, spec, renderer: MeshRenderer, mesh: Mesh, view_ids, spp: int = 2
) -> Background:
    """The capture's :class:`Background` for ``spec`` (see ``RefineConfig.background``),
    also set as ``renderer``'s own background.

    Views without masks are told from their background by ``mesh``'s coverage (rendered
    alpha > 0.5) when the background has to be detected.

    Args:
        capture: the Capture. spec: auto, photo, black, white or R,G,B.
        mesh: a mesh with a ``color`` column (the initial mesh).
        view_ids: the views whose photos are used for detection (training views).
    """
    masks = None
    views = capture.views
    if isinstance(parse_background(spec), str) and any(v.mask is None for v in views):
        renderer.set_mesh(mesh.positions, mesh.faces, mesh.attrs["color"], requires_grad=False)
        masks = {
            i: renderer.render(i, channels=("alpha",), spp=spp, seed=10_000 + i)["alpha"] > 0.5
            for i in range(len(views))
            if views[i].mask is None
        }
    bg = resolve_background(capture, spec, view_ids, masks)
    renderer.set_background(bg.render_color)
    rgb = ", ".join(f"{c:.3f}" for c in bg.color)
    log.info("background %s (%s): %s", bg.mode, rgb, bg.source)
    return bg


def render_metrics(
    renderer: MeshRenderer,
    capture,
    mesh: Mesh,
    view_ids,
    spp: int = 4,
    background: Background | None = None,
) -> dict:
    """Mean PSNR/SSIM of ``mesh`` renders against the photos of ``view_ids``.

    Args:
        background: what renders and photos are composited onto (a refinement's
            ``RefineResult.background``); None = the renderer's current colour, photos
            as loaded.

    Returns a dict with ``psnr``, ``ssim`` (unmasked) and ``psnr_masked``/``ssim_masked``
    (inside the masks, when the capture has masks), plus the per-view lists and renders.
    """
    renderer.set_mesh(mesh.positions, mesh.faces, mesh.attrs["color"])
    if background is not None:
        renderer.set_background(background.render_color)

    def render(i: int) -> dict:
        return renderer.render(i, channels=("rgb", "alpha"), spp=spp, seed=20_000 + i)

    return photo_metrics(render, capture, view_ids, background)


def photo_metrics(render, capture, view_ids, background: Background | None = None) -> dict:
    """:func:`render_metrics` of any renderer: ``render(i) -> {"rgb", "alpha"}`` gives view
    ``i`` over the renderer's own background (``background.render_color`` when given)."""
    rows, renders = [], {}
    for i in (int(i) for i in view_ids):
        view = capture.views[i]
        out = render(i)
        img, photo = out["rgb"], view.image
        if background is not None:
            bg = background.image(i)
            img = img if bg is None else composite(img, out["alpha"], bg)
            photo = background.photo(view)
        img = np.clip(img, 0, 1)
        renders[i] = img
        row = {"view": i, "psnr": psnr(img, photo), "ssim": ssim(img, photo)}
        if view.mask is not None:
            row["psnr_masked"] = psnr(img, photo, view.mask)
            row["ssim_masked"] = ssim(img, photo, view.mask)
        rows.append(row)
    out = {k: float(np.mean([r[k] for r in rows])) for k in rows[0] if k != "view"}
    out["per_view"] = rows
    return out, renders


def before_after_png(
    path: str | Path, photos, before, after, labels=("photo", "initial", "refined")
):
    """Write a grid (one row per view: photo | before | after) as PNG, atomically."""
    import cv2

    rows = []
    for p, b, a in zip(photos, before, after):
        rows.append(np.concatenate([p, b, a], axis=1))
    grid = np.concatenate(rows, axis=0)
    img = (np.clip(grid, 0, 1) * 255 + 0.5).astype(np.uint8)
    h = max(14, img.shape[1] // 60)
    header = np.full((h * 2, img.shape[1], 3), 255, np.uint8)
    w = img.shape[1] // 3
    for k, text in enumerate(labels):
        cv2.putText(
            header,
            text,
            (k * w + 4, int(h * 1.5)),
            cv2.FONT_HERSHEY_SIMPLEX,
            h / 28,
            (0, 0, 0),
            1,
            cv2.LINE_AA,
        )
    img = np.concatenate([header, img], axis=0)
    ok, buf = cv2.imencode(".png", img[..., ::-1])
    if not ok:
        raise RuntimeError(f"{path}: PNG encoding failed")
    write_bytes_atomic(path, buf.tobytes())


def loss_plot_png(path: str | Path, stats: dict) -> None:
    """Loss terms and vertex count over the steps, as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = stats["steps"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.6))
    keys = sorted({k for s in steps for k in s if k != "step"})
    x = [s["step"] for s in steps]
    for k in keys:
        ax1.plot(x, [s.get(k, np.nan) for s in steps], label=k, lw=1)
    ax1.set_yscale("log")
    ax1.set_xlabel("step")
    ax1.set_title("loss")
    ax1.legend(fontsize=7)
    vx, vy = zip(*stats["vertices"])
    ax2.step(vx, vy, where="post")
    ax2.set_xlabel("step")
    ax2.set_title("vertices")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    write_bytes_atomic(path, buf.getvalue())
