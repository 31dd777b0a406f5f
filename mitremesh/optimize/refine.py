"""The refinement loop (DESIGN §2): render → loss → gradients → adaptive step → remesh.

:func:`refine` is the public entry point. Everything random is derived from
``(cfg.seed, step)``, so a run resumed from a checkpoint continues exactly where it stopped.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .. import backend
from ..config import RefineConfig
from ..geometry import adjacency, bbox_diagonal, edge_table, mean_edge_length, vertex_normals
from ..io.background import Background, composite
from ..io.capture import downscale_view
from ..io.images import resize_image
from ..mesh import Mesh
from ..remesh import remesh
from ..render.renderer import MeshRenderer
from .checkpoint import check_resume, load_checkpoint, run_identity, save_checkpoint
from .guard import RunawayGuard
from .interrupt import DeferInterrupt
from .limits import active_edge_limits, pixel_footprint, vertex_budget
from .losses import masked_l1, rgb_loss
from .optimizer import POSITION_EMA, AdaptiveOptimizer, init_state, ramp
from .regularizers import Regularizer
from .report import capture_background
from .smoothing import HarmonicExtension, LaplacianSmoother
from .trust import trust_maps, trust_penalty
from .views import (
    density_maps,
    estimate_colors,
    initial_silhouette_error,
    mesh_visibility,
    pseudo_gt_trust,
    render_pseudo_gt,
    seen_counts,
    vertex_texture_density,
    view_coverage,
)

log = logging.getLogger(__name__)

CHECKPOINT = "checkpoint.npz"
#: per-vertex column: training views that saw the vertex on the initial mesh (carried by
#: remeshing with the mean rule); colours of vertices at 0 get no updates.
VIEWS_SEEN = "views_seen"
#: per-vertex column: the normals the step smoother's weights were built from (for resume).
SMOOTH_NORMALS = "smooth_normals"


@dataclass
class RefineResult:
    """Result of :func:`refine`.

    Attributes:
        mesh: the refined mesh (positions, faces, ``color`` and the optimizer columns).
        initial: the initial mesh as used (with estimated colours if it had none).
        stats: per-step losses, vertex counts, remesh reports and timings (JSON-ready).
        background: what the renders were composited onto (evaluate with the same).
    """

    mesh: Mesh
    initial: Mesh
    stats: dict = field(default_factory=dict)
    background: Background | None = None


class _Timer:
    """Seconds per phase; ``seconds["elapsed"]`` is the wall time of all segments of a run
    (a resumed run continues the sums it finds in its checkpoint)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self._t0 = time.perf_counter()
        self._base = 0.0

    def total(self) -> float:
        """Wall time of this segment plus that of the segments before it."""
        return self._base + time.perf_counter() - self._t0

    def restore(self, seconds: dict[str, float]) -> None:
        """Continue the sums of an earlier segment (``seconds`` as saved by a checkpoint)."""
        seconds = dict(seconds)
        self._base = float(seconds.pop("elapsed", 0.0))
        self.seconds.update(seconds)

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
        mesh.set_attr("color", estimate_colors(renderer, capture, train_ids, mesh))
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


#: Smallest image side (pixels) of the coarse phase's images; below it the phase is skipped.
MIN_COARSE_PX = 32


@dataclass
class _Level:
    """One image resolution of a run: its renderer and the per-view targets at that size.

    ``images``, ``masks``, ``rgb_masks``, ``pseudo`` and ``backgrounds`` map a training
    view to its photo over the background, mask (None without), photometric-loss mask,
    pseudo-GT maps (absent without ``w_geo``) and per-pixel background (None when constant);
    ``trust`` the trust-region weights of a view without a mask (:mod:`.trust`; else None).
    """

    renderer: MeshRenderer
    images: dict
    masks: dict
    rgb_masks: dict
    pseudo: dict
    backgrounds: dict
    nonfinite_start: tuple[int, int] = (0, 0)  # renderer's dropped-row counts at the start
    trust: dict = field(default_factory=dict)


