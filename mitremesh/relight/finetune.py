"""Per-vertex material fitting by differentiable path tracing under a known light.

One routine serves two uses (DESIGN §10):

- **fine-tuning** transferred materials (~100 iterations), which filters transfer noise;
- **estimation from scratch** when no R3DG cloud exists: albedo starts from the vertex
  colours (or colours projected from the photos), rescaled so that a first render matches
  the photos' brightness, roughness starts at 0.5.

Each iteration renders a few photos' views with Mitsuba's ``prb`` integrator and a
``principled`` BSDF reading the mesh attributes, back-propagates an L2/L1 image loss inside
the masks to the attribute buffers, adds the gradient of a smoothness term
``w · mean ‖L x‖²`` (uniform Laplacian L, computed in numpy), takes a step and clamps the
values to their valid ranges. Roughness (and metallic) take ``mi.ad.Adam`` steps. Base
colour, by default (``albedo_solver="jacobi"``), takes diagonally preconditioned
Gauss-Newton steps: the image is nearly linear in albedo, so one extra backward pass per
photo (with the image itself as adjoint) gives a per-vertex curvature, and the step
``g / (H_batch + H_all + H_smooth)`` converges in a few full-batch iterations (measured:
RMSE 0.15 -> 0.014 in 2) where Adam, which normalizes away the per-vertex evidence, needs
many; ``albedo_solver="adam"`` restores Adam for all. The result is the mean of the iterates of the
last part of the run (``RelightConfig.average_from``): with few samples per pixel the
gradients are noisy, and averaging the iterates removes most of that noise for free.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..config import RelightConfig
from ..geometry import uniform_laplacian, vertex_normals
from ..io.images import srgb_to_linear
from ..mesh import Mesh
from ..render.photo_colors import fill_unseen, photo_colors
from ..render.raycast import MeshRaycaster
from .scene import MI_ATTRS, Envmap, MaterialScene, attribute_maps, material_arrays
from .shading import shading_init

log = logging.getLogger(__name__)


@dataclass
class FitReport:
    """Summary of a material fit.

    Attributes:
        iterations: iterations run.
        losses: image loss per iteration.
        seconds: wall time of the loop.
        albedo_scale: brightness factor applied to the initial albedo (estimation only).
    """

    iterations: int = 0
    losses: list[float] = field(default_factory=list)
    seconds: float = 0.0
    albedo_scale: float = 1.0


def _check_views(views: Sequence, where: str) -> None:
    if len(views) == 0:
        raise ValueError(f"{where}: no photos to fit materials against")
    for i, v in enumerate(views):
        h, w = v.camera.height, v.camera.width
        if v.image.shape[:2] != (h, w):
            raise ValueError(
                f"{where}: view {i} ({getattr(v, 'name', '')!r}) image is "
                f"{v.image.shape[:2]}, its camera is {(h, w)}"
            )


def _photo_targets(
    mesh: Mesh, views: Sequence, srgb: bool, raycaster: MeshRaycaster | None = None
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per view (image (H,W,3) linear float32, weights (H,W,1) float32 in {0,1})."""
    rc = raycaster or MeshRaycaster(mesh.positions, mesh.faces)
    out = []
    for v in views:
        img = np.asarray(v.image, dtype=np.float64)[..., :3]
        if srgb:
            img = srgb_to_linear(img)
        hit, _, _ = attribute_maps(mesh, v.camera, (), rc)
        mask = hit if v.mask is None else (np.asarray(v.mask, dtype=bool) & hit)
        out.append((img.astype(np.float32), mask[..., None].astype(np.float32)))
    return out


