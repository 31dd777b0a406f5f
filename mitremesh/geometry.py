"""Vectorized geometry on (positions, faces) arrays: edges, normals, areas, Laplacian, sizes;
quaternion <-> rotation matrix."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation


def face_normals(positions: np.ndarray, faces: np.ndarray, normalize: bool = True) -> np.ndarray:
    """(F, 3) face normals (unit, or area-weighted ×2 when ``normalize`` is false)."""
    v0, v1, v2 = (positions[faces[:, i]] for i in range(3))
    n = np.cross(v1 - v0, v2 - v0)
    if normalize:
        n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-20)
    return n


def scatter_add(index: np.ndarray, values: np.ndarray, size: int) -> np.ndarray:
    """out[i] = sum of values[j] over index[j] == i; values (N,) or (N, k). Much faster
    than ``np.add.at``."""
    if values.ndim == 1:
        return np.bincount(index, values, minlength=size)
    return np.stack(
        [np.bincount(index, values[:, k], minlength=size) for k in range(values.shape[1])], axis=1
    )


def face_areas(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) triangle areas."""
    return 0.5 * np.linalg.norm(face_normals(positions, faces, normalize=False), axis=1)


def vertex_normals(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) unit area-weighted vertex normals (zero for unreferenced vertices).

    The face normals are computed on (3, N) coordinate rows (the values of
    :func:`face_normals`, bit for bit; at 307k vertices 63 -> 29 ms)."""
    faces = np.asarray(faces)
    p = np.ascontiguousarray(np.asarray(positions, dtype=np.float64).T)
    f0, f1, f2 = np.ascontiguousarray(faces.T)
    v0 = np.take(p, f0, axis=1)
    a, b = np.take(p, f1, axis=1) - v0, np.take(p, f2, axis=1) - v0
    idx = faces.ravel()
    vn = np.empty((len(p[0]), 3))
    for k in range(3):  # np.cross's products, in its order
        i, j = (k + 1) % 3, (k + 2) % 3
        n = a[i] * b[j]
        n -= a[j] * b[i]
        vn[:, k] = np.bincount(idx, np.repeat(n, 3), minlength=len(vn))
    norm = np.linalg.norm(vn, axis=1, keepdims=True)
    return np.where(norm > 1e-20, vn / np.maximum(norm, 1e-20), 0.0)


@dataclass(frozen=True)
class EdgeTable:
    """Unique undirected edges of (F, 3) faces and the maps between edges and half-edges.

    Half-edge ``h = 3 f + i`` of face ``f`` runs from corner ``i`` to corner ``(i + 1) % 3``.

    Attributes:
        edges: (E, 2) int64, ``edges[:, 0] < edges[:, 1]``, sorted by key (column-major).
        keys: (E,) int64 sorted undirected keys ``e0 * max(V, 1) + e1``.
        face_edges: (F, 3) int64 edge of half-edge ``i`` of each face.
        halves: (E, 2) int64 the first two half-edges of each edge (-1 where missing).
        count: (E,) int64 number of faces on each edge (1 boundary, > 2 non-manifold).
    """

    edges: np.ndarray
    keys: np.ndarray
    face_edges: np.ndarray
    halves: np.ndarray
    count: np.ndarray


def edge_table(faces: np.ndarray, num_vertices: int) -> EdgeTable:
    """The :class:`EdgeTable` of ``faces`` (F, 3) int64 with indices in [0, num_vertices).

    One sort of the 3F undirected half-edge keys groups the half-edges of each edge, which
    gives every map without Python loops.
    """
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    V = max(int(num_vertices), 1)  # noqa: N806
    H = faces.size  # noqa: N806 - number of half-edges, 3F
    src = faces.ravel()  # (3F,) start of half-edge h
    dst = np.empty_like(faces)
    dst[:, :2] = faces[:, 1:]
    dst[:, 2] = faces[:, 0]
    dst = dst.ravel()  # (3F,) end of half-edge h
    lo = np.minimum(src, dst)
    key = lo * V
    key += src
    key += dst
    key -= lo  # (3F,) undirected key lo * V + hi
    order, skey = _sort_keys(key, V)  # (3F,) half-edges grouped by edge, in key order
    start = np.empty(H, dtype=bool)
    start[:1] = True
    np.not_equal(skey[1:], skey[:-1], out=start[1:])
    first = np.flatnonzero(start)  # (E,) position of each edge's first half-edge
    count = np.diff(first, append=H)  # (E,)
    group = np.cumsum(start, dtype=np.int64 if H >= 2**31 else np.int32)
    group -= 1  # (3F,) edge id of each sorted half-edge
    face_edges = np.empty(H, dtype=np.int64)
    face_edges[order] = group
    halves = np.empty((len(first), 2), dtype=np.int64)
    halves[:, 0] = order[first]
    second = order[np.minimum(first + 1, max(H - 1, 0))]
    halves[:, 1] = np.where(count >= 2, second, -1)
    keys = skey[first]
    # (E, 2), e0 < e1, column-major so that edges[:, 0] and edges[:, 1] are contiguous
    edges = np.empty((2, len(first)), dtype=np.int64).T
    edges[:, 0] = lo[halves[:, 0]]
    edges[:, 1] = keys - edges[:, 0] * V
    return EdgeTable(edges, keys, face_edges.reshape(-1, 3), halves, count)


def _sort_keys(key: np.ndarray, num_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """(order, key[order]) for keys in [0, V²): the half-edges sorted by key, equal keys
    by half-edge index.

    Where key and index fit one int64 together (V < 2M at 1.2M faces), the packed values
    are sorted by value, which numpy vectorizes (307k vertices: 54 -> 10 ms against
    an argsort); else a stable argsort.
    """
    n = len(key)
    shift = max(int(n - 1).bit_length(), 1)
    if int(num_vertices) ** 2 >= 1 << (63 - shift):
        order = np.argsort(key, kind="stable")
        return order, key[order]
    packed = key << shift
    packed |= np.arange(n, dtype=np.int64)
    packed.sort()
    order = packed & ((1 << shift) - 1)
    packed >>= shift
    return order, packed


def unique_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges (see :func:`edge_table`).

    Returns:
        edges: (E, 2) int64 with edges[:, 0] < edges[:, 1].
        face_edges: (F, 3) int64; face_edges[f, i] is the edge from corner i to corner
            (i + 1) % 3 of face f.
    """
    f = np.asarray(faces, dtype=np.int64)
    t = edge_table(f, int(f.max()) + 1 if f.size else 1)
    return t.edges, t.face_edges


