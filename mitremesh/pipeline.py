"""End-to-end jobs used by the CLI and by scripts: load inputs, refine a capture into a folder.

:func:`load_capture` is the one capture loader: it dispatches a Mitsuba scene ``.xml`` to
:func:`mitremesh.render.scene_xml.index_scene` and every other layout to
:func:`mitremesh.io.capture.index_capture`, then reads the pixels with
:func:`mitremesh.io.capture.read_capture`.

Outputs of :func:`refine_to_folder` (all written atomically, inputs never touched):
``refined.ply`` (uchar colours), ``config.toml``, ``stats.json`` (per-step losses, vertex
counts, time split, metrics; written last: the marker of a finished run), ``before_after.png``,
``loss.png``, ``checkpoint.npz``.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

from . import config as config_mod
from .atomic import check_output_path, write_json_atomic
from .config import LargeStepsConfig, RefineConfig
from .errors import InputError
from .io.capture import Capture, check_downscale, detect_format, index_capture, read_capture
from .io.meshes import save_mesh
from .lock import folder_lock
from .mesh import Mesh
from .metrics import chamfer
from .optimize.baseline import refine_largesteps
from .optimize.checkpoint import check_resume, run_identity
from .optimize.refine import CHECKPOINT, refine
from .optimize.report import before_after_png, loss_plot_png, render_metrics
from .render.renderer import MeshRenderer

log = logging.getLogger(__name__)


def load_capture(
    path: str | os.PathLike,
    downscale: float = 1,
    skip_missing: bool = False,
    square: bool = True,
) -> Capture:
    """Load every view of a capture (layouts and rules: :mod:`mitremesh.io.capture`).

    Args:
        path: capture folder, a transforms ``.json``, a cameras ``.npz`` or a scene ``.xml``.
        downscale: divide image sizes by this factor (area averaging; cameras follow).
        skip_missing: drop cameras without an image file instead of raising.
        square: make pixels square when ``fx != fy``
            (:func:`mitremesh.io.capture.square_pixels`).

    Returns:
        The capture; for a scene XML ``meta["scene_mesh"]`` holds its first mesh (or None).
    """
    check_downscale(downscale)
    if detect_format(path) == "mitsuba":
        from .render.scene_xml import index_scene

        idx = index_scene(path, skip_missing=skip_missing)
    else:
        idx = index_capture(path, skip_missing=skip_missing)
    return read_capture(idx, downscale=downscale, square=square)


def load_inputs(
    capture: Path | None = None,
    scene: Path | None = None,
    mesh: Path | None = None,
    init: str | None = None,
    gaussians: Path | None = None,
    depth: Path | None = None,
    downscale: float = 1.0,
    depth_scale: float | None = None,
):
    """Load (capture, initial mesh) from a capture folder or a Mitsuba scene XML.

    The mesh comes from ``mesh``, else from the scene XML, else from the initial-mesh step
    ``init`` (visual hull from masks, TSDF of depth maps or of a 3DGS PLY; ``depth_scale``
    is :attr:`~mitremesh.config.InitConfig.depth_scale`).

    Raises:
        InputError: no mesh source, or the mesh lies outside every camera's view.
    """
    from .io.camera import require_in_view
    from .io.meshes import load_mesh

    capture = load_capture(scene if scene is not None else capture, downscale=downscale)
    xml_mesh = capture.meta.get("scene_mesh") if scene is not None else None
    if mesh is not None:
        loaded, source = load_mesh(mesh), str(mesh)
    elif init is None and xml_mesh is not None:
        loaded, source = xml_mesh, f"{scene}: the scene's mesh"
    elif init is None:
        raise InputError("no initial mesh: give --mesh PATH, a scene XML with a mesh, or --init")
    else:
        from .init import initial_mesh

        loaded = initial_mesh(
            capture,
            method=init,
            gaussians_path=gaussians,
            depth_dir=depth,
            cfg=config_mod.InitConfig(depth_scale=depth_scale),
        )
        source = f"--init {init}: the initial mesh"
    require_in_view(loaded.positions, capture.cameras, source)
    return capture, loaded


#: The result files of :func:`refine_to_folder` that must not overwrite an input.
RESULT_FILES = ("refined.ply", "stats.json", "config.toml", "checkpoint.npz")
#: Written last, when every other result file is in place: a folder holds a finished run
#: exactly when it holds this file.
MARKER = "stats.json"
#: The result files besides the marker (``refined.<format>`` files come with them).
RESULT_IMAGES = ("before_after.png", "loss.png")


def refine_to_folder(
    capture,
    mesh: Mesh,
    out_dir: str | Path,
    cfg: RefineConfig | LargeStepsConfig | None = None,
    gt: Mesh | None = None,
    resume: bool = False,
    progress: bool = True,
    inputs: list[Path] | None = None,
    formats: tuple[str, ...] = (),
) -> dict:
    """Refine ``mesh`` against ``capture`` and write the results into ``out_dir``.

    ``cfg`` picks the method: a :class:`RefineConfig` runs mitremesh's refinement, a
    :class:`LargeStepsConfig` Mitsuba's fixed-topology recipe
    (:func:`~mitremesh.optimize.baseline.refine_largesteps`; no checkpoints, no resume).
    Both write the same result files.

    The folder is locked for the run (:func:`mitremesh.lock.folder_lock`: a second run into
    it is refused). A run first removes the result files of an earlier run there (the
    checkpoint stays for ``resume``), writes ``config.toml`` and checkpoints while it runs,
    and at the end ``refined.ply`` (and ``refined.<f>`` for each of ``formats``, "obj" or
    "glb"), the report images and, last, :data:`MARKER` (``stats.json``). A failure while
    writing them removes those written so far: either the whole result set is there or
    no ``stats.json`` says the run finished.

    Returns:
        The summary dict also stored under ``"summary"`` in ``stats.json``.
    """
    cfg = cfg or RefineConfig()
    if resume and isinstance(cfg, LargeStepsConfig):
        raise InputError("--resume: the largesteps method writes no checkpoints")
    out = Path(out_dir)
    check_output_path(out, list(inputs or []), files=RESULT_FILES)
    with folder_lock(out):
        if resume:  # before anything is written: a refused resume leaves the folder as it was
            check_resume(out / CHECKPOINT, run_identity(capture, mesh, cfg))
        _remove_results(out, formats)
        config_mod.save(cfg, out / "config.toml")
        if isinstance(cfg, LargeStepsConfig):
            renderer = MeshRenderer([v.camera for v in capture.views])
            result = refine_largesteps(capture, mesh, cfg, renderer=renderer, progress=progress)
        else:
            renderer = MeshRenderer([v.camera for v in capture.views], cfg.render)
            result = refine(
                capture, mesh, cfg, out_dir=out, resume=resume, progress=progress,
                renderer=renderer,
            )  # fmt: skip
        refined = result.mesh.with_attrs(["color"])
        summary, images = _summarize(capture, renderer, result, refined, gt)
        stats = dict(result.stats)
        stats["summary"] = summary
        _write_results(out, refined, stats, images, formats)
    return summary


def _result_paths(out: Path, formats: tuple[str, ...]) -> list[Path]:
    """The result files of a run, the marker last."""
    meshes = ["refined.ply", *(f"refined.{f}" for f in formats if f != "ply")]
    return [out / n for n in (*meshes, *RESULT_IMAGES, MARKER)]


def _remove_results(out: Path, formats: tuple[str, ...]) -> None:
    """Remove an earlier run's result files from ``out``, the marker first."""
    for p in reversed(_result_paths(out, formats)):
        p.unlink(missing_ok=True)


