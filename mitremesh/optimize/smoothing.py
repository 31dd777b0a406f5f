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
import scipy.sparse.linalg as spla

from ..geometry import adjacency, csr_rows, with_diagonal
from .jit_csr import JitCSR, download, jit_types, upload


class LaplacianSmoother:
    """Solves (I + λL) x = b for (V, k) right-hand sides.

    Args:
        num_vertices: V.
        faces: (F, 3) int faces of the current topology.
        lam: λ ≥ 0 (0 = identity).
        tol: relative residual at which CG stops (per column). The default 0.1 leaves a
            relative error of about 3 % in a smoothed step (band at 57k vertices: 14
            iterations; 3e-2 took 20, 1e-3 32); 24 views 128², 150 steps gave the same
            Chamfer with 0.1 as with 3e-2 (band 0.00540, cup 0.0142).
        maxiter: CG iterations at most.
        normals: (V, 3) unit vertex normals; given, each edge's weight is
            max(0, n_i·n_j)^normal_power, so that opposite sides of a thin wall or a rim,
            which are near in the graph but face away from each other, are not averaged.
        normal_power: exponent of that weight.
        dtype: precision of the CG iterations. float32 (the default) halves the memory
            traffic, which sets the cost, and suits the default tolerance; a tolerance
            below ~1e-5 needs float64.
        adj: the (V, V) 0/1 vertex adjacency of ``faces``
            (:func:`~mitremesh.geometry.adjacency`) when the caller has it already.
    """

    def __init__(
        self,
        num_vertices: int,
        faces: np.ndarray,
        lam: float,
        tol: float = 1e-1,
        maxiter: int = 80,
        normals: np.ndarray | None = None,
        normal_power: float = 4.0,
        dtype: type = np.float32,
        adj: sp.csr_matrix | None = None,
    ):
        if lam < 0:
            raise ValueError(f"LaplacianSmoother: lam must be >= 0, got {lam}")
        self.lam = float(lam)
        self.tol = float(tol)
        self.maxiter = int(maxiter)
        adj = (adjacency(num_vertices, faces) if adj is None else adj).tocsr()
        rows = csr_rows(adj)
        if normals is None:
            w = np.ones(adj.nnz)
        else:  # feature-aware: no smoothing across creases, rims and thin walls
            n = np.ascontiguousarray(np.asarray(normals, dtype=np.float64).T)  # (3, V)
            cos = sum(np.take(n[k], rows) * np.take(n[k], adj.indices) for k in range(3))
            w = np.power(np.clip(cos, 0.0, 1.0), normal_power)
        self._adj, self._w = adj, w
        deg = np.bincount(rows, weights=w, minlength=num_vertices)  # weighted degrees
        self._deg = deg
        # CG runs on the Jacobi-scaled system S A S y = S b (x = S y, S = diag(A)^-1/2):
        # unit diagonal, so no preconditioner product per iteration.
        self.scale = 1.0 / np.sqrt(1.0 + lam * deg)  # (V,)
        self.dtype = np.dtype(dtype).type
        off = (-lam * w) * np.take(self.scale, rows) * np.take(self.scale, adj.indices)
        self._off = sp.csr_matrix((off, adj.indices, adj.indptr), shape=adj.shape)
        self._jit = None  # (types, JitCSR of the off-diagonal part, scale) on first solve
        self.iterations = 0  # of the last solve

    @property
    def matrix(self) -> sp.csr_matrix:
        """The (V, V) SPD system I + λL of the weighted graph Laplacian L (for checks)."""
        return with_diagonal(self._adj, -self.lam * self._w, 1.0 + self.lam * self._deg)

    def _operator(self):
        if self._jit is None:
            types = jit_types(self.dtype)
            scale = upload(types[1], self.scale, self.dtype)
            self._jit = (types, JitCSR(self._off, types), scale)
        return self._jit

    def solve(
        self, b: np.ndarray, tol: float | None = None, x0: np.ndarray | None = None
    ) -> np.ndarray:
        """x (V, k) with (I + λL) x = b (V, k), to the relative tolerance ``tol`` (default:
        the smoother's).

        The tolerance is on the Jacobi-scaled residual of each column; the start is ``x0``
        (V, k) when given (warm start: the solution of a nearby right-hand side, e.g. the
        previous step's) and else the Jacobi solution D⁻¹b, exact where the field is
        locally constant. The iterations run on Dr.Jit, one array per column (each
        iteration's element-wise work fused into the kernels of the sparse product and
        the dot products; 307k vertices, 7 iterations: 35 -> 32 ms against numpy, 2
        iterations 21 -> 13 ms), and stop when every column's residual is below the
        tolerance.
        """
        import drjit as dr

        b = np.asarray(b, dtype=np.float64)
        if self.lam == 0:
            return b.copy()
        (_, Float, _), off, scale = self._operator()
        k = b.shape[1]
        rhs = [upload(Float, b[:, i], self.dtype) * scale for i in range(k)]  # scaled
        if x0 is None:
            y = [Float(c) for c in rhs]  # the scaled Jacobi start
        else:  # x = S y
            x0 = np.asarray(x0)
            y = [upload(Float, x0[:, i], self.dtype) / scale for i in range(k)]

        def apply(v):  # the scaled system: unit diagonal plus the off-diagonal part
            return [a + c for a, c in zip(v, off(v))]

        def dots(u, v):
            return [dr.sum(a * c) for a, c in zip(u, v)]

        r = [a - c for a, c in zip(rhs, apply(y))]
        dr.eval(r, y)
        p = list(r)
        rr = dots(r, r)
        tol = self.tol if tol is None else tol
        stop = [tol * tol * d for d in dots(rhs, rhs)]
        it = 0
        while it < self.maxiter and any((a > s)[0] for a, s in zip(rr, stop)):
            it += 1
            ap = apply(p)
            dr.eval(ap)
            alpha = [a / dr.select(q > 0, q, 1.0) for a, q in zip(rr, dots(p, ap))]
            y = [v + a * q for v, a, q in zip(y, alpha, p)]
            r = [v - a * q for v, a, q in zip(r, alpha, ap)]
            dr.eval(y, r)
            rr_new = dots(r, r)
            p = [v + (n / dr.select(o > 0, o, 1.0)) * q for v, n, o, q in zip(r, rr_new, rr, p)]
            dr.eval(p)
            rr = rr_new
        self.iterations = it
        return download([v * scale for v in y])


