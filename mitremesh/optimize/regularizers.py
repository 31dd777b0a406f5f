"""Mesh regularizers with analytic gradients w.r.t. vertex positions (DESIGN §7)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..geometry import scatter_add, uniform_laplacian, unique_edges


def laplacian_loss(positions: np.ndarray, lap: sp.csr_matrix, scale: float = 1.0):
    """mean_i ‖(L v)_i‖² / scale² and its gradient (V, 3).

    Args:
        positions: (V, 3). lap: (V, V) uniform Laplacian (geometry.uniform_laplacian).
        scale: a length (e.g. the mean edge length) that makes the loss scale-free.
    """
    n = max(positions.shape[0], 1)
    lv = lap @ positions
    value = float((lv * lv).sum() / (n * scale**2))
    grad = (2.0 / (n * scale**2)) * (lap.T @ lv)
    return value, grad


def face_adjacency_mean(faces: np.ndarray) -> sp.csr_matrix:
    """(F, F) row-normalized face adjacency over shared edges (rows of isolated faces = 0)."""
    _, fe = unique_edges(faces)
    e = fe.ravel()  # (3F,) edge id of each face side
    order = np.argsort(e, kind="stable")
    es, fs = e[order], order // 3
    pair = es[1:] == es[:-1]  # consecutive sides sharing an edge (manifold: 2 per edge)
    a, b = fs[:-1][pair], fs[1:][pair]
    nf = len(faces)
    i, j = np.concatenate([a, b]), np.concatenate([b, a])
    deg = np.bincount(i, minlength=nf).astype(np.float64)
    w = 1.0 / np.maximum(deg[i], 1)
    return sp.csr_matrix((w, (i, j)), shape=(nf, nf))


def normal_consistency_loss(positions: np.ndarray, faces: np.ndarray, adj_mean: sp.csr_matrix):
    """mean_f ‖N_f − N̄_f‖² (N̄_f: mean unit normal of the edge-adjacent faces), gradient (V, 3)."""
    v0, v1, v2 = (positions[faces[:, i]] for i in range(3))
    e1, e2 = v1 - v0, v2 - v0
    c = np.cross(e1, e2)
    norm = np.linalg.norm(c, axis=1, keepdims=True)
    # zero-area faces have no normal: they take no part (no 1/0 gradient through them)
    live = norm > 1e-12 * max(float((e1 * e1).sum(axis=1).mean()), 1e-300)
    norm = np.where(live, norm, 1.0)
    n = np.where(live, c / norm, 0.0)
    m = sp.identity(len(faces), format="csr") - adj_mean
    r = m @ n  # (F, 3) residual N_f - mean of neighbours
    nf = max(len(faces), 1)
    value = float((r * r).sum() / nf)
    gn = (2.0 / nf) * (m.T @ r)
    gc = np.where(live, (gn - n * (gn * n).sum(axis=1, keepdims=True)) / norm, 0.0)
    g1 = np.cross(e2, gc)
    g2 = np.cross(gc, e1)
    idx = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    grad = scatter_add(idx, np.concatenate([g1, g2, -(g1 + g2)]), len(positions))
    return value, grad


class Regularizer:
    """Caches the topology-dependent matrices; rebuild after every remesh."""

    def __init__(self, num_vertices: int, faces: np.ndarray):
        self.faces = faces
        self.edges, _ = unique_edges(faces)  # (E, 2)
        self.lap = uniform_laplacian(num_vertices, faces)
        self.adj_mean = face_adjacency_mean(faces)

    def mean_edge_length(self, positions: np.ndarray) -> float:
        e = self.edges
        return float(np.linalg.norm(positions[e[:, 0]] - positions[e[:, 1]], axis=1).mean())

    def __call__(self, positions: np.ndarray, scale: float, w_nc: float = 1.0):
        """Sum of the Laplacian and (weighted) normal-consistency losses, and gradient."""
        v1, g1 = laplacian_loss(positions, self.lap, scale)
        if w_nc <= 0:
            return v1, g1, {"laplacian": v1, "normal_consistency": 0.0}
        v2, g2 = normal_consistency_loss(positions, self.faces, self.adj_mean)
        return v1 + w_nc * v2, g1 + w_nc * g2, {"laplacian": v1, "normal_consistency": v2}


__all__ = [
    "Regularizer",
    "face_adjacency_mean",
    "laplacian_loss",
    "normal_consistency_loss",
]