def colors_from_photos(mesh: Mesh, views: Sequence, srgb: bool = False) -> np.ndarray:
    """(V, 3) photo colour of each vertex (linear when ``srgb``), by the one visibility rule
    of :mod:`mitremesh.render.photo_colors`; vertices seen by no view get the mean colour of
    the seen ones.

    Raises:
        ValueError: no vertex is visible in any photo.
    """
    rc = MeshRaycaster(mesh.positions, mesh.faces)
    nrm = vertex_normals(mesh.positions, mesh.faces)
    cams = [v.camera for v in views]

    def visible(k: int, idx: np.ndarray) -> np.ndarray:
        return rc.visible(mesh.positions[idx], cams[k], nrm[idx])

    colors, seen = photo_colors(
        mesh.positions,
        mesh.faces,
        cams,
        [v.image for v in views],
        [v.mask for v in views],
        visible,
        transfer=srgb_to_linear if srgb else None,
    )
    if not seen.any():
        raise ValueError("colors_from_photos: no vertex is visible in any photo")
    return fill_unseen(colors, seen)


def _ranges(cfg: RelightConfig) -> dict[str, tuple[float, float]]:
    return {"base_color": (0.0, 1.0), "roughness": (cfg.min_roughness, 1.0), "metallic": (0.0, 1.0)}


def _smooth_grad(fit: _Fit, x: np.ndarray) -> np.ndarray:
    """(V, k) gradient of ``w · mean ‖L x‖²`` (uniform Laplacian L) at ``x`` (V, k)."""
    return (2.0 * fit.cfg.smooth_weight / fit.n_v) * (fit.lap_t @ (fit.lap @ x))


@dataclass
class _Fit:
    """State of one material fit (see :func:`fit_materials`).

    Attributes:
        cfg: the settings.
        scene: the MaterialScene being optimized.
        views: the photos' views.
        targets: per view (photo TensorXf (H,W,3), weight TensorXf (H,W,1), weight sum).
        integrator: the ``prb`` integrator.
        opt: ``mi.ad.Adam`` over the ``adam_names`` attribute buffers.
        adam_names: materials that take Adam steps.
        jacobi: base colour takes Gauss-Newton steps on ``albedo``.
        lap, lap_t: (V, V) uniform Laplacian and its transpose (CSR).
        albedo: (V, 3) float64 Gauss-Newton iterate.
        albedo_var: the differentiable albedo buffer of the current iteration, or None.
        view_hess: per view (V, 3) Gauss-Newton curvature, None for an empty view.
        hess_full: (V, 3) curvature over all views plus smoothness and damping.
        avg, n_avg: running sums of the averaged iterates and their count.
    """

    cfg: RelightConfig
    scene: MaterialScene
    views: Sequence
    targets: list
    integrator: object
    opt: object
    adam_names: list[str]
    jacobi: bool
    lap: object
    lap_t: object
    albedo: np.ndarray
    albedo_var: object = None
    view_hess: list = field(default_factory=list)
    hess_full: np.ndarray | None = None
    avg: dict[str, np.ndarray] = field(default_factory=dict)
    n_avg: int = 0

    @property
    def n_v(self) -> int:
        return self.scene.mesh.V

    def render(self, vi: int, seed: int, spp: int):
        """Render view ``vi`` differentiably (a fresh albedo buffer when there is none)."""
        import drjit as dr

        scene, mi = self.scene, self.scene.mi
        if self.jacobi and self.albedo_var is None:
            self.albedo_var = mi.Float(self.albedo.astype(np.float32).ravel())
            dr.enable_grad(self.albedo_var)
            scene.params[scene.key("base_color")] = self.albedo_var
        scene.params.update(self.opt)
        return mi.render(
            scene.scene,
            scene.params,
            sensor=scene.sensor(self.views[vi].camera, spp),
            integrator=self.integrator,
            seed=seed,
            spp=spp,
        )


def _check_fit_config(cfg: RelightConfig) -> None:
    if cfg.loss not in ("l1", "l2"):
        raise ValueError(f"RelightConfig.loss must be 'l1' or 'l2', got {cfg.loss!r}")
    if cfg.albedo_solver not in ("jacobi", "adam"):
        raise ValueError(
            f"RelightConfig.albedo_solver must be 'jacobi' or 'adam', got {cfg.albedo_solver!r}"
        )


