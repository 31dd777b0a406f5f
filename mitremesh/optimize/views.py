"""Per-view quantities the refinement needs once or per remesh phase.

- pseudo-GT depth/normal maps of the initial mesh (rendered once per view),
- vertex colours for a mesh that has none (visibility-aware average of the photos),
- per-vertex texture density for TELC (density maps back-projected over visible views).
"""

from __future__ import annotations

import numpy as np

from ..density import density_map, sample_bilinear, to_gray, vertex_density
from ..mesh import Mesh
from ..render.renderer import MeshRenderer


def render_pseudo_gt(
    renderer: MeshRenderer, mesh: Mesh, view_ids, spp: int
) -> dict[int, dict[str, np.ndarray]]:
    """Depth, normal and alpha maps of ``mesh`` for every view in ``view_ids``."""
    colors = mesh.attrs.get("color", np.full((mesh.V, 3), 0.5))
    renderer.set_mesh(mesh.positions, mesh.faces, colors, requires_grad=False)
    out = {}
    for i in view_ids:
        r = renderer.render(int(i), channels=("depth", "normal", "alpha"), spp=spp, seed=10_000 + i)
        out[int(i)] = {k: r[k].astype(np.float32) for k in ("depth", "normal", "alpha")}
    return out


def estimate_colors(renderer: MeshRenderer, capture, view_ids, positions: np.ndarray) -> np.ndarray:
    """(V, 3) mean photo colour over the views where each vertex is visible (inside masks).

    The renderer must hold the mesh whose vertices are ``positions`` (V, 3). Vertices seen
    by no view get the mean colour of all vertices that were seen.
    """
    acc = np.zeros((len(positions), 3))
    cnt = np.zeros(len(positions))
    for i in view_ids:
        view = capture.views[int(i)]
        vis = renderer.visibility(int(i))
        uv, _ = view.camera.project(positions[vis])
        col = sample_bilinear(view.image.astype(np.float64), uv)
        ok = np.ones(len(uv), bool)
        if view.mask is not None:
            ok = sample_bilinear(view.mask.astype(np.float64), uv) > 0.5
        idx = np.flatnonzero(vis)[ok]
        acc[idx] += col[ok]
        cnt[idx] += 1
    seen = cnt > 0
    out = np.empty_like(acc)
    out[seen] = acc[seen] / cnt[seen, None]
    out[~seen] = out[seen].mean(axis=0) if seen.any() else 0.5
    return np.clip(out, 0.0, 1.0)


def density_maps(capture, view_ids) -> dict[int, np.ndarray]:
    """TELC density map (H, W) of every view's photo (grayscale by :func:`to_gray`, masked)."""
    out = {}
    for i in view_ids:
        view = capture.views[int(i)]
        out[int(i)] = density_map(to_gray(view.image), view.mask)
    return out


def vertex_texture_density(
    renderer: MeshRenderer, capture, maps: dict[int, np.ndarray], positions: np.ndarray
) -> np.ndarray:
    """(V, 1) TELC density f ∈ [0, 1] of the renderer's current mesh (vertices ``positions``)."""
    ids = sorted(maps)
    cams = [capture.views[i].camera for i in ids]
    visible = [renderer.visibility(i) for i in ids]
    f = vertex_density(positions, cams, [maps[i] for i in ids], visible)
    return np.asarray(f, dtype=np.float64).reshape(-1, 1)