def edge_lengths(positions: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(E,) lengths of ``edges`` (E, 2)."""
    e0, e1 = np.ascontiguousarray(edges.T)
    return row_edge_lengths(np.ascontiguousarray(positions.T), e0, e1)


def row_edge_lengths(p: np.ndarray, e0: np.ndarray, e1: np.ndarray) -> np.ndarray:
    """(E,) lengths of the edges (``e0[i]``, ``e1[i]``) of (3, V) coordinate rows ``p``
    (gathers along rows are cheaper than along a row-major (V, 3) array)."""
    d = np.take(p, e0, axis=1)
    d -= np.take(p, e1, axis=1)
    return np.sqrt((d * d).sum(axis=0))


#: Non-zeros of a sparse matrix from which :func:`row_products` spreads its rows over
#: threads (scipy's sparse products release the GIL; below this a thread costs more).
THREADED_NNZ = 200_000
_POOL: list = []  # the shared thread pool, made on first use


def _pool_size() -> int:
    """Threads of the shared pool: one per core, at most 8."""
    import os

    return max(1, min(os.cpu_count() or 1, 8))


def _pool():
    if not _POOL:
        from concurrent.futures import ThreadPoolExecutor

        _POOL.append(ThreadPoolExecutor(max_workers=_pool_size()))
    return _POOL[0]


def _row_blocks(matrix: sp.csr_matrix) -> list:
    """(first row, end row, CSR rows) blocks of ``matrix``, one per pool thread, made on
    first use and kept on the matrix (the matrices passed here are built once per topology
    and never changed in place)."""
    blocks = matrix.__dict__.get("_row_blocks")
    if blocks is None:
        n = _pool_size()
        cuts = np.searchsorted(matrix.indptr, np.linspace(0, matrix.nnz, n + 1)[1:-1])
        bounds = [0, *sorted({int(c) for c in cuts}), matrix.shape[0]]
        blocks = [(lo, hi, matrix[lo:hi]) for lo, hi in zip(bounds[:-1], bounds[1:]) if hi > lo]
        matrix.__dict__["_row_blocks"] = blocks
    return blocks


def row_products(matrix: sp.spmatrix, x: np.ndarray) -> np.ndarray:
    """``matrix`` (M, N) applied to each row of ``x`` (k, N): a (k, M) array.

    One sparse product per contiguous row: faster than ``matrix @ x.T`` on a (N, k) array,
    and the (k, N) layout keeps the caller's element-wise passes cheap too. For large CSR
    matrices the products run on a shared thread pool, one task per row of ``x`` and
    block of the matrix's rows (about equal non-zeros, one block per thread: three rows of
    ``x`` on two threads as three whole products left one thread idle a third of the
    time; 310k vertices, 2.2M non-zeros: 4.3 -> 3.3 ms). Each output row is the same
    single-threaded scipy product of a matrix row, so the result does not depend on the
    threads or the blocks.
    """
    if matrix.nnz < THREADED_NNZ:
        return np.stack([matrix @ row for row in x])
    if matrix.format != "csr":  # no cheap row blocks: one task per row of x
        return np.stack(list(_pool().map(matrix.__matmul__, x)))
    blocks = _row_blocks(matrix)
    out = np.empty((len(x), matrix.shape[0]), dtype=np.result_type(matrix.dtype, x.dtype))

    def product(task):
        i, lo, hi, block = task
        out[i, lo:hi] = block @ x[i]

    list(_pool().map(product, [(i, *b) for i in range(len(x)) for b in blocks]))
    return out


def mean_edge_length(positions: np.ndarray, faces: np.ndarray) -> float:
    edges, _ = unique_edges(faces)
    return float(edge_lengths(positions, edges).mean())


def adjacency(
    num_vertices: int, faces: np.ndarray, edges: np.ndarray | None = None
) -> sp.csr_matrix:
    """(V, V) symmetric 0/1 vertex adjacency matrix (``edges``: ``unique_edges(faces)[0]``
    when the caller has it already)."""
    if edges is None:
        edges, _ = unique_edges(faces)
    i = np.concatenate([edges[:, 0], edges[:, 1]])
    j = np.concatenate([edges[:, 1], edges[:, 0]])
    a = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(num_vertices, num_vertices))
    return a.tocsr()


def csr_rows(matrix: sp.csr_matrix) -> np.ndarray:
    """(nnz,) row index of each stored entry of ``matrix``."""
    return np.repeat(np.arange(matrix.shape[0]), np.diff(matrix.indptr))


def with_diagonal(pattern: sp.csr_matrix, values: np.ndarray, diag: np.ndarray) -> sp.csr_matrix:
    """The (V, V) CSR matrix with ``values`` (nnz,) on the entries of ``pattern`` (which
    holds no diagonal entry, e.g. an adjacency with sorted rows) and ``diag`` (V,) on its
    diagonal, each row's indices kept sorted.

    O(nnz) passes and no sort: scipy's sparse sums and products sort and merge their
    entries, which on a 307k-vertex mesh cost most of a smoother's set-up.
    """
    n = pattern.shape[0]
    rows = csr_rows(pattern)
    after = pattern.indices > rows  # entries right of the diagonal shift by one more
    before = np.bincount(rows, weights=~after, minlength=n).astype(np.int64)
    indptr = pattern.indptr + np.arange(n + 1)
    out_idx = np.empty(pattern.nnz + n, dtype=pattern.indices.dtype)
    out_val = np.empty(pattern.nnz + n, dtype=np.result_type(values, diag))
    head = indptr[:-1] + before  # the diagonal's slot in each row
    out_idx[head] = np.arange(n)
    out_val[head] = diag
    rest = np.arange(pattern.nnz) + rows + after
    out_idx[rest] = pattern.indices
    out_val[rest] = values
    m = sp.csr_matrix((out_val, out_idx, indptr), shape=pattern.shape)
    m.has_sorted_indices = bool(pattern.has_sorted_indices)
    return m


def uniform_laplacian(
    num_vertices: int,
    faces: np.ndarray,
    edges: np.ndarray | None = None,
    adj: sp.csr_matrix | None = None,
) -> sp.csr_matrix:
    """(V, V) uniform Laplacian L = I - D^-1 A, so (L @ x)_i = x_i - mean of 1-ring
    (``edges``: ``unique_edges(faces)[0]``, ``adj``: :func:`adjacency`, when the caller
    has them already)."""
    a = adjacency(num_vertices, faces, edges) if adj is None else adj.tocsr()
    deg = np.diff(a.indptr).astype(np.float64)
    inv = np.where(deg > 0, 1.0 / np.maximum(deg, 1), 0.0)
    return with_diagonal(a, -inv[csr_rows(a)], (deg > 0).astype(np.float64))


def bounding_box(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of (N, k) points, a column at a time: numpy's reductions along axis 0 of a
    row-major array are not vectorized (307k x 3: 6.3 ms against 0.3 ms)."""
    p = np.asarray(positions)
    cols = range(p.shape[1])
    return np.array([p[:, k].min() for k in cols]), np.array([p[:, k].max() for k in cols])