def _summarize(capture, renderer, result, refined: Mesh, gt: Mesh | None) -> tuple[dict, dict]:
    """The run's summary (metrics of the initial and refined mesh) and the report images."""
    test_ids = list(capture.test_ids) or list(capture.train_ids)[:3]
    bg = result.background
    m_init, r_init = render_metrics(renderer, capture, result.initial, test_ids, background=bg)
    m_ref, r_ref = render_metrics(renderer, capture, refined, test_ids, background=bg)
    summary = {
        "vertices_init": result.initial.V,
        "faces_init": result.initial.F,
        "vertices": refined.V,
        "faces": refined.F,
        "psnr_init": m_init["psnr"],
        "psnr_refined": m_ref["psnr"],
        "ssim_init": m_init["ssim"],
        "ssim_refined": m_ref["ssim"],
        "seconds": result.stats["seconds"]["total"],
        "seconds_split": result.stats["seconds"],
        "test_views": test_ids,
        "coverage": result.stats.get("coverage", {}),
    }
    if "psnr_masked" in m_init:
        summary.update(
            psnr_masked_init=m_init["psnr_masked"],
            psnr_masked_refined=m_ref["psnr_masked"],
            ssim_masked_init=m_init["ssim_masked"],
            ssim_masked_refined=m_ref["ssim_masked"],
        )
    if gt is not None:
        c0 = chamfer(result.initial, gt)
        c1 = chamfer(refined, gt)
        summary.update(
            cd_init=c0["mean"], cd_refined=c1["mean"], chamfer_init=c0, chamfer_refined=c1
        )
    show = test_ids[:3]
    images = {
        "photos": [bg.photo(capture.views[i]) for i in show],
        "initial": [r_init[i] for i in show],
        "refined": [r_ref[i] for i in show],
    }
    return summary, images