class HarmonicExtension:
    """Steps of the vertices no view constrains, interpolated from their neighbours' steps.

    Where no training view sees the surface, the only forces on a vertex are the
    regularizers and what the smoothing leaks from seen neighbours; the per-vertex step
    normalization turns them into steps of the usual size, and the unseen part drifts
    (the TSDF bowl closing the cup's cavity moved ~0.02 further from the floor from step
    150 to 300), while holding those vertices still turns them into spikes among moving
    neighbours. The harmonic extension moves them with the seen surface instead: their
    step solves the graph Laplace equation L_ff s_f = A_fs s_s with the seen vertices' steps
    as the boundary condition, a smooth interpolation of the motion around them. A
    connected region with no seen vertex stays where it is.

    Args:
        num_vertices: V.
        faces: (F, 3) int faces of the current topology.
        free: (V,) bool, True for the vertices whose step is replaced.
        adj: the (V, V) vertex adjacency of ``faces`` when the caller has it already.
    """

    #: diagonal shift of L_ff (degrees are >= 1): makes regions without a seen neighbour
    #: non-singular (their step is 0) and leaves the others' steps within ~1e-7 relative.
    SHIFT = 1e-8

    def __init__(
        self,
        num_vertices: int,
        faces: np.ndarray,
        free: np.ndarray,
        adj: sp.csr_matrix | None = None,
    ):
        free = np.asarray(free, dtype=bool)
        if free.shape != (num_vertices,):
            raise ValueError(
                f"HarmonicExtension: free must have shape ({num_vertices},), got {free.shape}"
            )
        self.free = np.flatnonzero(free)
        self.fixed = np.flatnonzero(~free)
        self._solve = None
        if len(self.free) == 0:
            return
        adj = (adjacency(num_vertices, faces) if adj is None else adj).tocsr()
        deg = np.asarray(adj.sum(axis=1)).ravel()
        a_ff = adj[self.free][:, self.free]
        self.coupling = adj[self.free][:, self.fixed].tocsr()  # A_fs
        l_ff = sp.diags(deg[self.free] + self.SHIFT) - a_ff
        self._solve = spla.factorized(l_ff.tocsc())

    def __call__(self, step: np.ndarray) -> np.ndarray:
        """``step`` (V, k) with the free rows replaced by the extension of the others."""
        if self._solve is None:
            return step
        out = np.array(step, dtype=np.float64, copy=True)
        rhs = self.coupling @ out[self.fixed]
        out[self.free] = np.column_stack([self._solve(rhs[:, c]) for c in range(out.shape[1])])
        return out
