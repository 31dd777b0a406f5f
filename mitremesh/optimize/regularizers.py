"""Mesh regularizers with analytic gradients w.r.t. vertex positions (DESIGN §7)."""

from __future__ import annotations

import functools

import numpy as np
import scipy.sparse as sp

from ..geometry import (
    EdgeTable,
    adjacency,
    column_means,
    edge_table,
    row_products,
    scatter_add,
    uniform_laplacian,
    unique_edges,
)
from .jit_csr import JitCSR, download, jit_types, opaque, upload


def laplacian_loss(positions: np.ndarray, lap: sp.csr_matrix, scale: float = 1.0):
    """mean_i ‖(L v)_i‖² / scale² and its gradient (V, 3): the numpy reference of
    :class:`Regularizer`'s Laplacian term.

    Args:
        positions: (V, 3). lap: (V, V) uniform Laplacian (geometry.uniform_laplacian).
        scale: a length (e.g. the mean edge length) that makes the loss scale-free.
    """
    p = np.ascontiguousarray(positions.T)  # (3, V), one row per axis
    n = max(p.shape[1], 1)
    lv = row_products(lap, p)
    value = float((lv * lv).sum(dtype=np.float64) / (n * scale**2))
    grad = row_products(lap.T.tocsr(), lv)
    grad *= 2.0 / (n * scale**2)
    return value, np.ascontiguousarray(grad.T)


def face_links(faces: np.ndarray, table: EdgeTable | None = None) -> sp.csr_matrix:
    """(F, F) symmetric count of the edges each pair of faces shares (0 on the diagonal).

    ``table``: the :func:`~mitremesh.geometry.edge_table` of ``faces`` when the caller has
    it already; on a manifold mesh its half-edge pairs give the adjacency without a sort.
    An edge of more than two faces links its faces in a chain.
    """
    if table is not None and int(table.count.max(initial=0)) <= 2:
        two = table.halves[table.count == 2]
        a, b = two[:, 0] // 3, two[:, 1] // 3
    else:
        fe = unique_edges(faces)[1] if table is None else table.face_edges
        e = fe.ravel()  # (3F,) edge id of each face side
        order = np.argsort(e, kind="stable")
        es, fs = e[order], order // 3
        pair = es[1:] == es[:-1]  # consecutive sides sharing an edge
        a, b = fs[:-1][pair], fs[1:][pair]
    nf = len(faces)
    i, j = np.concatenate([a, b]), np.concatenate([b, a])
    return sp.csr_matrix((np.ones(len(i)), (i, j)), shape=(nf, nf))