def _setup_fit(work: Mesh, views: Sequence, envmap: Envmap, cfg: RelightConfig, variant) -> _Fit:
    """The scene, photo targets, Laplacian and optimizer of a fit of ``work``'s materials."""
    scene = MaterialScene(work, envmap, cfg.max_depth, variant)
    mi = scene.mi
    targets = [
        (mi.TensorXf(img), mi.TensorXf(w), float(w.sum()))
        for img, w in _photo_targets(work, views, cfg.photo_srgb)
    ]
    lap = uniform_laplacian(work.V, work.faces)
    jacobi = cfg.albedo_solver == "jacobi" and cfg.loss == "l2"
    names = ["base_color", "roughness"] + (["metallic"] if cfg.fit_metallic else [])
    adam_names = [n for n in names if not (jacobi and n == "base_color")]
    opt = mi.ad.Adam(lr=cfg.lr)
    for name in adam_names:
        opt[scene.key(name)] = scene.params[scene.key(name)]
    albedo = work.attrs["base_color"].astype(np.float64)
    fit = _Fit(cfg, scene, views, targets, scene.integrator("prb"), opt, adam_names, jacobi,
               lap, lap.T.tocsr(), albedo, view_hess=[None] * len(views))  # fmt: skip
    if jacobi:
        _albedo_curvature(fit)
    return fit


def _albedo_curvature(fit: _Fit) -> None:
    """Diagonal Gauss-Newton scale of the (nearly linear) albedo problem, per view.

    ``2 sum_x w I(x) dI/da_i / a_i`` (a row-sum majorizer of the diagonal), from one
    backward pass with the image itself as the adjoint.
    """
    import drjit as dr

    cfg, n_v = fit.cfg, fit.n_v
    hess_full = np.zeros((n_v, 3))
    for vi, (_, w, count) in enumerate(fit.targets):
        if count == 0:
            continue
        fit.albedo_var = None
        img = fit.render(vi, 7_000_003 + vi, cfg.spp_train)
        dr.backward(dr.sum(img * dr.detach(img) * w, axis=None))
        q = np.asarray(dr.grad(fit.albedo_var), dtype=np.float64).reshape(n_v, 3)
        h = 2.0 * np.maximum(q, 0.0) / np.maximum(fit.albedo, 0.02) / (3.0 * count)
        fit.view_hess[vi] = h.astype(np.float32)
        hess_full += h / len(fit.views)
    fit.albedo_var = None
    for name in fit.adam_names:  # the passes above must not leak into the first step
        dr.clear_grad(fit.opt[fit.scene.key(name)])
    reg_diag = np.asarray(fit.lap.multiply(fit.lap).sum(axis=0)).ravel()[:, None]  # diag(LᵀL)
    hess_full += (2.0 * cfg.smooth_weight / n_v) * reg_diag
    hess_full += 1e-6 * float(hess_full.mean()) + 1e-12
    fit.hess_full = hess_full


def _image_loss(fit: _Fit, batch: np.ndarray, it: int) -> float:
    """Render the views of ``batch``, back-propagate the masked image loss; its sum."""
    import drjit as dr

    cfg, per_iter = fit.cfg, len(batch)
    loss_sum = 0.0
    for n, vi in enumerate(batch):
        ref, w, count = fit.targets[vi]
        if count == 0:
            continue
        img = fit.render(vi, it * 1009 + n, cfg.spp_train)
        diff = (dr.minimum(img, 1.0) - ref) * w
        err = dr.abs(diff) if cfg.loss == "l1" else dr.square(diff)
        loss = dr.sum(err, axis=None) / (3.0 * count * per_iter)
        dr.backward(loss)
        loss_sum += float(loss.array[0])  # sync
    return loss_sum


