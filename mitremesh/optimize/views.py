"""Per-view quantities the refinement needs once or per remesh phase.

- pseudo-GT depth/normal maps of the initial mesh (rendered once per view),
- vertex colours for a mesh that has none and per-vertex view counts (the one visibility
  rule of :mod:`mitremesh.render.photo_colors`),
- per-vertex texture density for TELC (density maps back-projected over visible views).
"""

from __future__ import annotations

import logging

import numpy as np

from ..density import density_map, to_gray, vertex_density
from ..geometry import vertex_normals
from ..mesh import Mesh
from ..render.photo_colors import coverage, fill_unseen, photo_colors, view_weights
from ..render.renderer import MeshRenderer

log = logging.getLogger(__name__)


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


def silhouette_error_px(alpha: np.ndarray, mask: np.ndarray) -> float:
    """Mean distance in pixels between a rendered silhouette ``alpha`` (H, W) and ``mask``
    (H, W) bool: the area where they disagree, Σ|alpha − mask|, over the length of the
    mask's boundary. The length comes from the count of boundary pixels (those with a
    4-neighbour outside): such an 8-connected curve has on average 2√2/π pixels per unit
    length over all directions."""
    m = np.asarray(mask, dtype=bool)
    p = np.pad(m, 1, constant_values=False)
    inner = p[:-2, 1:-1] & p[2:, 1:-1] & p[1:-1, :-2] & p[1:-1, 2:]
    length = max(float((m & ~inner).sum()) * np.pi / (2 * np.sqrt(2)), 1.0)
    return float(np.abs(np.asarray(alpha, dtype=np.float64) - m).sum() / length)


def initial_silhouette_error(pseudo: dict[int, dict[str, np.ndarray]], masks: dict) -> float | None:
    """Median over the views with a mask of :func:`silhouette_error_px` of the pseudo-GT
    alpha: the initial mesh's error in pixels as its silhouettes show it (None: no mask)."""
    errs = [
        silhouette_error_px(pseudo[i]["alpha"], m)
        for i, m in masks.items()
        if m is not None and i in pseudo
    ]
    return float(np.median(errs)) if errs else None


def pseudo_gt_trust(error_px: float | None, half_px: float) -> float:
    """Weight factor 1 / (1 + (e / ``half_px``)²) of a pseudo-GT term for an initial mesh
    with silhouette error e = ``error_px`` (:func:`initial_silhouette_error`).

    The pseudo-GT depth and normal maps are the initial mesh's own, so they are worth as
    much as that mesh is accurate: near 1 for a mesh whose silhouettes match to a fraction
    of a pixel, small for a coarse one, whose maps would otherwise hold the surface at its
    errors. 1 when e is None (no masks) or ``half_px`` <= 0.
    """
    if error_px is None or half_px <= 0:
        return 1.0
    return 1.0 / (1.0 + (error_px / half_px) ** 2)


def view_counts(
    renderer: MeshRenderer, capture, view_ids, mesh: Mesh
) -> tuple[np.ndarray, np.ndarray]:
    """Photo colours and view counts of ``mesh`` under the one visibility rule.

    The renderer must hold ``mesh`` (its occlusion test is
    :meth:`MeshRenderer.visibility`).

    Returns:
        colors: (V, 3) float64, NaN where no view in ``view_ids`` sees the vertex;
        seen: (V,) int64 number of those views that see each vertex.
    """
    ids = [int(i) for i in view_ids]
    views = [capture.views[i] for i in ids]

    def visible(k: int, idx: np.ndarray) -> np.ndarray:
        return renderer.visibility(ids[k])[idx]

    return photo_colors(
        mesh.positions,
        mesh.faces,
        [v.camera for v in views],
        [v.image for v in views],
        [v.mask for v in views],
        visible,
    )


