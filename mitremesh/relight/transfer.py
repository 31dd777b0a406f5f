"""Transfer per-point materials (R3DG cloud or bound Gaussians) onto mesh vertices.

Three paths (DESIGN §10), chosen by ``mode`` ("auto" picks the first that applies):

- **binding**: the cloud has one point per vertex at the vertex positions (our bound
  Gaussians, one per vertex, possibly reordered): values are copied one-to-one.
- **index**: the cloud has one point per vertex in vertex order but the points moved (an
  R3DG model trained from the Gaussians of ``mitremesh bind`` without densification keeps
  their count and order while optimizing their positions): point ``i`` goes to vertex ``i``.
  "auto" takes this path when the counts match and the median distance between point ``i``
  and vertex ``i`` is at most ``index_tol`` of the bounding-box diagonal (an unrelated cloud
  of the same size pairs points a sizeable fraction of the diagonal away).
- **k-NN**: otherwise each vertex takes an inverse-distance-weighted mean of its k nearest
  points (scipy cKDTree) whose normals agree with the vertex normal
  (cos >= ``normal_cos``); a vertex whose k neighbours all disagree falls back to the
  plain inverse-distance mean of all k, and is counted in the report.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import bbox_diagonal, vertex_normals
from ..mesh import Mesh
from .r3dg import MaterialCloud

log = logging.getLogger(__name__)

MATERIAL_ATTRS = ("base_color", "roughness", "metallic")


@dataclass
class TransferReport:
    """What :func:`transfer_materials` did.

    Attributes:
        method: "binding" (one-to-one at the vertices), "index" (one-to-one by index, moved
            points) or "knn".
        mean_distance: mean distance from a vertex to its nearest cloud point, in units of
            the mesh's bounding-box diagonal.
        fallback_fraction: fraction of vertices whose k neighbours all failed the normal
            test (k-NN only).
        rejected_fraction: fraction of (vertex, neighbour) pairs rejected by the normal test.
    """

    method: str
    mean_distance: float
    fallback_fraction: float = 0.0
    rejected_fraction: float = 0.0


MODES = ("auto", "index", "knn")


def _one_to_one(
    positions: np.ndarray, cloud: MaterialCloud, tol: float, index_tol: float, mode: str
) -> tuple[np.ndarray, str] | None:
    """((V,) cloud index per vertex, method) of a one-to-one transfer, or None for k-NN."""
    if mode == "knn":
        return None
    if len(cloud) != len(positions):
        if mode == "index":
            raise ValueError(
                f"transfer_materials: mode 'index' needs one point per vertex; {cloud.source!r} "
                f"has {len(cloud)} points for {len(positions)} vertices"
            )
        return None
    ident = np.arange(len(positions))
    d_index = np.linalg.norm(cloud.positions - positions, axis=1)  # (V,)
    if d_index.max() <= tol:
        return ident, "binding"
    if mode == "index":
        return ident, "index"
    dist, idx = cKDTree(cloud.positions).query(positions, k=1)
    if dist.max() <= tol and len(np.unique(idx)) == len(positions):
        return idx, "binding"
    if np.median(d_index) <= index_tol:
        return ident, "index"
    return None


def _knn(mesh: Mesh, cloud: MaterialCloud, values: np.ndarray, k: int, normal_cos: float):
    """(V, C) inverse-distance-weighted values of the normal-agreeing k nearest points."""
    diag = max(bbox_diagonal(mesh.positions), 1e-12)
    k = min(k, len(cloud))
    dist, idx = cKDTree(cloud.positions).query(mesh.positions, k=k)
    dist, idx = dist.reshape(mesh.V, k), idx.reshape(mesh.V, k)  # (V, k)
    w = 1.0 / (dist + 1e-6 * diag)
    fallback = np.zeros(mesh.V, dtype=bool)
    rejected = 0.0
    if cloud.normals is not None:
        vn = vertex_normals(mesh.positions, mesh.faces)  # (V, 3)
        cos = np.einsum("vc,vkc->vk", vn, cloud.normals[idx])  # (V, k)
        agree = cos >= normal_cos
        rejected = float(1.0 - agree.mean())
        fallback = ~agree.any(axis=1)
        w = np.where(agree | fallback[:, None], w, 0.0)
    w /= w.sum(axis=1, keepdims=True)
    vals = np.einsum("vk,vkc->vc", w, values[idx])
    return vals, TransferReport(
        "knn", float(dist[:, 0].mean() / diag), float(fallback.mean()), rejected
    )


def transfer_materials(
    mesh: Mesh,
    cloud: MaterialCloud,
    k: int = 8,
    normal_cos: float = 0.5,
    binding_tol: float = 1e-5,
    mode: str = "auto",
    index_tol: float = 0.05,
) -> tuple[Mesh, TransferReport]:
    """Per-vertex ``base_color`` (V,3), ``roughness`` (V,1), ``metallic`` (V,1) from a cloud.

    Args:
        mesh: target mesh (its other attributes are kept).
        cloud: activated materials (see :mod:`mitremesh.relight.r3dg`).
        k: neighbours of the k-NN path.
        normal_cos: minimum cosine between a point's normal and the vertex normal for the
            point to contribute (ignored when the cloud has no normals).
        binding_tol: maximum vertex-to-point distance of the binding path, in units of
            the bounding-box diagonal.
        mode: "auto" (binding, index or k-NN, see the module doc), "index" (one-to-one by
            index; the counts must match) or "knn".
        index_tol: largest median distance of point i to vertex i (fraction of the
            diagonal) for which "auto" transfers by index.

    Returns:
        (mesh copy with the three attributes, report).
    """
    if len(cloud) == 0:
        raise ValueError(f"transfer_materials: material cloud {cloud.source!r} is empty")
    if k < 1:
        raise ValueError(f"transfer_materials: k must be >= 1, got {k}")
    if mode not in MODES:
        raise ValueError(f"transfer_materials: mode must be one of {MODES}, got {mode!r}")
    diag = max(bbox_diagonal(mesh.positions), 1e-12)
    values = np.concatenate([cloud.base_color, cloud.roughness, cloud.metallic], axis=1)
    out = mesh.copy()
    one = _one_to_one(mesh.positions, cloud, binding_tol * diag, index_tol * diag, mode)
    if one is not None:
        order, method = one
        vals = values[order]
        dist = np.linalg.norm(cloud.positions[order] - mesh.positions, axis=1)
        report = TransferReport(method, float(dist.mean() / diag))
    else:
        vals, report = _knn(mesh, cloud, values, k, normal_cos)
    out.set_attr("base_color", np.clip(vals[:, 0:3], 0, 1))
    out.set_attr("roughness", np.clip(vals[:, 3:4], 0, 1))
    out.set_attr("metallic", np.clip(vals[:, 4:5], 0, 1))
    log.info(
        "materials from %s -> %d vertices by %s (mean distance %.2e of the diagonal%s)",
        cloud.source,
        mesh.V,
        report.method,
        report.mean_distance,
        f", {100 * report.fallback_fraction:.1f}% without agreeing normals"
        if report.method == "knn"
        else "",
    )
    return out, report
