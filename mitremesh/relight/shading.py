"""Initial materials from photos under a known light: per-vertex fits over views.

The ``principled`` BSDF (metallic 0) is linear in base colour: a pixel's radiance is
``S + a · (W − S)``, with ``W`` the path-traced render of the mesh with base colour 1 and
``S`` with base colour 0 (specular only), both at the same roughness, shadowing and
interreflection included. :func:`shading_init` renders that pair for every photo at a few
roughness levels, samples the photos and renders at each vertex's projection in every view
that sees it (the one visibility rule of :mod:`mitremesh.render.photo_colors`), and solves
per vertex and level the weighted least-squares albedo over the views; the level whose
residual over the views (smoothed over the mesh's 1-rings, as one vertex sees few views)
is smallest gives the vertex's roughness. Specular highlights move with the view, so the
residual over views tells roughness apart; a vertex seen by fewer than ``min_views`` views
keeps the default roughness.

This replaces one global brightness factor, which leaves every shading variation across
the surface (self-occlusion, the light's direction) in the albedo.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..config import RelightConfig
from ..density import sample_bilinear_xy
from ..geometry import uniform_laplacian, vertex_normals
from ..io.images import srgb_to_linear
from ..mesh import Mesh
from ..render.photo_colors import view_weights
from ..render.raycast import MeshRaycaster
from .scene import Envmap, MaterialScene

#: Roughness levels tried per vertex (the principled BSDF's useful range).
ROUGHNESS_LEVELS = (0.1, 0.2, 0.35, 0.5, 0.7, 0.9)
DEFAULT_ROUGHNESS = 0.5


@dataclass
class ShadingInit:
    """Result of :func:`shading_init`.

    Attributes:
        base_color: (V, 3) albedo in [0.02, 1].
        roughness: (V, 1) chosen level (``DEFAULT_ROUGHNESS`` where too few views).
        seen: (V,) number of views that see each vertex.
        diffuse: (V, 3) mean diffuse shading ``W − S`` at the chosen level (0 where unseen).
    """

    base_color: np.ndarray
    roughness: np.ndarray
    seen: np.ndarray
    diffuse: np.ndarray


def _samples(views: Sequence, mesh: Mesh, srgb: bool) -> list[tuple]:
    """Per view (vertex ids (N,), pixel coords (N, 2), weights (N,), photo (N, 3) linear)."""
    rc = MeshRaycaster(mesh.positions, mesh.faces)
    nrm = vertex_normals(mesh.positions, mesh.faces)
    out = []
    for v in views:
        idx, uv, w = view_weights(
            mesh.positions, nrm, v.camera, v.mask,
            lambda i, cam=v.camera: rc.visible(mesh.positions[i], cam, nrm[i]),
        )  # fmt: skip
        img = np.asarray(v.image, dtype=np.float32)[..., :3]
        if srgb:
            img = srgb_to_linear(img).astype(np.float32)
        out.append((idx, uv, w, sample_bilinear_xy(img, uv[:, 0], uv[:, 1])))
    return out


def _level_fit(scene, views, samples, n_v: int, spp: int, seed: int) -> tuple:
    """Per-vertex LS albedo (V, 3), weighted residual (V,) and diffuse (V, 3) at the
    scene's current roughness (sums over the views of ``samples``)."""
    sums = {k: np.zeros((n_v, 3)) for k in ("dd", "dp", "pp", "d")}
    wsum = np.zeros(n_v)
    renders = {}
    for value in (1.0, 0.0):
        scene.set_materials(base_color=np.full((n_v, 3), value))
        renders[value] = [scene.render(v.camera, spp=spp, seed=seed + 31 * i)
                          for i, v in enumerate(views)]  # fmt: skip
    for k, (idx, uv, w, photo) in enumerate(samples):
        if idx.size == 0:
            continue
        white, black = (sample_bilinear_xy(renders[x][k], uv[:, 0], uv[:, 1]) for x in (1.0, 0.0))
        d, p = white - black, photo - black  # (N, 3): diffuse shading, photo minus specular
        for key, val in (("dd", d * d), ("dp", d * p), ("pp", p * p), ("d", d)):
            np.add.at(sums[key], idx, w[:, None] * val)
        np.add.at(wsum, idx, w)
    albedo = sums["dp"] / np.maximum(sums["dd"], 1e-8)
    resid = sums["pp"] - 2 * albedo * sums["dp"] + albedo**2 * sums["dd"]  # Σ w (p − a d)²
    with np.errstate(invalid="ignore", divide="ignore"):
        resid = resid.sum(axis=1) / wsum
        diffuse = sums["d"] / wsum[:, None]
    return albedo, resid, diffuse


def shading_init(
    mesh: Mesh,
    views: Sequence,
    envmap: Envmap,
    cfg: RelightConfig,
    levels: Sequence[float] = ROUGHNESS_LEVELS,
    min_views: int = 3,
    variant: str | None = None,
) -> ShadingInit:
    """Per-vertex albedo and roughness that explain the photos under ``envmap`` (module doc).

    Args:
        mesh: the geometry (its attributes are ignored).
        views: photos with ``camera``, ``image`` (H, W, 3) and ``mask`` ((H, W) bool or None).
        envmap: their light.
        cfg: ``max_depth``, ``spp_train`` (renders take 4× that, at least 16), ``photo_srgb``,
            ``seed``.
        levels: roughness values tried.
        min_views: fewest views for a vertex's roughness to be chosen.

    Raises:
        ValueError: no vertex is lit and seen by any photo.
    """
    work = mesh.with_attrs([])
    work.set_attr("metallic", np.zeros((mesh.V, 1)))
    scene = MaterialScene(work, envmap, cfg.max_depth, variant)
    samples = _samples(views, work, cfg.photo_srgb)
    seen = np.zeros(mesh.V, dtype=np.int64)
    for idx, *_ in samples:
        seen[idx] += 1
    spp = max(4 * cfg.spp_train, 16)
    lap = uniform_laplacian(mesh.V, mesh.faces)
    fits = []
    for r in levels:
        scene.set_materials(roughness=np.full((mesh.V, 1), r))
        albedo, resid, diffuse = _level_fit(scene, views, samples, mesh.V, spp, cfg.seed)
        resid = np.nan_to_num(resid, nan=0.0)
        for _ in range(10):  # (x + mean of the 1-ring) / 2; L = I − D⁻¹A
            resid = resid - 0.5 * (lap @ resid)
        fits.append((albedo, resid, diffuse))
    default = int(np.argmin(np.abs(np.asarray(levels) - DEFAULT_ROUGHNESS)))
    best = np.argmin(np.stack([f[1] for f in fits]), axis=0)  # (V,)
    best[seen < min_views] = default
    rows = np.arange(mesh.V)
    albedo = np.stack([f[0] for f in fits])[best, rows]  # (V, 3)
    diffuse = np.nan_to_num(np.stack([f[2] for f in fits])[best, rows])
    ok = (seen > 0) & np.all(diffuse > 1e-4, axis=1)
    if not ok.any():
        raise ValueError("shading_init: no vertex is lit and visible in any photo")
    fill = np.median(albedo[ok], axis=0)  # vertices no photo sees
    albedo[~ok] = fill
    roughness = np.asarray(levels, dtype=np.float64)[best][:, None]
    return ShadingInit(np.clip(albedo, 0.02, 1.0), roughness, seen, diffuse)
