"""Mitsuba's own fixed-topology recipe, as a baseline for benchmarks.

This follows Mitsuba's shape-optimization tutorial: the ``direct_projective`` integrator,
vertex positions parametrized by ``mi.ad.LargeSteps`` (Nicolet et al. 2021, needs
``cholespy``) and optimized with a uniform Adam. To render the same unlit vertex colours as
our integrator, the mesh carries an ``area`` emitter whose radiance is the ``vertex_color``
mesh attribute (and a black BSDF), so the first hit returns exactly the vertex colour.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .. import backend
from ..backend import keys
from ..mesh import Mesh
from ..render.sensors import sensor_dict

SHAPE_ID = "mesh"


@dataclass
class LargeStepsConfig:
    """Settings of the baseline (tutorial defaults).

    Attributes:
        seconds: wall-clock budget; the loop stops after the step that exceeds it.
        max_steps: hard cap on steps.
        lambda_: LargeSteps smoothing λ.
        lr: Adam learning rate of the latent positions (times the scene diagonal). On the
            64² band scene (40 s budget) 0.05 diverged, 0.002-0.01 converged (Chamfer
            0.0069-0.0083); 0.005 gave the best held-out PSNR.
        color_lr: Adam learning rate of the colours.
        spp: samples per pixel of direct_projective's primal and continuous passes.
        spp_silhouette: samples per pixel of its silhouette pass.
        seed: view sampling seed.
    """

    seconds: float = 60.0
    max_steps: int = 100_000
    lambda_: float = 25.0
    lr: float = 0.005
    color_lr: float = 0.02
    spp: int = 2
    spp_silhouette: int = 1
    seed: int = 0


def run_largesteps(capture, mesh: Mesh, cfg: LargeStepsConfig | None = None) -> tuple[Mesh, dict]:
    """Optimize positions (LargeSteps) and colours of ``mesh`` for ``cfg.seconds``.

    Returns:
        (mesh, stats) with ``stats`` holding ``steps``, ``seconds`` and the loss curve.
    """
    cfg = cfg or LargeStepsConfig()
    mi = backend.ensure()
    import drjit as dr

    scene = mi.load_dict(
        {
            "type": "scene",
            "integrator": {
                "type": "direct_projective",
                "sppc": cfg.spp,
                "sppp": cfg.spp_silhouette,
                "sppi": 0,
            },
            SHAPE_ID: _shape(mi, mesh),
        }
    )
    params = mi.traverse(scene)
    kp = keys.shape_key(SHAPE_ID, keys.VERTEX_POSITIONS)
    kc = keys.shape_key(SHAPE_ID, keys.VERTEX_COLOR)
    ls = mi.ad.LargeSteps(params[kp], params[keys.shape_key(SHAPE_ID, keys.FACES)], cfg.lambda_)
    diag = float(np.linalg.norm(mesh.positions.max(0) - mesh.positions.min(0)))
    opt = mi.ad.Adam(lr=cfg.lr * diag, uniform=True)
    opt["u"] = ls.to_differential(params[kp])
    opt_c = mi.ad.Adam(lr=cfg.color_lr)
    opt_c["c"] = params[kc]
    sensors = [mi.load_dict(sensor_dict(v.camera, spp=cfg.spp)) for v in capture.views]
    refs = {i: mi.TensorXf(capture.views[i].image.astype(np.float32)) for i in capture.train_ids}
    train = list(capture.train_ids)
    rng = np.random.default_rng(cfg.seed)
    losses = []
    t0 = time.perf_counter()
    step = 0
    while step < cfg.max_steps and time.perf_counter() - t0 < cfg.seconds:
        i = int(rng.choice(train))
        params[kp] = ls.from_differential(opt["u"])
        params[kc] = dr.clip(opt_c["c"], 0.0, 1.0)
        params.update()
        img = mi.render(scene, params, sensor=sensors[i], seed=step, spp=cfg.spp)
        loss = dr.mean(dr.abs(img - refs[i]), axis=None)
        dr.backward(loss)
        opt.step()
        opt_c.step()
        losses.append(float(loss.array[0]))  # sync
        step += 1
    params[kp] = ls.from_differential(opt["u"])
    params.update()
    pos = np.asarray(params[kp].numpy(), np.float64).reshape(-1, 3)
    col = np.clip(np.asarray(opt_c["c"].numpy(), np.float64).reshape(-1, 3), 0, 1)
    out = Mesh(pos, mesh.faces.copy(), {"color": col})
    return out, {"steps": step, "seconds": time.perf_counter() - t0, "loss": losses}


def _shape(mi, mesh: Mesh):
    """A mesh shape with a black BSDF and an area emitter of radiance = vertex colour."""
    props = mi.Properties()
    props["bsdf"] = mi.load_dict({"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.0}})
    props["emitter"] = mi.load_dict(
        {"type": "area", "radiance": {"type": "mesh_attribute", "name": keys.VERTEX_COLOR}}
    )
    m = mi.Mesh(SHAPE_ID, mesh.V, mesh.F, props, has_vertex_normals=True)
    params = mi.traverse(m)
    params[keys.VERTEX_POSITIONS] = mi.Float(mesh.positions.astype(np.float32).ravel())
    params[keys.FACES] = mi.UInt32(mesh.faces.astype(np.uint32).ravel())
    m.add_attribute(keys.VERTEX_COLOR, 3, mi.Float(mesh.attrs["color"].astype(np.float32).ravel()))
    params.update()
    return m