@dataclass
class _Run:
    """The state one refinement run carries from step to step.

    ``state`` is the mesh being optimized (positions, faces, colours, optimizer columns);
    ``done`` counts the steps whose update is in ``state``. A checkpoint is ``state``,
    ``done``, ``stats``, ``call_index``, the timer and ``bvh_anchor``, so a resumed run is
    exact.
    """

    cfg: RefineConfig
    capture: object
    renderer: MeshRenderer
    train_ids: list[int]
    initial: Mesh
    diag: float
    lo_lim: float
    hi_lim: float
    dmaps: dict
    background: Background
    timer: _Timer
    ckpt_path: Path | None
    state: Mesh | None = None
    opt: AdaptiveOptimizer | None = None
    reg: Regularizer | None = None
    smoother: LaplacianSmoother | None = None
    extension: HarmonicExtension | None = None
    topology: object = None  # geometry.EdgeTable of state.faces (rebuilt with them)
    w_geo: tuple = (0.0, 0.0)  # pseudo-GT depth and normal weights: w_geo times the trust
    pseudo_gt: dict = field(default_factory=dict)  # its silhouette error and trust (stats)
    stats: dict = field(default_factory=dict)
    done: int = 0
    call_index: int = 0
    channels: list[str] = field(default_factory=list)
    levels: list[_Level] = field(default_factory=list)  # the coarse phase's (if any), full
    coarse_steps: int = 0  # steps rendered at the coarse level (the first ones)
    seen: np.ndarray | None = None  # (V,) training views that see each initial vertex
    coverage: dict = field(default_factory=dict)  # photo_colors.coverage of ``seen``
    edge_limits: dict = field(default_factory=dict)  # active_edge_limits(), for stats.json
    budget: dict = field(default_factory=dict)  # limits.vertex_budget(), for stats.json
    remesh_cfg: object = None  # cfg.remesh with max_vertices = the budget's cap
    identity: dict = field(default_factory=dict)  # checkpoint.run_identity of the inputs
    guard: RunawayGuard | None = None
    last_checkpoint: int | None = None  # step of the checkpoint on disk
    #: MeshScene.bvh_anchor of the next step's renderer after the last whole step: where
    #: its BVH was built, when the next step may keep it (a resume rebuilds it there)
    bvh_anchor: np.ndarray | None = None

    @property
    def use_density(self) -> bool:
        return bool(self.dmaps)

    def level(self, step: int) -> _Level:
        """The level step ``step`` (0-based) renders at."""
        return self.levels[0] if step < self.coarse_steps else self.levels[-1]


def _refine(
    capture,
    mesh: Mesh,
    cfg: RefineConfig,
    out_dir: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
    renderer: MeshRenderer | None = None,
) -> RefineResult:
    identity = run_identity(capture, mesh, cfg)
    if resume and out_dir is not None:  # other inputs are refused before the set-up's work
        check_resume(Path(out_dir) / CHECKPOINT, identity)
    run = _setup(capture, mesh, cfg, out_dir, renderer)
    run.identity = identity
    _start(run, resume)
    _loop(run, progress)
    return _finish(run)


