"""(I + λL)⁻¹ smoothing of position updates: the preconditioner of Nicolet et al. 2021.

``L = D − A`` is the combinatorial (graph) Laplacian of the current topology; applying
(I + λL)⁻¹ to a per-vertex field removes its high-frequency part, which in a noisy Monte
Carlo position gradient is mostly noise, while keeping the smooth part that moves the
surface. λ is unitless (about the squared smoothing radius in edges), so it does not depend
on the scene's size. The system is symmetric positive definite and well conditioned
(κ ≤ 1 + λ·2·max valence), so a Jacobi-preconditioned conjugate gradient solves it in a few
dozen sparse products, with no factorization to redo after remeshing.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..geometry import adjacency


class LaplacianSmoother:
    """Solves (I + λL) x = b for (V, k) right-hand sides.

    Args:
        num_vertices: V.
        faces: (F, 3) int faces of the current topology.
        lam: λ ≥ 0 (0 = identity).
        tol: relative residual at which CG stops (per column).
        maxiter: CG iterations at most.
        normals: (V, 3) unit vertex normals; given, each edge's weight is
            max(0, n_i·n_j)^normal_power, so that opposite sides of a thin wall or a rim,
            which are near in the graph but face away from each other, are not averaged.
        normal_power: exponent of that weight.
    """

    def __init__(
        self,
        num_vertices: int,
        faces: np.ndarray,
        lam: float,
        tol: float = 1e-3,
        maxiter: int = 80,
        normals: np.ndarray | None = None,
        normal_power: float = 4.0,
    ):
        if lam < 0:
            raise ValueError(f"LaplacianSmoother: lam must be >= 0, got {lam}")
        self.lam = float(lam)
        self.tol = float(tol)
        self.maxiter = int(maxiter)
        adj = adjacency(num_vertices, faces).tocoo()
        if normals is None:
            w = np.ones(len(adj.data))
        else:  # feature-aware: no smoothing across creases, rims and thin walls
            cos = np.einsum("ij,ij->i", normals[adj.row], normals[adj.col])
            w = np.clip(cos, 0.0, 1.0) ** normal_power
        adj = sp.csr_matrix((w, (adj.row, adj.col)), shape=adj.shape)
        deg = np.asarray(adj.sum(axis=1)).ravel()
        self.matrix = (sp.diags(1.0 + lam * deg) - lam * adj).tocsr()  # (V, V) SPD
        self.inv_diag = 1.0 / (1.0 + lam * deg)  # (V,) Jacobi preconditioner
        self.iterations = 0  # of the last solve

    def solve(self, b: np.ndarray) -> np.ndarray:
        """x (V, k) with (I + λL) x = b (V, k), to the relative tolerance ``tol``."""
        b = np.asarray(b, dtype=np.float64)
        if self.lam == 0:
            return b.copy()
        a, minv = self.matrix, self.inv_diag[:, None]
        x = minv * b  # Jacobi start: exact where the field is locally constant
        r = b - a @ x
        z = minv * r
        p = z.copy()
        rz = (r * z).sum(axis=0)
        stop = (self.tol * np.linalg.norm(b, axis=0)) ** 2
        it = 0
        while it < self.maxiter and ((r * r).sum(axis=0) > stop).any():
            it += 1
            ap = a @ p
            pap = (p * ap).sum(axis=0)
            alpha = rz / np.where(pap > 0, pap, 1.0)
            x += alpha * p
            r -= alpha * ap
            z = minv * r
            rz_new = (r * z).sum(axis=0)
            p = z + (rz_new / np.where(rz > 0, rz, 1.0)) * p
            rz = rz_new
        self.iterations = it
        return x