def _jacobi_step(fit: _Fit, batch: np.ndarray, lr: float) -> None:
    """Gauss-Newton step of ``fit.albedo``: the batch's curvature plus the full one as
    damping, so that a vertex seen in few views is not over-stepped and one unseen in this
    batch barely moves."""
    import drjit as dr

    cfg = fit.cfg
    g = np.asarray(dr.grad(fit.albedo_var), dtype=np.float64).reshape(fit.n_v, 3)
    g += _smooth_grad(fit, fit.albedo)
    batch_hess = sum(fit.view_hess[v] for v in batch if fit.view_hess[v] is not None)
    hess = fit.hess_full + batch_hess / len(batch)
    step = cfg.jacobi_step * (lr / cfg.lr if cfg.lr > 0 else 1.0)
    fit.albedo = np.clip(fit.albedo - step * g / hess, *_ranges(cfg)["base_color"])


def _adam_step(fit: _Fit, lr: float) -> None:
    """Adam step of the ``adam_names`` buffers (with the smoothness gradient), clamped."""
    import drjit as dr

    cfg, scene, opt, mi = fit.cfg, fit.scene, fit.opt, fit.scene.mi
    opt.set_learning_rate(lr)
    for name in fit.adam_names:
        if name != "base_color":
            opt.set_learning_rate({scene.key(name): lr * cfg.roughness_lr_scale})
    for name in fit.adam_names:
        key, k = scene.key(name), MI_ATTRS[name][1]
        x = np.asarray(opt[key], dtype=np.float64).reshape(fit.n_v, k)
        g = np.asarray(dr.grad(opt[key]), dtype=np.float64).reshape(fit.n_v, k)
        if cfg.smooth_weight > 0:
            g += _smooth_grad(fit, x)
        dr.set_grad(opt[key], mi.Float(g.astype(np.float32).ravel()))
    if fit.adam_names:
        opt.step()
    ranges = _ranges(cfg)
    for name in fit.adam_names:
        key = scene.key(name)
        opt[key] = dr.clip(opt[key], *ranges[name])


def _commit_iterate(fit: _Fit, average: bool) -> None:
    """Write the new albedo into the scene; add the iterate to the running average."""
    scene = fit.scene
    if fit.jacobi:
        fit.albedo_var = None
        scene.params[scene.key("base_color")] = scene.mi.Float(
            fit.albedo.astype(np.float32).ravel()
        )
    scene.params.update(fit.opt)
    if average:  # iterate averaging: the mean of the last iterates has less noise
        for name in MI_ATTRS:
            value = np.asarray(scene.params[scene.key(name)], dtype=np.float64)
            fit.avg[name] = fit.avg.get(name, 0.0) + value
        fit.n_avg += 1


def fit_materials(
    mesh: Mesh,
    views: Sequence,
    envmap: Envmap,
    cfg: RelightConfig | None = None,
    iterations: int | None = None,
    variant: str | None = None,
) -> tuple[Mesh, FitReport]:
    """Optimize the mesh's ``base_color``/``roughness`` (and ``metallic``) against photos.

    Args:
        mesh: geometry plus initial materials (missing ones start at 0.5 / 0.5 / 0).
        views: objects with ``camera`` (Camera), ``image`` (H, W, 3) and ``mask``
            ((H, W) bool or None), e.g. ``Capture.views`` of the training set.
        envmap: the known light the photos were taken under.
        cfg: settings (default :class:`RelightConfig`).
        iterations: overrides ``cfg.iterations``.

    Returns:
        (mesh copy with fitted material attributes, report).
    """
    cfg = cfg or RelightConfig()
    n_iter = cfg.iterations if iterations is None else int(iterations)
    _check_views(views, "fit_materials")
    _check_fit_config(cfg)
    work = mesh.copy()
    for name, v in material_arrays(mesh).items():
        work.set_attr(name, v)
    report = FitReport()
    if n_iter <= 0:
        return work, report
    fit = _setup_fit(work, views, envmap, cfg, variant)
    rng = np.random.default_rng(cfg.seed)
    decay = (cfg.lr_final / cfg.lr) ** (1.0 / max(n_iter - 1, 1)) if cfg.lr > 0 else 1.0
    per_iter = min(cfg.views_per_iter, len(views))
    avg_start = min(int(cfg.average_from * n_iter), n_iter - 1)
    t0 = time.perf_counter()
    for it in range(n_iter):
        lr = cfg.lr * decay**it
        batch = rng.choice(len(views), size=per_iter, replace=False)
        loss_sum = _image_loss(fit, batch, it)
        if fit.jacobi:
            _jacobi_step(fit, batch, lr)
        _adam_step(fit, lr)
        _commit_iterate(fit, average=it >= avg_start)
        report.losses.append(loss_sum)
        if it % 25 == 0 or it == n_iter - 1:
            log.info("material fit %d/%d: image loss %.5f", it + 1, n_iter, loss_sum)
    report.iterations = n_iter
    report.seconds = time.perf_counter() - t0
    out = mesh.copy()
    for name, (_, k) in MI_ATTRS.items():
        out.set_attr(name, (fit.avg[name] / fit.n_avg).reshape(mesh.V, k))
    return out, report