def _setup(capture, mesh: Mesh, cfg: RefineConfig, out_dir, renderer) -> _Run:
    """Renderer, initial mesh with colours, edge limits, pseudo-GT and density maps."""
    timer = _Timer()
    train_ids = [int(i) for i in capture.train_ids]
    if not train_ids:
        raise ValueError("capture has no training views")
    cams = [v.camera for v in capture.views]
    renderer = renderer or MeshRenderer(cams, cfg.render)
    with timer("setup"):
        initial = prepare_initial(capture, mesh, renderer, train_ids)
        seen, cover = view_coverage(renderer, capture, train_ids, initial)
        background = capture_background(
            capture, cfg.background, renderer, initial, train_ids, cfg.render.spp
        )
        diag = bbox_diagonal(initial.positions)
        limits = active_edge_limits(cfg, initial, [cams[i] for i in train_ids], diag)
        _lagging_bvh(renderer, cfg, pixel_footprint(initial, [cams[i] for i in train_ids]))
        budget = vertex_budget(cfg, initial, [cams[i] for i in train_ids])
        lo_lim, hi_lim = limits["lo"], limits["hi"]
        use_geo = cfg.loss.w_geo > 0
        pseudo = render_pseudo_gt(renderer, initial, train_ids, cfg.render.spp) if use_geo else {}
        masks = {i: capture.views[i].mask for i in train_ids}
        sil_px = initial_silhouette_error(pseudo, masks)
        use_density = cfg.remesh.use_density and cfg.remesh_every > 0 and cfg.optimize_positions
        dmaps = density_maps(capture, train_ids) if use_density else {}
    ckpt_path = Path(out_dir) / CHECKPOINT if out_dir is not None else None
    fields = (cfg, capture, renderer, train_ids, initial, diag, lo_lim, hi_lim, dmaps)
    run = _Run(*fields, background=background, timer=timer, ckpt_path=ckpt_path, edge_limits=limits)
    run.budget = budget
    masked = all(m is not None for m in masks.values())
    run.guard = RunawayGuard.for_run(initial.positions, budget["surface_px"], cfg, masked)
    run.remesh_cfg = dataclasses.replace(cfg.remesh, max_vertices=budget["cap"])
    run.channels = ["rgb", "alpha"] + (["depth", "normal"] if use_geo else [])
    full = _Level(
        renderer,
        {i: background.photo(capture.views[i]) for i in train_ids},
        masks,
        {i: erode(m, cfg.loss.rgb_mask_erode) for i, m in masks.items()},
        pseudo,
        {i: background.image(i) for i in train_ids},
        tuple(renderer.scene.nonfinite_rows),
        trust_maps(renderer, initial, masks, cfg.loss.trust_px, cfg.render.spp, pseudo),
    )
    coarse = None
    if cfg.coarse_until > 0 and _needs_coarse_phase(cfg, sil_px):
        with timer("setup"):
            coarse = _coarse_level(run, full)
    run.levels = [full] if coarse is None else [coarse, full]
    run.coarse_steps = 0 if coarse is None else int(round(cfg.coarse_until * cfg.iterations))
    run.w_geo = tuple(cfg.loss.w_geo * pseudo_gt_trust(sil_px, h) for h in cfg.loss.geo_trust_px)
    run.pseudo_gt = {
        "silhouette_error_px": sil_px,
        "w_depth": run.w_geo[0],
        "w_normal": run.w_geo[1],
        "fade_steps": (
            [int(x * cfg.iterations) for x in cfg.loss.geo_fade]
            if cfg.loss.geo_fade[0] < 1
            else None
        ),
    }
    if use_geo:
        log.info(
            "pseudo-GT weights: depth %.3g, normal %.3g (w_geo %.3g; initial silhouette "
            "error %s px)",
            *run.w_geo,
            cfg.loss.w_geo,
            "n/a" if sil_px is None else f"{sil_px:.2f}",
        )
    run.seen, run.coverage = seen, cover
    return run


def _needs_coarse_phase(cfg: RefineConfig, sil_px: float | None) -> bool:
    """Whether the initial mesh is off by ``cfg.coarse_min_error_px`` (its median silhouette
    error, None without masks); logs the decision."""
    need = cfg.coarse_min_error_px <= 0 or (
        sil_px is not None and sil_px >= cfg.coarse_min_error_px
    )
    if not need:
        error = "unknown (no masks)" if sil_px is None else f"{sil_px:.2f} px"
        log.info(
            "coarse phase skipped: the initial silhouette error %s is under "
            "coarse_min_error_px = %g",
            error,
            cfg.coarse_min_error_px,
        )
    return need


def _lagging_bvh(renderer: MeshRenderer, cfg: RefineConfig, footprint: float) -> None:
    """Let ``renderer`` keep its BVH while the vertices stay within
    ``cfg.render.bvh_slack_pixels`` pixels (of size ``footprint``) of its build."""
    renderer.scene.bvh_slack = cfg.render.bvh_slack_pixels * footprint
    renderer.scene.bvh_min_faces = cfg.render.bvh_slack_min_faces


