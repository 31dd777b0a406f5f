"""Transfer per-point materials (R3DG cloud or bound Gaussians) onto mesh vertices.

Two paths (DESIGN §10):

- **binding**: the cloud has one point per vertex at the vertex positions (our bound
  Gaussians, one per vertex, possibly reordered): values are copied one-to-one.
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
        method: "binding" (one-to-one) or "knn".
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


def _binding_order(positions: np.ndarray, cloud: MaterialCloud, tol: float) -> np.ndarray | None:
    """(V,) index of the cloud point bound to each vertex, or None if there is no binding."""
    if len(cloud) != len(positions):
        return None
    if np.abs(cloud.positions - positions).max() <= tol:
        return np.arange(len(positions))
    dist, idx = cKDTree(cloud.positions).query(positions, k=1)
    if dist.max() <= tol and len(np.unique(idx)) == len(positions):
        return idx
    return None


def transfer_materials(
    mesh: Mesh,
    cloud: MaterialCloud,
    k: int = 8,
    normal_cos: float = 0.5,
    binding_tol: float = 1e-5,
) -> tuple[Mesh, TransferReport]:
    """Per-vertex ``base_color`` (V,3), ``roughness`` (V,1), ``metallic`` (V,1) from a cloud.

    Args:
        mesh: target mesh (its other attributes are kept).
        cloud: activated materials (see :mod:`mitremesh.relight.r3dg`).
        k: neighbours of the k-NN path.
        normal_cos: minimum cosine between a point's normal and the vertex normal for the
            point to contribute (ignored when the cloud has no normals).
        binding_tol: maximum vertex-to-point distance of the one-to-one path, in units of
            the bounding-box diagonal.

    Returns:
        (mesh copy with the three attributes, report).
    """
    if len(cloud) == 0:
        raise ValueError(f"transfer_materials: material cloud {cloud.source!r} is empty")
    if k < 1:
        raise ValueError(f"transfer_materials: k must be >= 1, got {k}")
    diag = max(bbox_diagonal(mesh.positions), 1e-12)
    values = np.concatenate([cloud.base_color, cloud.roughness, cloud.metallic], axis=1)
    out = mesh.copy()
    order = _binding_order(mesh.positions, cloud, binding_tol * diag)
    if order is not None:
        vals = values[order]
        report = TransferReport(
            "binding",
            float(np.linalg.norm(cloud.positions[order] - mesh.positions, axis=1).mean() / diag),
        )
    else:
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
        report = TransferReport(
            "knn", float(dist[:, 0].mean() / diag), float(fallback.mean()), rejected
        )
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
