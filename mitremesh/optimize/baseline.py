"""Mitsuba's own fixed-topology recipe, as a baseline (``mitremesh refine --method largesteps``).

This follows Mitsuba's shape-optimization tutorial: the ``direct_projective`` integrator,
vertex positions parametrized by ``mi.ad.LargeSteps`` (Nicolet et al. 2021, needs
``cholespy``), a uniform Adam, an L1 image loss. To render the same unlit vertex colours as
our integrator, the mesh carries an ``area`` emitter whose radiance is the ``vertex_color``
mesh attribute (and a black BSDF), so the first hit returns exactly the vertex colour.

Fairness: ``mi.render(..., spp=N)`` with N > 0 overrides the integrator's sppc and sppp (an
explicit sppi = 0 stays 0 in Mitsuba 3.9.1), so every render here passes ``spp=0``
(:data:`RENDER_SPP`) and the integrator runs with exactly its own counts. With several
views per step the per-view gradients are accumulated on detached leaves and pushed through
the LargeSteps solve once (pushing each view back separately only reaches the latent
variables with the first view, DESIGN §4).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from .. import backend
from ..backend import keys
from ..config import LargeStepsConfig
from ..extras import require_extra
from ..geometry import bbox_diagonal
from ..io.background import Background
from ..mesh import Mesh
from ..render.renderer import MeshRenderer
from ..render.sensors import sensor_dict
from .refine import RefineResult, prepare_initial

log = logging.getLogger(__name__)

SHAPE_ID = "mesh"
#: The ``spp`` every ``mi.render`` call of the baseline passes: 0 keeps the integrator's own
#: sppc/sppp/sppi (any N > 0 would replace sppc and sppp by N).
RENDER_SPP = 0
#: The recipe's scene has no emitter but the mesh: it renders onto black, and RGBA photos
#: are composited onto black to match.
BLACK = Background("constant", (0.0, 0.0, 0.0), "largesteps: Mitsuba's recipe renders on black")

__all__ = ["LargeStepsConfig", "RENDER_SPP", "integrator_dict", "refine_largesteps"]


def integrator_dict(cfg: LargeStepsConfig) -> dict:
    """The ``mi.load_dict`` description of the baseline's integrator (sppi = 0 always)."""
    return {
        "type": "direct_projective",
        "sppc": int(cfg.spp),
        "sppp": int(cfg.spp_silhouette),
        "sppi": 0,
    }


@dataclass
class _State:
    """What one baseline run carries between steps (Dr.Jit objects and numpy references)."""

    scene: object
    params: object
    ls: object
    opt: object
    opt_c: object
    sensors: list
    refs: dict
    kp: str
    kc: str
    losses: list = field(default_factory=list)


def refine_largesteps(
    capture,
    mesh: Mesh,
    cfg: LargeStepsConfig | None = None,
    renderer: MeshRenderer | None = None,
    progress: bool = False,
) -> RefineResult:
    """Optimize positions (LargeSteps) and colours of ``mesh`` against ``capture``.

    Args:
        capture: a :class:`mitremesh.io.capture.Capture`.
        mesh: the initial mesh (V, 3)/(F, 3); colours are estimated from the photos when
            absent (with ``renderer``, or a default :class:`MeshRenderer`).
        cfg: settings; stops after ``cfg.iterations`` steps or ``cfg.seconds`` (set-up
            included), whichever comes first.
        renderer: a renderer over the capture's cameras, only used to estimate colours.
        progress: show a tqdm progress bar.

    Returns:
        A :class:`RefineResult` (same topology as ``mesh``) whose stats hold the per-step
        loss, ``seconds`` (``total``, ``setup``, ``steps``), ``integrator`` and
        ``render_spp``.
    """
    cfg = cfg or LargeStepsConfig()
    require_extra("cholespy", "--method largesteps (mi.ad.LargeSteps)")
    t0 = time.perf_counter()
    train = [int(i) for i in capture.train_ids]
    if not train:
        raise ValueError("capture has no training views")
    if "color" not in mesh.attrs and renderer is None:
        renderer = MeshRenderer([v.camera for v in capture.views])
    initial = prepare_initial(capture, mesh, renderer, train)
    st = _build(capture, initial, cfg, train)
    t_setup = time.perf_counter() - t0
    rng = np.random.default_rng(cfg.seed)
    step = 0
    bar = tqdm(total=cfg.iterations, disable=not progress, desc="largesteps", unit="step")
    while step < cfg.iterations and not (
        cfg.seconds > 0 and time.perf_counter() - t0 >= cfg.seconds
    ):
        views = rng.choice(train, size=min(cfg.views_per_step, len(train)), replace=False)
        st.losses.append(_step(st, [int(v) for v in views], step, cfg))
        step += 1
        bar.update(1)
    bar.close()
    out = _result_mesh(st, initial)
    total = time.perf_counter() - t0
    stats = {
        "method": "largesteps",
        "steps": [{"step": k + 1, "total": v} for k, v in enumerate(st.losses)],
        "vertices": [[0, initial.V], [step, out.V]],
        "seconds": {"setup": t_setup, "steps": total - t_setup, "total": total},
        "iterations_done": step,
        "integrator": integrator_dict(cfg),
        "render_spp": RENDER_SPP,
        "final_vertices": out.V,
        "final_faces": out.F,
    }
    log.info("largesteps: %d steps in %.1f s", step, total)
    return RefineResult(mesh=out, initial=initial, stats=stats, background=BLACK)