def _coarse_level(run: _Run, full: _Level) -> _Level | None:
    """The level of the coarse phase: photos, masks and cameras divided in size by
    ``cfg.coarse_downscale`` (area averaging, as ``--downscale`` loads them), pseudo-GT
    maps rendered at that size. None (logged) when the images would get smaller than
    :data:`MIN_COARSE_PX`."""
    cfg, capture, f = run.cfg, run.capture, float(run.cfg.coarse_downscale)
    ids = run.train_ids
    small = {i: downscale_view(capture.views[i], f) for i in ids}  # held-out views: camera only
    smallest = min(min(v.camera.width, v.camera.height) for v in small.values())
    if smallest < MIN_COARSE_PX:
        log.info(
            "coarse phase skipped: its images would be %d px (< %d) at downscale %g",
            smallest,
            MIN_COARSE_PX,
            f,
        )
        return None
    cams = [
        small[i].camera if i in small else v.camera.scaled(1.0 / f)
        for i, v in enumerate(capture.views)
    ]
    renderer = MeshRenderer(cams, cfg.render)
    renderer.set_background(run.background.render_color)
    _lagging_bvh(renderer, cfg, pixel_footprint(run.initial, [cams[i] for i in ids]))
    masks = {i: small[i].mask for i in ids}

    def smaller(img, i):
        return None if img is None else resize_image(img, cams[i].width, cams[i].height)

    pseudo = render_pseudo_gt(renderer, run.initial, ids, cfg.render.spp) if full.pseudo else {}
    level = _Level(
        renderer,
        {i: run.background.photo(small[i]) for i in ids},
        masks,
        {i: erode(m, cfg.loss.rgb_mask_erode) for i, m in masks.items()},
        pseudo,
        {i: smaller(full.backgrounds[i], i) for i in ids},
        tuple(renderer.scene.nonfinite_rows),
        trust_maps(renderer, run.initial, masks, cfg.loss.trust_px / f, cfg.render.spp, pseudo),
    )
    log.info(
        "coarse phase: the first %.0f%% of the steps at 1/%g of the image size (%d px side)",
        100 * cfg.coarse_until,
        f,
        smallest,
    )
    return level


def _start(run: _Run, resume: bool) -> None:
    """The run state at its first step: from the checkpoint, or fresh from the initial mesh."""
    cfg = run.cfg
    if resume:
        if run.ckpt_path is None:
            raise ValueError("resume needs out_dir")
        run.state, run.done, extra = load_checkpoint(run.ckpt_path)
        run.stats = extra["stats"]
        run.call_index = int(extra["call_index"])
        run.timer.restore(extra.get("seconds", {}))
        run.budget["hit_step"] = run.stats.get("vertex_budget", {}).get("hit_step")
        run.last_checkpoint = run.done
        run.bvh_anchor = extra["arrays"].get("bvh_anchor")
        log.info("resuming from %s at step %d", run.ckpt_path, run.done)
    else:
        run.state = run.initial.copy()
        run.state.set_attr(VIEWS_SEEN, run.seen[:, None].astype(np.float64))
        ref = (
            cfg.init_edge * run.diag
            if cfg.init_edge > 0
            else mean_edge_length(run.state.positions, run.state.faces)
        )
        init_state(run.state, float(np.clip(ref, run.lo_lim, run.hi_lim)))
        run.stats = {"steps": [], "remesh": [], "vertices": [[0, run.state.V]]}
        if run.use_density:  # before step 1: set-up, like the pseudo-GT renders
            _update_density(run, phase="setup")
    run.stats["vertex_budget"] = run.budget  # in every checkpoint (hit_step survives resume)
    run.opt = AdaptiveOptimizer(
        cfg.optim, step=run.done, total_steps=cfg.iterations, length_unit=run.diag
    )
    _topology_changed(run, resumed=resume)
    if run.bvh_anchor is not None:  # the BVH the interrupted run's next step had
        state = run.state
        renderer = run.level(run.done).renderer
        renderer.set_mesh(run.bvh_anchor, state.faces, state.attrs["color"], table=run.topology)


