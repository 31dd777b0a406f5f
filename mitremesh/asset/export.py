"""Light textured assets from a dense vertex-coloured mesh: decimate, atlas, bake, fine-tune.

:func:`make_asset` runs the steps in memory; :func:`export_asset` also loads its inputs
from paths and writes ``OUT/asset.glb`` (or ``asset.obj`` + ``.mtl`` + ``.png``) and
``OUT/asset.json`` (counts, seconds per phase, file sizes, the texture's colour space).

Colour space: the texture holds what the photos hold, like the refined vertex colours
(sRGB-encoded for 8-bit photos; see :mod:`mitremesh.io.textured` for the files).
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..atomic import check_output_path, write_json_atomic
from ..errors import InputError
from ..extras import require_extra
from ..geometry import vertex_normals
from ..io.capture import View
from ..io.meshes import load_mesh
from ..io.textured import TEXTURED_SUFFIXES, TexturedMesh, save_textured
from ..mesh import Mesh
from ..optimize.report import capture_background, photo_metrics
from ..render.renderer import MeshRenderer
from .atlas import pad_texture, uv_atlas
from .bake import bake_texture, dense_colors
from .config import AssetConfig, FinetuneConfig
from .decimate import decimate
from .finetune import FinetuneReport, finetune_texture
from .render import TexturedRenderer

log = logging.getLogger(__name__)

#: File name stem of the asset inside the output folder.
ASSET_STEM = "asset"


@dataclass
class AssetResult:
    """A textured asset and how it was made.

    Attributes:
        asset: the textured mesh.
        light: the welded decimated mesh, with ``color`` from the dense mesh (vertex colours).
        report: JSON-ready counts and seconds per phase.
        background: the capture's Background (None without a capture).
        renderer: a TexturedRenderer over the capture's cameras (None without a capture).
        covered: (R, R) bool texels on a triangle (the rest is gutter, see
            :func:`mitremesh.asset.atlas.pad_texture`).
        files: the files written (:func:`export_asset`).
    """

    asset: TexturedMesh
    light: Mesh
    report: dict
    background: object = None
    renderer: TexturedRenderer | None = None
    covered: np.ndarray | None = None
    files: list[Path] = field(default_factory=list)


def _photo_views(capture, background) -> list[View]:
    """Training views with their photos as seen over ``background``."""
    return [View(v.name, v.camera, background.photo(v), v.mask) for v in capture.train_views]


def make_asset(dense: Mesh, capture=None, cfg: AssetConfig | None = None) -> AssetResult:
    """Decimate ``dense``, cut a UV atlas, bake a texture and optionally fine-tune it.

    Args:
        dense: the refined mesh with a ``color`` column (the source of the texture without
            a capture, and of texels no photo sees).
        capture: a Capture (its training views: the background, ``bake="photos"`` and
            fine-tuning use them), or None.
        cfg: settings (default :class:`AssetConfig`).
    """
    cfg = cfg or AssetConfig()
    for module in ("pymeshlab", "xatlas"):
        require_extra(module, "export-asset")
    if "color" not in dense.attrs:
        raise InputError("export-asset: the mesh has no vertex colours (a refined mesh has)")
    if cfg.bake not in ("mesh", "photos"):
        raise InputError(f"bake: expected 'mesh' or 'photos', got {cfg.bake!r}")
    if capture is None and (cfg.finetune.steps > 0 or cfg.bake == "photos"):
        what = "fine-tuning" if cfg.finetune.steps > 0 else "baking from photos"
        raise InputError(f"export-asset: {what} needs the photos (give a capture)")
    seconds, t = {}, time.perf_counter()
    light, fixes = decimate(dense, cfg.faces)
    nrm = vertex_normals(light.positions, light.faces)
    light.set_attr("color", dense_colors(dense, light.positions, nrm))
    seconds["decimate"], t = time.perf_counter() - t, time.perf_counter()
    atlas = uv_atlas(light.positions, light.faces, cfg.texture, cfg.padding)
    seconds["atlas"], t = time.perf_counter() - t, time.perf_counter()
    background, views, space = None, None, cfg.color_space
    if capture is not None:
        space = capture.meta.get("color_space", "srgb")
        probe = MeshRenderer(capture.cameras)
        background = capture_background(capture, cfg.background, probe, light, capture.train_ids)
        views = _photo_views(capture, background) if cfg.bake == "photos" else None
    texture, covered, bake = bake_texture(light, atlas, views, dense)
    seconds["bake"], t = time.perf_counter() - t, time.perf_counter()
    asset = TexturedMesh(
        light.positions[atlas.vmap], atlas.faces, atlas.uv, texture, nrm[atlas.vmap], space
    )
    renderer = None
    if capture is not None:
        renderer = TexturedRenderer(capture.cameras, asset, spp=cfg.spp)
        renderer.set_background(background.render_color)
    report = {
        "dense": {"vertices": dense.V, "faces": dense.F},
        "light": {"vertices": light.V, "faces": light.F, "repairs": fixes},
        "asset": {"vertices": asset.V, "charts": atlas.charts, **bake},
        "color_space": space,
        "source": "photos" if views is not None else "vertex colours",
        "config": asdict(cfg),
        "seconds": seconds,
    }
    if background is not None:
        report["background"] = background.summary()
    result = AssetResult(asset, light, report, background, renderer, covered)
    if cfg.finetune.steps > 0:
        finetune_asset(result, capture, cfg.finetune)
    return result


def finetune_asset(result: AssetResult, capture, cfg: FinetuneConfig) -> FinetuneReport:
    """Fine-tune ``result``'s texture in place against ``capture``'s training photos (then
    refill the gutter from the tuned charts); adds ``finetune`` to its report."""
    if result.renderer is None:
        raise ValueError("finetune_asset: the asset was made without a capture")
    tune = finetune_texture(result.renderer, capture, result.background, cfg)
    result.asset.texture = pad_texture(result.renderer.texture, result.covered)
    result.renderer.set_texture(result.asset.texture)
    result.report["seconds"]["finetune"] = tune.seconds
    result.report["finetune"] = {
        "steps": tune.steps,
        "loss_first": tune.losses[0] if tune.losses else None,
        "loss_last": tune.losses[-1] if tune.losses else None,
    }
    return tune


def asset_metrics(result: AssetResult, capture, view_ids=None, spp: int | None = None):
    """Mean PSNR/SSIM (masked too) of the asset's renders against ``view_ids`` (default
    the held-out views), as :func:`mitremesh.optimize.report.render_metrics` measures a
    vertex-coloured mesh (same integrator, seeds and background).

    Returns:
        (metrics, renders): as :func:`~mitremesh.optimize.report.render_metrics`.
    """
    if result.renderer is None:
        raise ValueError("asset_metrics: the asset was made without a capture")
    ids = capture.test_ids if view_ids is None else view_ids
    r = result.renderer

    def render(i: int) -> dict:
        return r.render(i, spp=spp, seed=20_000 + i)

    return photo_metrics(render, capture, ids, result.background)


def export_asset(
    mesh: Mesh | str | os.PathLike,
    out: str | os.PathLike,
    capture=None,
    faces: int = 20_000,
    texture: int = 2048,
    format: str = "glb",  # noqa: A002 - the CLI's name
    finetune: int = 0,
    downscale: float = 1.0,
    cfg: AssetConfig | None = None,
    evaluate: bool = True,
) -> AssetResult:
    """Write a light textured asset of a refined mesh into the folder ``out``.

    Args:
        mesh: the refined vertex-coloured mesh, or its PLY/OBJ path.
        out: output folder (``asset.glb`` or ``asset.obj/.mtl/.png``, ``asset.json``).
        capture: a Capture or a capture path to bake the texture from the photos; None
            bakes the mesh's vertex colours.
        faces, texture, finetune: face budget, texture side, fine-tuning steps (these
            override ``cfg``'s fields).
        format: ``glb`` or ``obj``.
        downscale: photo downscale when ``capture`` is a path.
        evaluate: with a capture that has held-out views, store the asset's mean PSNR/SSIM
            on them (:func:`asset_metrics`) as ``report["held_out"]``.

    Returns:
        The :class:`AssetResult` (``files`` lists what was written).
    """
    suffix = f".{str(format).lower()}"
    if suffix not in TEXTURED_SUFFIXES:
        raise InputError(f"format: expected glb or obj, got {format!r}")
    cfg = cfg or AssetConfig()
    cfg.faces, cfg.texture, cfg.finetune.steps = int(faces), int(texture), int(finetune)
    out = Path(out)
    inputs = [p for p in (mesh, capture) if isinstance(p, str | os.PathLike)]
    check_output_path(out, [Path(p) for p in inputs], folder=True)
    if isinstance(mesh, str | os.PathLike):
        mesh = load_mesh(mesh)
    if isinstance(capture, str | os.PathLike):
        from ..pipeline import load_capture

        capture = load_capture(capture, downscale=downscale)
    result = make_asset(mesh, capture, cfg)
    if evaluate and capture is not None and capture.test_ids:
        m, _ = asset_metrics(result, capture)
        result.report["held_out"] = {k: v for k, v in m.items() if k != "per_view"}
    out.mkdir(parents=True, exist_ok=True)
    result.files = save_textured(out / f"{ASSET_STEM}{suffix}", result.asset)
    result.report["files"] = {p.name: p.stat().st_size for p in result.files}
    write_json_atomic(out / f"{ASSET_STEM}.json", result.report)
    result.files.append(out / f"{ASSET_STEM}.json")
    return result