def face_adjacency_mean(faces: np.ndarray, table: EdgeTable | None = None) -> sp.csr_matrix:
    """(F, F) row-normalized face adjacency over shared edges (rows of isolated faces = 0):
    :func:`face_links` divided by each face's number of links."""
    links = face_links(faces, table)
    deg = np.asarray(links.sum(axis=1)).ravel()
    links.data /= np.repeat(np.maximum(deg, 1), np.diff(links.indptr))
    return links


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of the columns of (3, N) arrays (one row per coordinate)."""
    return np.stack(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def normal_consistency_loss(positions: np.ndarray, faces: np.ndarray, adj_mean: sp.csr_matrix):
    """mean_f ‖N_f − N̄_f‖² (N̄_f: mean unit normal of the edge-adjacent faces), gradient
    (V, 3): the numpy reference of :class:`Regularizer`'s normal-consistency term
    (``adj_mean``: :func:`face_adjacency_mean`). The work runs on (3, F) arrays, one row
    per coordinate."""
    p = np.ascontiguousarray(positions.T)
    f0, f1, f2 = np.ascontiguousarray(faces.T)
    v0 = np.take(p, f0, axis=1)  # (np.take: 5x faster than p[:, f0] for this shape)
    e1, e2 = np.take(p, f1, axis=1) - v0, np.take(p, f2, axis=1) - v0
    c = _cross(e1, e2)
    norm = np.sqrt((c * c).sum(axis=0))  # (F,)
    # zero-area faces have no normal: they take no part (no 1/0 gradient through them)
    live = norm > 1e-12 * max(float((e1 * e1).sum() / max(e1.shape[1], 1)), 1e-300)
    norm = np.where(live, norm, 1.0)
    n = np.where(live, c / norm, 0.0)
    r = n - row_products(adj_mean, n)  # (3, F) residual N_f - mean of neighbours
    nf = max(len(faces), 1)
    value = float((r * r).sum() / nf)
    gn = (2.0 / nf) * (r - row_products(adj_mean.T.tocsr(), r))
    gn -= n * (gn * n).sum(axis=0)  # through the normalization
    gn /= norm
    gn *= live  # dead faces: n = 0 above, and no gradient through them
    g1 = _cross(e2, gn)
    g2 = _cross(gn, e1)
    corners = np.concatenate([g1, g2, -(g1 + g2)], axis=1)  # (3, 3F)
    idx = np.concatenate([f1, f2, f0])
    return value, scatter_add(idx, corners.T, p.shape[1])


class Regularizer:
    """The Laplacian and normal-consistency losses of one topology, on Dr.Jit.

    Builds the topology's operators once (rebuild after every remesh) and evaluates both
    losses and their analytic gradients in ``dtype`` (float32 by default) on the
    positions taken relative to their centroid. The terms are those of
    :func:`laplacian_loss` and :func:`normal_consistency_loss` (the numpy reference the
    tests compare with), but Dr.Jit fuses the element-wise passes between the sparse
    products into a few kernels on every core: 307k vertices, one call 45 -> 22 ms in
    isolation, 62-74 -> 28 ms inside a refinement step (where the renders leave the
    caches cold).
    Values and gradients are returned as float64.

    Args:
        num_vertices: V. faces: (F, 3) int.
        table: the :func:`~mitremesh.geometry.edge_table` of ``faces`` when the caller has
            it already (one table serves every topology-dependent operator of a step).
        dtype: float32 or float64 (for finite-difference checks).
        adj: the (V, V) 0/1 vertex adjacency of ``faces`` when the caller has it.
    """

    def __init__(
        self,
        num_vertices: int,
        faces: np.ndarray,
        table: EdgeTable | None = None,
        dtype: type = np.float32,
        adj: sp.csr_matrix | None = None,
    ):
        faces = np.asarray(faces, dtype=np.int64)
        self.faces = faces
        self.dtype = np.dtype(dtype).type
        if table is None:
            table = edge_table(faces, num_vertices)
        self.edges = table.edges  # (E, 2)
        adj = adjacency(num_vertices, faces, self.edges) if adj is None else adj.tocsr()
        self._adj = adj
        types = jit_types(dtype)
        self._mod, self._Float, self._UInt = types
        Float, UInt = self._Float, self._UInt
        deg = np.diff(adj.indptr)
        self._vadj = JitCSR(adj, types, weighted=False)
        self._inv_deg = upload(Float, np.where(deg > 0, 1.0 / np.maximum(deg, 1), 0.0), dtype)
        self._has_ring = upload(Float, (deg > 0).astype(dtype), dtype)
        # The row-normalized face adjacency M = D_f^-1 A_f with A_f symmetric: M n is
        # (A_f n) / deg_f and M^T r is A_f (r / deg_f), so one pattern serves both.
        links = face_links(faces, table)
        fdeg = np.asarray(links.sum(axis=1)).ravel()
        self._fadj = JitCSR(links, types)
        self._inv_fdeg = upload(Float, np.where(fdeg > 0, 1.0 / np.maximum(fdeg, 1), 0.0), dtype)
        # vertex -> its corners 3 f + k (face f, corner k)
        corners = sp.csr_matrix(
            (np.ones(faces.size), (faces.ravel(), np.arange(faces.size))),
            shape=(num_vertices, faces.size),
        )
        self._corners = JitCSR(corners, types, weighted=False)
        self._f = [upload(UInt, faces[:, k], np.uint32) for k in range(3)]
        self._e = [upload(UInt, self.edges[:, k], np.uint32) for k in range(2)]
        self.n_vertices, self.n_faces = int(num_vertices), len(faces)

    @functools.cached_property
    def lap(self) -> sp.csr_matrix:
        """The (V, V) uniform Laplacian I - D^-1 A in ``dtype`` (numpy: the optimizer's
        own ``w_lap`` term; built on first use, 37 ms at 307k vertices)."""
        lap = uniform_laplacian(self.n_vertices, self.faces, self.edges, adj=self._adj)
        return lap.astype(self.dtype)

    def __call__(self, positions: np.ndarray, scale: float | None = None, w_nc: float = 1.0):
        """Sum of the Laplacian and (weighted) normal-consistency losses, its gradient
        (V, 3) and the parts {"laplacian", "normal_consistency"}.

        ``scale`` makes the Laplacian term scale-free; None takes the mean edge length of
        ``positions`` (in ``dtype``, from the same coordinates).
        """
        import drjit as dr

        mod, Float = self._mod, self._Float
        Vec = mod.Array3f64 if self.dtype == np.float64 else mod.Array3f
        p = np.asarray(positions, dtype=np.float64)
        p = p - column_means(p)  # centred in float64, then cast (far-off scenes keep digits)
        x = Vec(*(upload(Float, p[:, k], self.dtype) for k in range(3)))
        n = max(self.n_vertices, 1)
        if scale is None:
            d = dr.gather(Vec, x, self._e[0]) - dr.gather(Vec, x, self._e[1])
            scale = dr.mean(dr.norm(d)) if len(self.edges) else opaque(Float, 1.0)
        else:
            scale = opaque(Float, float(scale))
        # Laplacian: L x = [deg > 0] x - (A x) / deg, L^T r = [deg > 0] r - A (r / deg)
        lx = self._has_ring * x - Vec(*self._vadj(list(x))) * self._inv_deg
        dr.eval(lx)
        c = 2.0 / (opaque(Float, float(n)) * scale * scale)
        v1 = dr.sum(dr.squared_norm(lx)) * (c * 0.5)
        g = (self._has_ring * lx - Vec(*self._vadj(list(lx * self._inv_deg)))) * c
        v2 = None
        if w_nc > 0:
            v2, g_nc = self._normal_consistency(x, Vec)
            g += opaque(Float, float(w_nc)) * g_nc
        dr.eval(g, v1, v2)
        grad = download(list(g))
        v1 = float(v1[0])
        v2 = 0.0 if v2 is None else float(v2[0])
        parts = {"laplacian": v1, "normal_consistency": v2}
        return v1 + w_nc * v2, grad, parts

    def _normal_consistency(self, x, Vec):
        """mean_f ||N_f - mean of its neighbours' N||^2 and its gradient (Vec of V)."""
        import drjit as dr

        Float = self._Float
        v0 = dr.gather(Vec, x, self._f[0])
        e1, e2 = dr.gather(Vec, x, self._f[1]) - v0, dr.gather(Vec, x, self._f[2]) - v0
        cr = dr.cross(e1, e2)
        norm = dr.norm(cr)
        # zero-area faces have no normal: they take no part (no 1/0 gradient through them)
        small = dr.maximum(dr.mean(dr.squared_norm(e1)), 1e-300) * 1e-12
        live = norm > small
        norm = dr.select(live, norm, 1.0)
        nrm = dr.select(live, cr / norm, 0.0)
        dr.eval(e1, e2, norm, nrm, live)
        r = nrm - Vec(*self._fadj(list(nrm))) * self._inv_fdeg
        dr.eval(r)
        inv_nf = 1.0 / opaque(Float, float(max(self.n_faces, 1)))
        value = dr.sum(dr.squared_norm(r)) * inv_nf
        gn = (2.0 * inv_nf) * (r - Vec(*self._fadj(list(r * self._inv_fdeg))))
        gn -= nrm * dr.dot(gn, nrm)  # through the normalization
        gn = dr.select(live, gn / norm, 0.0)
        dr.eval(gn)

        def corner(j, c):  # d(N_f)/d(corner k of f) applied to gn: e2 x gn, gn x e1, ...
            f = c // 3
            k = c - 3 * f
            a1, a2 = dr.gather(Vec, e1, f), dr.gather(Vec, e2, f)
            a = dr.select(k == 1, a2, dr.select(k == 2, -a1, a1 - a2))
            return list(dr.cross(a, dr.gather(Vec, gn, f)))

        return value, Vec(*self._corners.row_sums(corner, 3))


__all__ = [
    "Regularizer",
    "face_adjacency_mean",
    "face_links",
    "laplacian_loss",
    "normal_consistency_loss",
]