def _topology_changed(run: _Run, resumed: bool = False) -> None:
    """Rebuild what depends on the faces: regularizer matrices and the step smoother.

    The smoother's edge weights come from the vertex normals at the topology change; they
    are kept as the state column ``SMOOTH_NORMALS`` so that a resumed run (``resumed``)
    rebuilds exactly the smoother the interrupted one was using.
    """
    state, lam = run.state, _smooth_lambda(run)
    run.topology = edge_table(state.faces, state.V)  # one table serves every operator
    adj = adjacency(state.V, state.faces, run.topology.edges)
    run.reg = Regularizer(state.V, state.faces, run.topology, adj=adj)
    run.smoother = None
    if lam > 0:
        if not (resumed and SMOOTH_NORMALS in state.attrs):
            state.set_attr(SMOOTH_NORMALS, vertex_normals(state.positions, state.faces))
        normals = state.attrs[SMOOTH_NORMALS]
        run.smoother = LaplacianSmoother(state.V, state.faces, lam, normals=normals, adj=adj)
    run.extension = None
    seen = state.attrs.get(VIEWS_SEEN)
    if run.cfg.optim.extend_unseen and seen is not None:
        run.extension = HarmonicExtension(state.V, state.faces, seen[:, 0] <= 0, adj=adj)


def _smooth_lambda(run: _Run) -> float:
    """λ of the step smoother for the step about to run: ``optim.smooth_lambda`` at full
    size, times ``coarse_downscale ** optim.smooth_coarse_power`` in the coarse phase."""
    lam = run.cfg.optim.smooth_lambda
    if run.done < run.coarse_steps:
        lam *= float(run.cfg.coarse_downscale) ** run.cfg.optim.smooth_coarse_power
    return lam


def _update_density(run: _Run, visible: dict | None = None, phase: str = "density") -> None:
    """Redo the TELC density column on the current mesh (``visible``: each training view's
    occlusion test of it, the renderer holding it; tested here when None), timed as
    ``phase``."""
    state = run.state
    with run.timer(phase):
        if visible is None:
            visible = mesh_visibility(run.renderer, state, run.train_ids)
        normals = (
            vertex_normals(state.positions, state.faces) if run.cfg.remesh.density_cos else None
        )
        f = vertex_texture_density(
            run.renderer, run.capture, run.dmaps, state.positions, normals, visible
        )
        state.set_attr("density", f)


def _loop(run: _Run, progress: bool) -> None:
    """Steps from ``run.done`` to ``cfg.iterations``; Ctrl-C leaves an exact checkpoint.

    SIGINT is held (:class:`DeferInterrupt`): a Ctrl-C while the gradients are computed
    stops before the commit (the checkpoint holds the previous step), one during the commit
    stops after it, so the state on disk always belongs to a whole step.
    """
    cfg = run.cfg
    bar = tqdm(
        range(run.done, cfg.iterations),
        initial=run.done,
        total=cfg.iterations,
        disable=not progress,
        desc="refine",
        unit="step",
    )
    hold = DeferInterrupt()
    try:
        for step in bar:
            with hold:
                d_pos, d_col, terms = _gradients(run, step)
                hold.check()  # Ctrl-C while rendering: stop before anything changes
                with hold.critical():
                    _commit(run, d_pos, d_col, terms)
                    _remesh_phase(run)
                    if run.smoother is not None and run.smoother.lam != _smooth_lambda(run):
                        _topology_changed(run)  # the coarse phase ended between remeshes
                    run.guard.check(run.state.positions, run.done, _kept(run))
                    scene = run.level(run.done).renderer.scene
                    run.bvh_anchor = scene.bvh_anchor(run.state.faces)
                    if cfg.checkpoint_every > 0 and run.done % cfg.checkpoint_every == 0:
                        _checkpoint(run)
            bar.set_postfix(loss=f"{terms['total']:.4f}", V=run.state.V)
    except KeyboardInterrupt:
        if hold.dirty:
            log.warning("interrupted inside step %d; the last checkpoint is kept", run.done + 1)
        else:
            _checkpoint(run)
            log.warning("interrupted after step %d; checkpoint in %s", run.done, run.ckpt_path)
        raise
    finally:
        bar.close()


