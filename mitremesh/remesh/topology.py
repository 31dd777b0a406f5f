"""Edge topology of a triangle mesh: unique edges, face<->edge maps, boundary detection.

Half-edge ``h = 3 f + i`` of face ``f`` runs from corner ``i`` to corner ``(i + 1) % 3``;
its opposite vertex is corner ``(i + 2) % 3``. The edge maps are
:func:`mitremesh.geometry.edge_table`'s; this module adds valences, boundary flags and
queries on them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import EdgeTable, edge_table

_OPP = np.array([2, -1, -1], dtype=np.int64)  # half-edge h -> h + _OPP[h % 3] is opposite


@dataclass(frozen=True)
class Topology:
    """Edge maps of a mesh with ``V`` vertices and ``F`` faces.

    Attributes:
        faces: (F, 3) int64 the faces the maps describe.
        num_vertices: V.
        edges: (E, 2) int64 unique undirected edges, ``edges[:, 0] < edges[:, 1]``,
            sorted by key ``e0 * V + e1`` (stored column-major).
        keys: (E,) int64 sorted edge keys ``e0 * V + e1`` (for :meth:`find`).
        face_edges: (F, 3) int64 edge index of half-edge ``i`` (corner i -> i+1) of each face.
        edge_halves: (E, 2) int64 the first two half-edge ids ``3 f + i`` of each edge
            (-1 where missing).
        edge_count: (E,) int64 number of faces on each edge.
        valence: (V,) int64 number of edges at each vertex.
        boundary_vertex: (V,) bool, endpoint of a boundary edge.
    """

    faces: np.ndarray
    num_vertices: int
    edges: np.ndarray
    keys: np.ndarray
    face_edges: np.ndarray
    edge_halves: np.ndarray
    edge_count: np.ndarray
    valence: np.ndarray
    boundary_vertex: np.ndarray

    @property
    def E(self) -> int:  # noqa: N802 - the shape names of the design document
        return int(self.edges.shape[0])

    @property
    def edge_faces(self) -> np.ndarray:
        """(E, 2) int64 the first two faces of each edge (-1 where missing)."""
        h = self.edge_halves
        return np.where(h >= 0, h // 3, -1)

    @property
    def boundary_edge(self) -> np.ndarray:
        """(E,) bool, edges with exactly one face."""
        return self.edge_count == 1

    @property
    def nonmanifold_edge(self) -> np.ndarray:
        """(E,) bool, edges with more than two faces."""
        return self.edge_count > 2

    @property
    def is_closed(self) -> bool:
        return bool((self.edge_count == 2).all())

    def find(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Edge index of each undirected pair (a, b), -1 where no such edge exists.

        Args:
            a, b: (N,) int64 vertex indices.

        Returns:
            (N,) int64 edge indices or -1.
        """
        a = np.asarray(a, dtype=np.int64)
        b = np.asarray(b, dtype=np.int64)
        if len(self.keys) == 0:
            return np.full(a.shape, -1, dtype=np.int64)
        key = np.minimum(a, b) * self.num_vertices + np.maximum(a, b)
        pos = np.minimum(np.searchsorted(self.keys, key), len(self.keys) - 1)
        return np.where(self.keys[pos] == key, pos, -1)

    def half_start(self, h: np.ndarray) -> np.ndarray:
        """Start vertex of half-edges ``h`` (any shape, all >= 0)."""
        return self.faces.ravel()[h]

    def half_opposite(self, h: np.ndarray) -> np.ndarray:
        """Vertex opposite half-edges ``h`` (any shape, all >= 0) in their faces."""
        return self.faces.ravel()[h + _OPP[h % 3]]

    def opposite(self, side: int, edges: np.ndarray | None = None) -> np.ndarray:
        """Vertex opposite each edge in its face number ``side`` (0 or 1), -1 if none.

        Args:
            side: 0 or 1.
            edges: (N,) edge indices (default: all edges).

        Returns:
            (N,) or (E,) int64.
        """
        h = self.edge_halves[:, side] if edges is None else self.edge_halves[edges, side]
        return np.where(h >= 0, self.half_opposite(np.maximum(h, 0)), -1)


def build_topology(
    faces: np.ndarray, num_vertices: int | None = None, table: EdgeTable | None = None
) -> Topology:
    """Unique edges and edge maps of ``faces``.

    Args:
        faces: (F, 3) int64 vertex indices.
        num_vertices: V; defaults to ``faces.max() + 1``.
        table: the :func:`~mitremesh.geometry.edge_table` of ``faces`` and V, when the
            caller has it (refine keeps one per topology).

    Returns:
        The :class:`Topology` of the faces.

    Raises:
        ValueError: if faces do not have shape (F, 3) or index outside [0, V).
    """
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"faces must have shape (F, 3), got {faces.shape}")
    nv = int(faces.max()) + 1 if faces.size else 0
    V = nv if num_vertices is None else int(num_vertices)  # noqa: N806
    if faces.size and (faces.min() < 0 or nv > V):
        raise ValueError(f"face indices must lie in [0, {V - 1}], got [{faces.min()}, {nv - 1}]")
    if table is None or table.face_edges.shape != faces.shape:
        table = edge_table(faces, V)
    edges, count = table.edges, table.count
    valence = np.bincount(edges[:, 0], minlength=V) + np.bincount(edges[:, 1], minlength=V)
    boundary_vertex = np.zeros(V, dtype=bool)
    border = np.flatnonzero(count == 1)
    boundary_vertex[edges[border, 0]] = True
    boundary_vertex[edges[border, 1]] = True
    return Topology(
        faces=faces,
        num_vertices=V,
        edges=edges,
        keys=table.keys,
        face_edges=table.face_edges,
        edge_halves=table.halves,
        edge_count=count,
        valence=valence,
        boundary_vertex=boundary_vertex,
    )


def directed_edges_unique(faces: np.ndarray) -> bool:
    """True when no directed half-edge occurs twice (consistent orientation, manifold)."""
    f = np.asarray(faces, dtype=np.int64)
    if f.size == 0:
        return True
    n = int(f.max()) + 1
    key = f.ravel() * n + f[:, [1, 2, 0]].ravel()
    return len(np.unique(key)) == len(key)