def seen_counts(
    renderer: MeshRenderer, capture, view_ids, mesh: Mesh, visible: dict | None = None
) -> np.ndarray:
    """(V,) int64: how many of the views ``view_ids`` see each vertex of ``mesh`` (one
    visibility rule).

    Without ``visible`` it loads ``mesh`` into the renderer (primal only) and tests
    occlusion there; ``visible`` maps each view to the (V,) occlusion test of ``mesh``
    (:func:`mesh_visibility`, the renderer already holding ``mesh``), shared with the
    texture density of the same remesh call.
    """
    if visible is None:
        visible = mesh_visibility(renderer, mesh, view_ids)
    pos = np.asarray(mesh.positions, dtype=np.float64)
    nrm = vertex_normals(pos, mesh.faces)
    seen = np.zeros(mesh.V, dtype=np.int64)
    for i in (int(i) for i in view_ids):
        view, vis = capture.views[i], visible[i]
        idx, _, _ = view_weights(pos, nrm, view.camera, view.mask, lambda j, vis=vis: vis[j])
        seen[idx] += 1
    return seen


def mesh_visibility(renderer: MeshRenderer, mesh: Mesh, view_ids) -> dict[int, np.ndarray]:
    """Load ``mesh`` into the renderer (primal only) and return each view's (V,) bool
    occlusion test (:meth:`MeshRenderer.visibility`)."""
    grey = np.full((mesh.V, 3), 0.5)
    renderer.set_mesh(
        mesh.positions, mesh.faces, mesh.attrs.get("color", grey), requires_grad=False
    )
    return {int(i): renderer.visibility(int(i)) for i in view_ids}


def view_coverage(renderer: MeshRenderer, capture, view_ids, mesh: Mesh) -> tuple[np.ndarray, dict]:
    """:func:`seen_counts` plus a warning when some vertices are seen by no view: the
    photos cannot constrain their colours.

    Returns:
        seen: (V,) int64 view count per vertex;
        summary: :func:`mitremesh.render.photo_colors.coverage` of ``seen`` (JSON-ready).
    """
    seen = seen_counts(renderer, capture, view_ids, mesh)
    summary = coverage(seen)
    if summary["unseen"]:
        log.warning(
            "%d of %d vertices (%.1f%%) are seen by no training view and %.1f%% by fewer "
            "than two; the unseen ones keep their initial colours",
            summary["unseen"],
            mesh.V,
            100 * summary["unseen_fraction"],
            100 * summary["below_two_fraction"],
        )
    return seen, summary


def estimate_colors(renderer: MeshRenderer, capture, view_ids, mesh: Mesh) -> np.ndarray:
    """(V, 3) photo colours of ``mesh`` (held by the renderer) over the views ``view_ids``.

    Vertices seen by no view get the mean colour of the seen ones (grey when none is seen).
    """
    colors, seen = view_counts(renderer, capture, view_ids, mesh)
    return fill_unseen(colors, seen, None if seen.any() else 0.5)


def density_maps(capture, view_ids) -> dict[int, np.ndarray]:
    """TELC density map (H, W) of every view's photo (grayscale by :func:`to_gray`, masked)."""
    out = {}
    for i in view_ids:
        view = capture.views[int(i)]
        out[int(i)] = density_map(to_gray(view.image), view.mask)
    return out


def vertex_texture_density(
    renderer: MeshRenderer,
    capture,
    maps: dict[int, np.ndarray],
    positions: np.ndarray,
    normals: np.ndarray | None = None,
    visible: dict | None = None,
) -> np.ndarray:
    """(V, 1) TELC density f ∈ [0, 1] of the renderer's current mesh (vertices ``positions``,
    unit ``normals`` for the foreshortening correction of :func:`vertex_density`;
    ``visible``: each view's occlusion test when the caller has it, see
    :func:`mesh_visibility`)."""
    ids = sorted(maps)
    cams = [capture.views[i].camera for i in ids]
    vis = [renderer.visibility(i) if visible is None else visible[i] for i in ids]
    f = vertex_density(positions, cams, [maps[i] for i in ids], vis, normals=normals)
    return np.asarray(f, dtype=np.float64).reshape(-1, 1)