def _geo_weights(run: _Run, step: int) -> tuple[float, float]:
    """The pseudo-GT (depth, normal) weights of 0-based ``step``: ``run.w_geo`` until the
    share ``loss.geo_fade[0]`` of the steps, falling linearly to 0 at ``geo_fade[1]``,
    0 after it (``geo_fade[0]`` = 1: full weight throughout)."""
    a, b = (float(x) * run.cfg.iterations for x in run.cfg.loss.geo_fade)
    f = 1.0 - ramp(step + 1, a, b)
    return (run.w_geo[0] * f, run.w_geo[1] * f)


def _gradients(run: _Run, step: int) -> tuple[np.ndarray, np.ndarray, dict]:
    """Render the step's views and return (dL/dpositions, dL/dcolours, loss terms)."""
    cfg, timer, state = run.cfg, run.timer, run.state
    level = run.level(step)
    renderer = level.renderer
    rng = np.random.default_rng([cfg.seed, step])
    views = rng.choice(
        run.train_ids, size=min(cfg.views_per_step, len(run.train_ids)), replace=False
    )
    with timer("scene_update"):
        renderer.set_mesh(state.positions, state.faces, state.attrs["color"], table=run.topology)
    terms: dict[str, float] = defaultdict(float)
    for j, v in enumerate(int(v) for v in views):
        seed = int(step * 64 + j)
        with timer("render"):
            out = renderer.render(v, channels=run.channels, seed=seed)
        with timer("loss"):
            grads = _image_losses(
                out,
                level.images[v],
                level.masks[v],
                level.rgb_masks[v],
                level.pseudo.get(v),
                cfg,
                run.diag,
                terms,
                len(views),
                level.backgrounds[v],
                w_geo=_geo_weights(run, step),
                trust=level.trust.get(v),
            )
        with timer("backward"):
            renderer.backward(v, grads, seed=seed)
    with timer("backward"):
        before = sum(renderer.scene.nonfinite_rows)
        d_pos, d_col = renderer.gradients()
        if sum(renderer.scene.nonfinite_rows) > before and before == sum(level.nonfinite_start):
            log.warning(
                "step %d: the renderer's gradient has non-finite rows (degenerate faces?); "
                "they are dropped and counted in stats.json (nonfinite_gradient_rows)",
                step + 1,
            )
    return d_pos, d_col, terms


def _commit(run: _Run, d_pos: np.ndarray, d_col: np.ndarray, terms: dict) -> None:
    """Regularizer, optimizer steps and per-step statistics (mutates the run state)."""
    cfg, state = run.cfg, run.state
    run.opt.advance()
    with run.timer("optimizer"):
        if cfg.loss.w_reg > 0 and cfg.optimize_positions:
            r_val, r_grad, _ = run.reg(state.positions, None, cfg.loss.w_normal_consistency)
            terms["reg"] = cfg.loss.w_reg * r_val
            d_pos = d_pos + cfg.loss.w_reg * r_grad
        if cfg.optimize_positions:
            lap = run.reg.lap if cfg.optim.w_lap > 0 else None
            run.opt.step_positions(state, d_pos, lap, run.smoother, run.extension)
            run.opt.average_positions(state)
        if cfg.optimize_colors:
            seen = state.attrs.get(VIEWS_SEEN)  # absent in checkpoints of older versions
            if seen is not None:
                d_col = np.where(seen > 0, d_col, 0.0)  # unseen: keep the initial colour
            run.opt.step_colors(state, d_col)
    terms["total"] = sum(v for k, v in terms.items() if k != "total")
    run.done += 1
    run.stats["steps"].append({"step": run.done, **{k: float(v) for k, v in terms.items()}})


