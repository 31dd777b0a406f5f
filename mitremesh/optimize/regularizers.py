"""Mesh regularizers with analytic gradients w.r.t. vertex positions (DESIGN §7)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..geometry import (
    EdgeTable,
    edge_table,
    row_edge_lengths,
    row_products,
    scatter_add,
    uniform_laplacian,
    unique_edges,
)


def laplacian_loss(
    positions: np.ndarray,
    lap: sp.csr_matrix,
    scale: float = 1.0,
    lap_t: sp.csr_matrix | None = None,
):
    """mean_i ‖(L v)_i‖² / scale² and its gradient (V, 3).

    Args:
        positions: (V, 3). lap: (V, V) uniform Laplacian (geometry.uniform_laplacian).
        scale: a length (e.g. the mean edge length) that makes the loss scale-free.
        lap_t: ``lap.T`` as CSR, when cached (a CSR product is faster than a CSC one).
    """
    value, grad = _laplacian_rows(np.ascontiguousarray(positions.T), lap, scale, lap_t)
    return value, np.ascontiguousarray(grad.T)


def _laplacian_rows(p: np.ndarray, lap, scale: float, lap_t=None):
    """:func:`laplacian_loss` on (3, V) coordinates, one row per axis: (value, (3, V))."""
    n = max(p.shape[1], 1)
    lv = row_products(lap, p)
    value = float((lv * lv).sum(dtype=np.float64) / (n * scale**2))
    grad = row_products(lap.T.tocsr() if lap_t is None else lap_t, lv)
    grad *= 2.0 / (n * scale**2)
    return value, grad


def face_adjacency_mean(faces: np.ndarray, table: EdgeTable | None = None) -> sp.csr_matrix:
    """(F, F) row-normalized face adjacency over shared edges (rows of isolated faces = 0).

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
    deg = np.bincount(i, minlength=nf).astype(np.float64)
    w = 1.0 / np.maximum(deg[i], 1)
    return sp.csr_matrix((w, (i, j)), shape=(nf, nf))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of the columns of (3, N) arrays (one row per coordinate)."""
    return np.stack(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def corner_scatter(num_vertices: int, faces: np.ndarray) -> sp.csr_matrix:
    """(V, 3F) 0/1 matrix summing per-corner rows ordered (corner 1, corner 2, corner 0)
    into their vertices: the scatter of :func:`normal_consistency_loss`, cached."""
    idx = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    cols = np.arange(len(idx))
    return sp.csr_matrix((np.ones(len(idx)), (idx, cols)), shape=(num_vertices, len(idx)))


def normal_consistency_loss(
    positions: np.ndarray,
    faces: np.ndarray,
    adj_mean: sp.csr_matrix,
    adj_mean_t: sp.csr_matrix | None = None,
    scatter: sp.csr_matrix | None = None,
):
    """mean_f ‖N_f − N̄_f‖² (N̄_f: mean unit normal of the edge-adjacent faces), gradient (V, 3).

    ``adj_mean_t`` (``adj_mean.T`` as CSR) and ``scatter`` (:func:`corner_scatter`) are
    optional caches of topology-only operators (see :class:`Regularizer`). The work runs on
    (3, F) arrays, one row per coordinate: on row-major (F, 3) arrays the element-wise
    passes, not the sparse products, cost most of the time.
    """
    value, grad = _normal_consistency_rows(
        np.ascontiguousarray(positions.T), faces, adj_mean, adj_mean_t, scatter
    )
    return value, np.ascontiguousarray(grad.T)


def _normal_consistency_rows(p: np.ndarray, faces, adj_mean, adj_mean_t=None, scatter=None):
    """:func:`normal_consistency_loss` on (3, V) coordinates: (value, (3, V) gradient)."""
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
    gn = (2.0 / nf) * (
        r - row_products(adj_mean.T.tocsr() if adj_mean_t is None else adj_mean_t, r)
    )
    gn -= n * (gn * n).sum(axis=0)  # through the normalization
    gn /= norm
    gn *= live  # dead faces: n = 0 above, and no gradient through them
    g1 = _cross(e2, gn)
    g2 = _cross(gn, e1)
    corners = np.concatenate([g1, g2, -(g1 + g2)], axis=1)  # (3, 3F)
    if scatter is not None:
        return value, row_products(scatter, corners)
    idx = np.concatenate([f1, f2, f0])
    return value, np.ascontiguousarray(scatter_add(idx, corners.T, p.shape[1]).T)


class Regularizer:
    """Caches the topology-dependent matrices; rebuild after every remesh.

    ``table``: the :func:`~mitremesh.geometry.edge_table` of ``faces`` when the caller has
    it already (one table serves every topology-dependent operator of a step).

    The losses run in ``dtype`` (float32 by default) on positions taken relative to their
    centroid, as one (3, V) array of coordinate rows that every term reads: the passes are
    bound by memory traffic, which float32 halves, and a regularizer's gradient needs no
    more digits (311k vertices: 0.35 -> 0.2 s a step). Values and gradients are returned
    as float64.
    """

    def __init__(
        self,
        num_vertices: int,
        faces: np.ndarray,
        table: EdgeTable | None = None,
        dtype: type = np.float32,
    ):
        self.faces = faces
        self.dtype = dtype
        if table is None:
            table = edge_table(np.asarray(faces, dtype=np.int64), num_vertices)
        self.edges = table.edges  # (E, 2)
        self._edge_rows = np.ascontiguousarray(self.edges.T)  # (2, E)
        self.lap = uniform_laplacian(num_vertices, faces, self.edges).astype(dtype)
        self.lap_t = self.lap.T.tocsr()
        self.adj_mean = face_adjacency_mean(faces, table).astype(dtype)
        self.adj_mean_t = self.adj_mean.T.tocsr()
        self.scatter = corner_scatter(num_vertices, faces).astype(dtype)

    def _rows(self, positions: np.ndarray) -> np.ndarray:
        """(3, V) centred coordinates in ``dtype``: one strided pass over (V, 3)."""
        p = np.asarray(positions, dtype=np.float64)
        out = np.empty((3, len(p)), self.dtype)
        np.subtract(p.T, p.mean(axis=0)[:, None], out=out, casting="same_kind")
        return out

    def __call__(self, positions: np.ndarray, scale: float | None = None, w_nc: float = 1.0):
        """Sum of the Laplacian and (weighted) normal-consistency losses, and gradient.

        ``scale`` makes the Laplacian term scale-free; None takes the mean edge length of
        ``positions`` (in ``dtype``, from the same coordinate rows).
        """
        p = self._rows(positions)
        if scale is None:
            scale = float(row_edge_lengths(p, *self._edge_rows).mean(dtype=np.float64))
        v1, g = _laplacian_rows(p, self.lap, scale, self.lap_t)
        g = g.astype(np.float64)
        v2 = 0.0
        if w_nc > 0:
            v2, g2 = _normal_consistency_rows(
                p, self.faces, self.adj_mean, self.adj_mean_t, self.scatter
            )
            g += w_nc * g2
        parts = {"laplacian": v1, "normal_consistency": v2}
        return v1 + w_nc * v2, np.ascontiguousarray(g.T), parts


__all__ = [
    "Regularizer",
    "corner_scatter",
    "face_adjacency_mean",
    "laplacian_loss",
    "normal_consistency_loss",
]
