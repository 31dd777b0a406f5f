"""Edge split (DESIGN §5): every edge longer than ``hi`` gets a midpoint vertex.

A face with 1, 2 or 3 split sides becomes 2, 3 or 4 triangles with the orientation of the
original face. Both faces of an edge use the same midpoint, so no T-junction appears. With
two split sides the remaining quad is cut along its shorter diagonal.
"""

from __future__ import annotations

import numpy as np

from ..mesh import Mesh
from .carry import Step, carry_mesh, identity_parents
from .thresholds import as_vertex_array, edge_mean
from .topology import Topology, build_topology
from .vec import lengths, soa


def _rotate(rows: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """(n, 3) rows cyclically rotated left by ``shift`` (n,): out[:, j] = rows[:, (j + s) % 3]."""
    cols = (shift[:, None] + np.arange(3)) % 3
    return np.take_along_axis(rows, cols, axis=1)


def split_faces(
    faces: np.ndarray, face_mid: np.ndarray, positions: np.ndarray | None = None
) -> np.ndarray:
    """Subdivide faces given the midpoint vertex of each of their sides.

    Args:
        faces: (F, 3) int64.
        face_mid: (F, 3) int64 midpoint of side i (corner i -> i+1), -1 for unsplit.
        positions: (V', 3) positions including the midpoints, used to pick the shorter
            diagonal of faces with two split sides (None: always the first diagonal).

    Returns:
        (F', 3) int64 faces, unsplit ones first, orientation kept.
    """
    is_split = face_mid >= 0
    nsplit = is_split[:, 0].astype(np.int8) + is_split[:, 1] + is_split[:, 2]
    out = [np.compress(nsplit == 0, faces, axis=0)]
    touched = np.flatnonzero(nsplit)
    faces, face_mid, is_split = faces[touched], face_mid[touched], is_split[touched]
    nsplit = nsplit[touched]

    one = np.flatnonzero(nsplit == 1)
    if len(one):
        r = np.argmax(is_split[one], axis=1)
        v = _rotate(faces[one], r)
        m = _rotate(face_mid[one], r)[:, 0]
        out.append(np.stack([v[:, 0], m, v[:, 2]], axis=1))
        out.append(np.stack([m, v[:, 1], v[:, 2]], axis=1))

    two = np.flatnonzero(nsplit == 2)
    if len(two):
        r = (np.argmin(is_split[two], axis=1) + 1) % 3  # the unsplit side becomes side 2
        v = _rotate(faces[two], r)
        m = _rotate(face_mid[two], r)
        v0, v1, v2, m0, m1 = v[:, 0], v[:, 1], v[:, 2], m[:, 0], m[:, 1]
        out.append(np.stack([m0, v1, m1], axis=1))
        if positions is None:
            first = np.ones(len(two), dtype=bool)
        else:
            d1 = np.linalg.norm(positions[v0] - positions[m1], axis=1)
            d2 = np.linalg.norm(positions[m0] - positions[v2], axis=1)
            first = d1 <= d2
        quad_a = np.where(first[:, None], np.stack([v0, m0, m1], 1), np.stack([v0, m0, v2], 1))
        quad_b = np.where(first[:, None], np.stack([v0, m1, v2], 1), np.stack([m0, m1, v2], 1))
        out.extend([quad_a, quad_b])

    three = np.flatnonzero(nsplit == 3)
    if len(three):
        v, m = faces[three], face_mid[three]
        out.append(np.stack([v[:, 0], m[:, 0], m[:, 2]], axis=1))
        out.append(np.stack([m[:, 0], v[:, 1], m[:, 1]], axis=1))
        out.append(np.stack([m[:, 2], m[:, 1], v[:, 2]], axis=1))
        out.append(m.copy())
    return np.concatenate(out, axis=0)


def split_edges(
    mesh: Mesh,
    hi: float | np.ndarray,
    *,
    max_new: int | None = None,
    topology: Topology | None = None,
) -> Step:
    """Split every edge longer than ``hi`` (mean of its endpoints' values) at its midpoint.

    Args:
        mesh: the mesh.
        hi: upper edge-length threshold, a scalar or (V,) per vertex.
        max_new: at most this many new vertices; when more edges qualify, those with the
            largest length / hi ratio are split (None = no limit).
        topology: the mesh's :func:`build_topology`, when already at hand.

    Returns:
        Step: mesh with V + S vertices (new ones appended, parents = edge endpoints),
        parent map (V + S, 2), S.
    """
    V = mesh.V  # noqa: N806
    hi = as_vertex_array(hi, V, "split_edges hi")
    topo = build_topology(mesh.faces, V) if topology is None else topology
    edges = topo.edges
    P = mesh.positions  # noqa: N806
    length = lengths(soa(P), edges[:, 0], edges[:, 1])
    ratio = length / np.maximum(edge_mean(hi, edges), 1e-300)
    idx = np.flatnonzero(ratio > 1.0)
    if max_new is not None and len(idx) > max(int(max_new), 0):
        k = max(int(max_new), 0)
        if k == 0:
            idx = idx[:0]
        else:
            sel = np.argpartition(-ratio[idx], k - 1)[:k]
            idx = np.sort(idx[sel])
    S = len(idx)  # noqa: N806
    if S == 0:
        return Step(mesh, identity_parents(V), 0)
    mid = np.full(topo.E, -1, dtype=np.int64)
    mid[idx] = V + np.arange(S)
    parents = np.concatenate([identity_parents(V), edges[idx]], axis=0)  # (V + S, 2)
    new_positions = 0.5 * (P[edges[idx, 0]] + P[edges[idx, 1]])
    faces = split_faces(mesh.faces, mid[topo.face_edges], np.concatenate([P, new_positions]))
    return Step(carry_mesh(mesh, parents, faces), parents, S)