def _remesh_phase(run: _Run) -> None:
    """Every ``remesh_every`` steps (not after the last): update ref_len, remesh, density."""
    cfg, done = run.cfg, run.done
    if not (cfg.remesh_every > 0 and cfg.optimize_positions):
        return
    if done % cfg.remesh_every != 0 or done >= cfg.iterations:
        return
    if not cfg.remesh_in_decay and run.opt.decay() < 1:
        return
    with run.timer("remesh"):
        run.opt.update_ref_len(run.state, run.lo_lim, run.hi_lim)
        run.state, report = remesh(
            run.state,
            run.remesh_cfg,
            call_index=run.call_index,
            min_length=run.edge_limits["telc_min"],
            table=run.topology,
        )
        run.call_index += 1
    _note_budget(run, report)
    k, every = run.call_index, cfg.visibility_every
    seen_due = cfg.optim.extend_unseen and every > 0 and k % every == 0
    density_due = run.use_density and cfg.density_every > 0 and k % cfg.density_every == 0
    visible = None
    if seen_due or density_due:  # one occlusion pass serves both
        with run.timer("visibility"):
            visible = mesh_visibility(run.renderer, run.state, run.train_ids)
    if seen_due:
        _update_seen(run, visible)
    with run.timer("remesh"):
        _topology_changed(run)
    run.stats["remesh"].append({"step": done, **report.counts()})
    run.stats["vertices"].append([done, run.state.V])
    if density_due:
        _update_density(run, visible)


def _note_budget(run: _Run, report) -> None:
    """Log, once, the first remesh call whose splits the vertex cap held back."""
    cap, budget = run.budget.get("cap", 0), run.budget
    if not cap or budget.get("hit_step") is not None or report.vertices_after < cap:
        return
    budget["hit_step"] = run.done
    log.info(
        "step %d: the mesh reached its vertex cap of %d (%s); edges longer than their "
        "target stay unsplit from now on (raise vertex_budget or remesh.max_vertices for a "
        "finer mesh, at about proportional cost per step)",
        run.done,
        cap,
        budget["source"],
    )


def _update_seen(run: _Run, visible: dict) -> None:
    """Redo ``VIEWS_SEEN`` on the current mesh (surface that came into view moves freely);
    ``visible`` as :func:`_update_density`'s."""
    state = run.state
    with run.timer("visibility"):
        seen = seen_counts(run.renderer, run.capture, run.train_ids, state, visible)
    state.set_attr(VIEWS_SEEN, seen[:, None].astype(np.float64))


def _kept(run: _Run) -> str:
    """What a stopped run leaves on disk (for :class:`RunawayGuard`'s message)."""
    if run.ckpt_path is None:
        return "no checkpoint is written (no output folder)"
    if run.last_checkpoint is None:
        return f"no checkpoint was written before (checkpoint_every {run.cfg.checkpoint_every})"
    return f"the checkpoint of step {run.last_checkpoint} is kept in {run.ckpt_path}"


def _checkpoint(run: _Run) -> None:
    if run.ckpt_path is None:
        return
    run.last_checkpoint = run.done
    with run.timer("checkpoint"):
        extra = {
            "stats": run.stats,
            "call_index": run.call_index,
            "seconds": {**run.timer.seconds, "elapsed": run.timer.total()},
            "identity": run.identity,
        }
        arrays = {} if run.bvh_anchor is None else {"bvh_anchor": run.bvh_anchor}
        save_checkpoint(run.ckpt_path, run.state, run.done, extra, arrays)


def _finish(run: _Run) -> RefineResult:
    """Statistics of the whole run (all resumed segments) and the final checkpoint."""
    state, stats = run.state, run.stats
    if POSITION_EMA in state.attrs:  # the result is the average of the final phase
        state.positions = state.attrs.pop(POSITION_EMA).copy()
    stats["vertices"].append([run.cfg.iterations, state.V])
    stats["seconds"] = dict(run.timer.seconds)
    stats["seconds"]["total"] = run.timer.total()
    stats["final_vertices"] = state.V
    stats["final_faces"] = state.F
    stats["coverage"] = run.coverage
    stats["edge_limits_active"] = run.edge_limits
    stats["vertex_budget"] = run.budget
    dropped = [
        sum(lv.renderer.scene.nonfinite_rows[k] - lv.nonfinite_start[k] for lv in run.levels)
        for k in (0, 1)
    ]
    counts = {
        "renderer_positions": dropped[0],
        "renderer_colors": dropped[1],
        "optimizer_positions": run.opt.dropped["positions"],
        "optimizer_colors": run.opt.dropped["colors"],
    }
    prev = stats.get("nonfinite_gradient_rows", {})  # earlier segments of a resumed run
    stats["nonfinite_gradient_rows"] = {k: v + int(prev.get(k, 0)) for k, v in counts.items()}
    stats["background"] = run.background.summary()
    stats["bvh"] = {  # this segment's (a resumed run counts from its resume)
        "builds": sum(lv.renderer.scene.bvh_builds for lv in run.levels),
        "kept": sum(lv.renderer.scene.bvh_kept for lv in run.levels),
        "slack_pixels": run.cfg.render.bvh_slack_pixels,
    }
    stats["pseudo_gt"] = run.pseudo_gt
    stats["coarse_phase"] = {
        "downscale": float(run.cfg.coarse_downscale) if run.coarse_steps else None,
        "steps": run.coarse_steps,
    }
    _checkpoint(run)
    return RefineResult(mesh=state, initial=run.initial, stats=stats, background=run.background)