def column_means(values: np.ndarray) -> np.ndarray:
    """(k,) means of the columns of (N, k) values (a column at a time, see bounding_box)."""
    v = np.asarray(values)
    return np.array([v[:, k].mean() for k in range(v.shape[1])])


def nonfinite_rows(values: np.ndarray) -> np.ndarray:
    """(N,) bool: the rows of (N, k) values that hold a NaN or infinity (one flat check
    first: the usual all-finite case costs no per-row reduction)."""
    v = np.asarray(values)
    if np.isfinite(v).all():
        return np.zeros(len(v), dtype=bool)
    return ~np.isfinite(v).all(axis=1)


def bbox_diagonal(positions: np.ndarray) -> float:
    lo, hi = bounding_box(positions)
    return float(np.linalg.norm(hi - lo))


def euler_characteristic(num_vertices: int, faces: np.ndarray) -> int:
    edges, _ = unique_edges(faces)
    return int(num_vertices - len(edges) + len(faces))


def sample_surface(
    positions: np.ndarray, faces: np.ndarray, count: int, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted random points on the surface.

    Returns:
        points: (count, 3); face_index: (count,) int64.
    """
    rng = np.random.default_rng(seed)
    area = face_areas(positions, faces)
    total = area.sum()
    if total <= 0:
        raise ValueError("cannot sample a surface of zero area")
    fi = rng.choice(len(faces), size=count, p=area / total)
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    v0, v1, v2 = (positions[faces[fi, i]] for i in range(3))
    return v0 + u[:, None] * (v1 - v0) + v[:, None] * (v2 - v0), fi


def closest_points_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray):
    """(N, 3) closest point to each ``p[i]`` on triangle ``(a[i], b[i], c[i])``.

    The region tests of Ericson, *Real-Time Collision Detection* §5.1.5, vectorized; a
    degenerate (zero-area) triangle yields a point on one of its edges or vertices.
    """
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    bp = p - b
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    cp = p - c
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    denom = va + vb + vc
    with np.errstate(divide="ignore", invalid="ignore"):
        v = vb / denom
        w = vc / denom
    out = a + v[:, None] * ab + w[:, None] * ac  # interior (overwritten below where not)

    def edge(mask, t, start, direction):
        out[mask] = start[mask] + np.clip(t[mask], 0.0, 1.0)[:, None] * direction[mask]

    with np.errstate(divide="ignore", invalid="ignore"):
        # edges (checked before vertices, which override them)
        edge((vc <= 0) & (d1 >= 0) & (d3 <= 0), d1 / (d1 - d3), a, ab)
        edge((vb <= 0) & (d2 >= 0) & (d6 <= 0), d2 / (d2 - d6), a, ac)
        edge(
            (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
            (d4 - d3) / ((d4 - d3) + (d5 - d6)),
            b,
            c - b,
        )
    vert_a, vert_b, vert_c = (d1 <= 0) & (d2 <= 0), (d3 >= 0) & (d4 <= d3), (d6 >= 0) & (d5 <= d6)
    out[vert_a], out[vert_b], out[vert_c] = a[vert_a], b[vert_b], c[vert_c]
    bad = ~np.isfinite(out).all(axis=1)  # degenerate triangles: the nearest of the edges
    if bad.any():
        cand = [_closest_on_segment(p[bad], s[bad], e[bad]) for s, e in ((a, b), (b, c), (c, a))]
        dist = np.stack([np.linalg.norm(q - p[bad], axis=1) for q in cand])
        out[bad] = np.choose(dist.argmin(axis=0)[:, None], cand)
    return out


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", x, y)


def _closest_on_segment(p, s, e):
    d = e - s
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.clip(_dot(p - s, d) / _dot(d, d), 0.0, 1.0)
    return s + np.nan_to_num(t)[:, None] * d


def distance_to_surface(
    points: np.ndarray, positions: np.ndarray, faces: np.ndarray, k: int = 4
) -> np.ndarray:
    """(N,) exact Euclidean distance of each point to the triangle mesh's surface.

    Each face is represented by the centroids of a regular subdivision into pieces no wider
    than about twice the median face (so long needles do not loosen the bound below); the
    candidates of a point are the faces of its ``k`` nearest piece centroids. A point whose
    best distance could still be beaten by a face further out (best > k-th centroid
    distance − the largest piece radius) is searched again over every piece centroid
    within best + that radius, so the result is exact. ``k`` only trades the two passes:
    100k samples against the 40k-face band GT took 2.7 s with k = 4 and 4.0 s with 16.
    """
    pts = np.asarray(points, dtype=np.float64)
    pos = np.asarray(positions, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    tri = pos[faces]  # (F, 3, 3)
    centroid = tri.mean(axis=1)
    r_face = np.linalg.norm(tri - centroid[:, None], axis=2).max(axis=1)
    r_ref = max(2.0 * float(np.median(r_face)), 1e-12)
    n = np.clip(np.ceil(r_face / r_ref), 1, 64).astype(np.int64)
    piece_face, piece_center = [np.arange(len(faces))], [centroid]
    radius = [float(r_face[n == 1].max(initial=0.0))]
    for m in np.unique(n[n > 1]):  # faces split into m² pieces each
        fi = np.flatnonzero(n == m)
        i, j = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
        keep = i + j < m
        u = (i[keep] + 1.0 / 3.0) / m
        v = (j[keep] + 1.0 / 3.0) / m
        t = tri[fi]
        pc = (
            t[:, None, 0]
            + u[None, :, None] * (t[:, None, 1] - t[:, None, 0])
            + v[None, :, None] * (t[:, None, 2] - t[:, None, 0])
        )
        piece_face.append(np.repeat(fi, len(u)))
        piece_center.append(pc.reshape(-1, 3))
        radius.append(float(2.0 * r_face[fi].max() / m))  # covers the flipped pieces too
    piece_face = np.concatenate(piece_face)
    tree = cKDTree(np.concatenate(piece_center))
    radius = max(radius)
    k = min(k, len(piece_face))
    cd, ci = tree.query(pts, k=k)
    cd, ci = cd.reshape(len(pts), k), ci.reshape(len(pts), k)
    best = np.empty(len(pts))
    for chunk in np.array_split(np.arange(len(pts)), max(1, len(pts) * k // 2_000_000)):
        best[chunk] = _min_distance(pts[chunk], tri, piece_face[ci[chunk]])
    # Any face nearer than ``best`` has a piece centroid within best + radius: search those.
    todo = np.flatnonzero(best > cd[:, -1] - radius)
    for chunk in np.array_split(todo, max(1, len(todo) // 2000)):
        if not len(chunk):
            continue
        near = tree.query_ball_point(pts[chunk], best[chunk] + radius)
        lens = np.fromiter((len(n) for n in near), dtype=np.int64, count=len(chunk))
        cand = piece_face[np.concatenate(near).astype(np.int64)]
        owner = np.repeat(np.arange(len(chunk)), lens)
        d = np.empty(len(cand))
        for part in np.array_split(np.arange(len(cand)), max(1, len(cand) // 2_000_000)):
            d[part] = _pair_distances(pts[chunk][owner[part]], tri[cand[part]])
        start = np.concatenate([[0], np.cumsum(lens)[:-1]])
        best[chunk] = np.minimum(best[chunk], np.minimum.reduceat(d, start))
    return best


def _pair_distances(q: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(N,) distance of each point ``q[i]`` to triangle ``f[i]`` ((N, 3, 3) corners)."""
    return np.linalg.norm(closest_points_on_triangles(q, f[:, 0], f[:, 1], f[:, 2]) - q, axis=1)


def _min_distance(p: np.ndarray, tri: np.ndarray, cand: np.ndarray) -> np.ndarray:
    """(N,) distance of each point ``p[i]`` to the nearest of its faces ``cand[i]`` (N, k)."""
    k = cand.shape[1]
    d = _pair_distances(np.repeat(p, k, axis=0), tri[cand.ravel()])
    return d.reshape(len(p), k).min(axis=1)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (w, x, y, z), normalized here -> (..., 3, 3) rotation matrices.

    Column i of a matrix is local axis i in world coordinates (``scipy.spatial.transform``).
    """
    q = np.asarray(q, dtype=np.float64)
    flat = q.reshape(-1, 4)[:, [1, 2, 3, 0]]  # scipy wants (x, y, z, w)
    return Rotation.from_quat(flat).as_matrix().reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions (w, x, y, z) with w >= 0."""
    r = np.asarray(r, dtype=np.float64)
    xyzw = Rotation.from_matrix(r.reshape(-1, 3, 3)).as_quat()
    q = xyzw[:, [3, 0, 1, 2]]
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q.reshape(r.shape[:-2] + (4,))
