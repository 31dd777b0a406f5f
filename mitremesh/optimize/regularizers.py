"""Mesh regularizers with analytic gradients w.r.t. vertex positions (DESIGN §7)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..geometry import uniform_laplacian, unique_edges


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
    edges, fe = unique_edges(faces)
    f_idx = np.repeat(np.arange(len(faces)), 3)
    e_idx = fe.ravel()
    inc = sp.coo_matrix((np.ones(len(e_idx)), (f_idx, e_idx)), shape=(len(faces), len(edges)))
    inc = inc.tocsr()
    adj = (inc @ inc.T).tocsr()
    adj.setdiag(0)
    adj.eliminate_zeros()
    adj.data[:] = 1.0
    deg = np.asarray(adj.sum(axis=1)).ravel()
    return (sp.diags(np.where(deg > 0, 1.0 / np.maximum(deg, 1), 0.0)) @ adj).tocsr()


def normal_consistency_loss(positions: np.ndarray, faces: np.ndarray, adj_mean: sp.csr_matrix):
    """mean_f ‖N_f − N̄_f‖² (N̄_f: mean unit normal of the edge-adjacent faces), gradient (V, 3)."""
    v0, v1, v2 = (positions[faces[:, i]] for i in range(3))
    e1, e2 = v1 - v0, v2 - v0
    c = np.cross(e1, e2)
    norm = np.maximum(np.linalg.norm(c, axis=1, keepdims=True), 1e-20)
    n = c / norm
    m = sp.identity(len(faces), format="csr") - adj_mean
    r = m @ n  # (F, 3) residual N_f - mean of neighbours
    nf = max(len(faces), 1)
    value = float((r * r).sum() / nf)
    gn = (2.0 / nf) * (m.T @ r)
    gc = (gn - n * (gn * n).sum(axis=1, keepdims=True)) / norm  # through the normalization
    g1 = np.cross(e2, gc)
    g2 = np.cross(gc, e1)
    grad = np.zeros_like(positions)
    np.add.at(grad, faces[:, 1], g1)
    np.add.at(grad, faces[:, 2], g2)
    np.add.at(grad, faces[:, 0], -(g1 + g2))
    return value, grad


class Regularizer:
    """Caches the topology-dependent matrices; rebuild after every remesh."""

    def __init__(self, num_vertices: int, faces: np.ndarray):
        self.faces = faces
        self.lap = uniform_laplacian(num_vertices, faces)
        self.adj_mean = face_adjacency_mean(faces)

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