def erode(mask, pixels: int):
    """``mask`` (H, W) bool eroded by ``pixels`` (None stays None)."""
    if mask is None or pixels <= 0:
        return mask
    import cv2

    k = np.ones((2 * pixels + 1, 2 * pixels + 1), np.uint8)
    return cv2.erode(mask.astype(np.uint8), k).astype(bool)


def _image_losses(
    out,
    image,
    mask,
    rgb_mask,
    pgt,
    cfg: RefineConfig,
    diag,
    terms,
    nviews,
    bg_image=None,
    w_geo: tuple[float, float] | None = None,
    trust=None,
):
    """Losses of one rendered view; returns the image-space gradients by channel.

    ``w_geo`` holds the weights of the pseudo-GT depth and normal terms (default
    ``cfg.loss.w_geo`` both; the run passes it times
    :func:`mitremesh.optimize.views.pseudo_gt_trust`).

    ``bg_image`` (H, W, 3) is a per-pixel background: the render (made over black) is
    composited onto it here, and the gradient reaches alpha as -Σ_c dL/drgb_c·B_c.
    Without a mask the photometric loss covers the rendered coverage (alpha > 0.5)
    eroded by ``loss.rgb_mask_erode`` inside the trust region ``trust`` (H, W) (weights of
    :func:`.trust.trust_weights`), and the coverage beyond it is penalised instead of the
    silhouette term.
    """
    lc = cfg.loss
    grads = {}
    w = 1.0 / nviews
    if lc.w_rgb > 0:
        rgb = out["rgb"] if bg_image is None else composite(out["rgb"], out["alpha"], bg_image)
        if mask is None:
            rgb_mask = erode(out["alpha"] > 0.5, lc.rgb_mask_erode)
            if trust is not None:
                rgb_mask = rgb_mask & (trust <= 0)
        val, g = rgb_loss(rgb, image, rgb_mask, lc.ssim_weight)
        terms["rgb"] += w * lc.w_rgb * val
        grads["rgb"] = (w * lc.w_rgb) * g
        if bg_image is not None:
            grads["alpha"] = -(grads["rgb"] * bg_image).sum(axis=2)
    if mask is not None and lc.w_mask > 0:
        target = mask.astype(np.float32)
        val, g = masked_l1(out["alpha"], target, np.ones_like(target, dtype=bool))
        terms["mask"] += w * lc.w_mask * val
        grads["alpha"] = grads.get("alpha", 0.0) + (w * lc.w_mask) * g
    if mask is None and trust is not None and lc.w_mask > 0:
        val, g = trust_penalty(out["alpha"], trust)
        terms["trust"] += w * lc.w_mask * val
        grads["alpha"] = grads.get("alpha", 0.0) + (w * lc.w_mask) * g
    w_depth, w_normal = (lc.w_geo, lc.w_geo) if w_geo is None else w_geo
    if pgt is not None and lc.w_geo > 0:
        valid = (pgt["alpha"] > 0.5) & (out["alpha"] > 0.5)
        vd, gd = masked_l1(out["depth"] / diag, pgt["depth"] / diag, valid)
        vn, gn = masked_l1(out["normal"], pgt["normal"], valid)
        terms["geo"] += w * (w_depth * vd + w_normal * vn)
        grads["depth"] = (w * w_depth / diag) * gd
        grads["normal"] = (w * w_normal) * gn
    return grads