def _build(capture, initial: Mesh, cfg: LargeStepsConfig, train: list[int]) -> _State:
    """Scene, LargeSteps factorization, optimizers, sensors and reference images."""
    mi = backend.ensure()
    scene = mi.load_dict(
        {"type": "scene", "integrator": integrator_dict(cfg), SHAPE_ID: _shape(mi, initial)}
    )
    params = mi.traverse(scene)
    kp = keys.shape_key(SHAPE_ID, keys.VERTEX_POSITIONS)
    kc = keys.shape_key(SHAPE_ID, keys.VERTEX_COLOR)
    ls = mi.ad.LargeSteps(params[kp], params[keys.shape_key(SHAPE_ID, keys.FACES)], cfg.lambda_)
    opt = mi.ad.Adam(lr=cfg.lr * bbox_diagonal(initial.positions), uniform=True)
    opt["u"] = ls.to_differential(params[kp])
    opt_c = mi.ad.Adam(lr=cfg.color_lr)
    opt_c["c"] = params[kc]
    # the sampler's count only matters for passes whose count is unset; all three are set
    sensors = [mi.load_dict(sensor_dict(v.camera, spp=cfg.spp)) for v in capture.views]
    refs = {i: mi.TensorXf(BLACK.photo(capture.views[i]).astype(np.float32)) for i in train}
    return _State(scene, params, ls, opt, opt_c, sensors, refs, kp, kc)


def _step(st: _State, views: list[int], step: int, cfg: LargeStepsConfig) -> float:
    """One Adam step on the latent positions and the colours from ``views``; returns the loss."""
    import drjit as dr

    loss = _accumulate(st, views, step, cfg)
    st.opt.step()
    st.opt_c.step()
    st.opt_c["c"] = dr.clip(st.opt_c["c"], 0.0, 1.0)  # the tutorials' clamp (keeps moments)
    return loss


def _accumulate(st: _State, views: list[int], step: int, cfg: LargeStepsConfig) -> float:
    """Gradients of the mean loss over ``views`` on the latents ``u`` and colours ``c``.

    Each view's gradient is accumulated on detached copies of the positions and colours;
    one backward pass then carries the sum through the LargeSteps solve. The render seed
    of view ``i`` at ``step`` is ``step·(number of views) + i``. Returns the loss.
    """
    import drjit as dr

    mi = backend.ensure()
    pos = st.ls.from_differential(st.opt["u"])  # tracked: u -> v
    col = st.opt_c["c"]
    leaf_p, leaf_c = dr.detach(pos), dr.detach(col)
    dr.enable_grad(leaf_p, leaf_c)
    st.params[st.kp] = leaf_p
    st.params[st.kc] = leaf_c
    st.params.update()
    total = 0.0
    for i in views:
        seed = step * len(st.sensors) + i
        img = mi.render(st.scene, st.params, sensor=st.sensors[i], seed=seed, spp=RENDER_SPP)
        diff = img - st.refs[i]
        err = dr.abs(diff) if cfg.loss == "l1" else dr.square(diff)
        loss = dr.mean(err, axis=None) / len(views)
        dr.backward(loss)  # accumulates on the detached leaves
        total += float(loss.array[0])  # sync
    dr.backward(dr.sum(pos * dr.grad(leaf_p)) + dr.sum(col * dr.grad(leaf_c)))
    return total


def _result_mesh(st: _State, initial: Mesh) -> Mesh:
    """The current positions and colours as a numpy :class:`Mesh` (topology of ``initial``)."""
    import drjit as dr

    pos = dr.detach(st.ls.from_differential(st.opt["u"]))
    pos = np.asarray(pos.numpy(), np.float64).reshape(-1, 3)
    col = np.clip(np.asarray(st.opt_c["c"].numpy(), np.float64).reshape(-1, 3), 0, 1)
    return Mesh(pos, initial.faces.copy(), {"color": col})


def _shape(mi, mesh: Mesh):
    """A mesh shape with a black BSDF and an area emitter of radiance = vertex colour."""
    props = mi.Properties()
    props["bsdf"] = mi.load_dict({"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.0}})
    props["emitter"] = mi.load_dict(
        {"type": "area", "radiance": {"type": "mesh_attribute", "name": keys.VERTEX_COLOR}}
    )
    # Face normals: the area emitter is one-sided in the shading frame, so with smooth
    # normals grazing silhouette pixels go black and the silhouette gradient comes out ~2 %
    # low (measured against finite differences in scripts/bench_render.py --quality).
    m = mi.Mesh(SHAPE_ID, mesh.V, mesh.F, props, has_vertex_normals=False)
    params = mi.traverse(m)
    params[keys.VERTEX_POSITIONS] = mi.Float(mesh.positions.astype(np.float32).ravel())
    params[keys.FACES] = mi.UInt32(mesh.faces.astype(np.uint32).ravel())
    m.add_attribute(keys.VERTEX_COLOR, 3, mi.Float(mesh.attrs["color"].astype(np.float32).ravel()))
    params.update()
    return m