def _write_results(out: Path, refined: Mesh, stats: dict, images: dict, formats) -> None:
    """Write the result set, :data:`MARKER` last; on any failure remove what was written."""
    try:
        save_mesh(out / "refined.ply", refined)
        for f in formats:
            if f != "ply":
                save_mesh(out / f"refined.{f}", refined)
        before_after_png(
            out / "before_after.png", images["photos"], images["initial"], images["refined"]
        )
        loss_plot_png(out / "loss.png", stats)
        write_json_atomic(out / MARKER, stats)
    except BaseException:
        _remove_results(out, formats)
        raise


def demo_config(iterations: int | None = None) -> RefineConfig:
    """The settings of ``mitremesh demo`` (a few minutes on 2 CPU cores)."""
    cfg = config_mod.preset("synthetic")
    cfg.iterations = iterations or 300
    cfg.checkpoint_every = 50
    return cfg


def run_demo(
    out_dir: str | Path,
    scene: str = "band",
    views: int = 24,
    resolution: int = 192,
    iterations: int | None = None,
    progress: bool = True,
) -> dict:
    """Generate scene ``scene`` into ``out_dir/scene`` (reused when present), refine its
    coarse mesh into ``out_dir/refine`` and return the summary (Chamfer, PSNR, time)."""
    from .io.meshes import load_mesh
    from .scenegen import SceneConfig, make_scene

    out = Path(out_dir)
    scene_dir = out / "scene"
    meta_path = scene_dir / "scene.json"
    if meta_path.is_file():
        meta = json.loads(meta_path.read_text())
        log.info("reusing generated scene %s", scene_dir)
    else:
        log.info("generating scene %r into %s", scene, scene_dir)
        meta = make_scene(scene, scene_dir, SceneConfig(views=views, resolution=resolution))
    capture = load_capture(scene_dir)
    init = load_mesh(scene_dir / meta["init_mesh"])
    gt = load_mesh(scene_dir / meta["gt_mesh"])
    summary = refine_to_folder(
        capture, init, out / "refine", demo_config(iterations), gt=gt, progress=progress
    )
    keys = (
        "vertices_init",
        "vertices",
        "cd_init",
        "cd_refined",
        "psnr_masked_init",
        "psnr_masked_refined",
        "psnr_init",
        "psnr_refined",
        "seconds",
    )
    return {k: summary[k] for k in keys if k in summary}