def estimate_materials(
    mesh: Mesh,
    views: Sequence,
    envmap: Envmap,
    cfg: RelightConfig | None = None,
    variant: str | None = None,
) -> tuple[Mesh, FitReport]:
    """Materials from photos alone (no R3DG cloud), by :func:`fit_materials`.

    Initial materials (``cfg.estimate_init``): "shading" (default), per-vertex albedo and
    roughness fitted over the views under ``envmap`` by :func:`.shading.shading_init`;
    "scale", the radiance ``mesh.attrs["color"]`` (in the photos' colour space, made linear)
    when present, else :func:`colors_from_photos`, with roughness 0.5. Either is then
    multiplied by one brightness factor so that a render under ``envmap`` matches the
    photos' mean inside the masks (for "scale" the only shading correction: vertex colours
    hold shaded radiance). Metallic 0. Runs ``cfg.estimate_iterations`` iterations.
    """
    cfg = cfg or RelightConfig()
    _check_views(views, "estimate_materials")
    if cfg.estimate_init not in ("shading", "scale"):
        raise ValueError(
            f"RelightConfig.estimate_init must be 'shading' or 'scale', got {cfg.estimate_init!r}"
        )
    work = mesh.copy()
    work.set_attr("metallic", np.zeros((mesh.V, 1)))
    if cfg.estimate_init == "shading":
        init = shading_init(mesh, views, envmap, cfg, variant=variant)
        work.set_attr("base_color", init.base_color)
        work.set_attr("roughness", init.roughness)
    else:
        color = mesh.attrs.get("color")
        if color is None:
            color = colors_from_photos(mesh, views, cfg.photo_srgb)
        elif cfg.photo_srgb:  # vertex colours are fitted in the photos' space
            color = srgb_to_linear(np.clip(color, 0.0, 1.0))
        work.set_attr("base_color", np.clip(color, 0.02, 1.0))
        work.set_attr("roughness", np.full((mesh.V, 1), 0.5))
    scene = MaterialScene(work, envmap, cfg.max_depth, variant)
    photo_sum = render_sum = 0.0
    targets = _photo_targets(work, views, cfg.photo_srgb)
    for v, (img, w) in list(zip(views, targets))[: max(1, min(4, len(views)))]:
        render = scene.render(v.camera, spp=cfg.spp_train, seed=cfg.seed)
        photo_sum += float((img * w).sum())
        render_sum += float((np.minimum(render, 1.0) * w).sum())
    scale = photo_sum / render_sum if render_sum > 0 else 1.0
    scale = float(np.clip(scale, 0.1, 10.0))
    work.set_attr("base_color", np.clip(work.attrs["base_color"] * scale, 0.0, 1.0))
    log.info("estimating materials: initial albedo scaled by %.3f", scale)
    out, report = fit_materials(work, views, envmap, cfg, cfg.estimate_iterations, variant)
    report.albedo_scale = scale
    return out, report
