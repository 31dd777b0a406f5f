"""Slow, obvious loop references for the edge maps and the split, against the vectorized code."""

from __future__ import annotations

import numpy as np
import pytest
from _remesh_meshes import KINDS, make_mesh

from mitremesh.remesh import build_topology, split_edges


def reference_edges(faces: np.ndarray) -> dict[tuple[int, int], list[tuple[int, int]]]:
    """(min, max) vertex pair -> list of (face, corner) half-edges, by plain loops."""
    table: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for f, tri in enumerate(faces.tolist()):
        for i in range(3):
            a, b = tri[i], tri[(i + 1) % 3]
            table.setdefault((min(a, b), max(a, b)), []).append((f, i))
    return table


def reference_split(positions: np.ndarray, faces: np.ndarray, hi: np.ndarray) -> set:
    """Split faces by loops; triangles labelled by ('v', i) / ('m', a, b) vertices."""
    P = positions.tolist()

    def long(a: int, b: int) -> bool:
        d = sum((P[a][k] - P[b][k]) ** 2 for k in range(3)) ** 0.5
        return d > 0.5 * (hi[a] + hi[b])

    def mid(a: int, b: int) -> tuple:
        return ("m", min(a, b), max(a, b))

    def dist(x: tuple, y: tuple) -> float:
        def pos(t: tuple) -> list[float]:
            if t[0] == "v":
                return P[t[1]]
            return [(P[t[1]][k] + P[t[2]][k]) / 2 for k in range(3)]

        px, py = pos(x), pos(y)
        return sum((px[k] - py[k]) ** 2 for k in range(3)) ** 0.5

    out = []
    for tri in faces.tolist():
        v = [("v", i) for i in tri]
        split = [long(tri[i], tri[(i + 1) % 3]) for i in range(3)]
        m = [mid(tri[i], tri[(i + 1) % 3]) for i in range(3)]
        n = sum(split)
        if n == 0:
            out.append(tuple(v))
        elif n == 1:
            i = split.index(True)
            v0, v1, v2 = v[i], v[(i + 1) % 3], v[(i + 2) % 3]
            out += [(v0, m[i], v2), (m[i], v1, v2)]
        elif n == 2:
            k = split.index(False)  # unsplit side runs v[k] -> v[k+1]
            v0, v1, v2 = v[(k + 1) % 3], v[(k + 2) % 3], v[k]
            m0, m1 = m[(k + 1) % 3], m[(k + 2) % 3]
            out.append((m0, v1, m1))
            if dist(v0, m1) <= dist(m0, v2):
                out += [(v0, m0, m1), (v0, m1, v2)]
            else:
                out += [(v0, m0, v2), (m0, m1, v2)]
        else:
            out += [(v[0], m[0], m[2]), (m[0], v[1], m[1]), (m[2], m[1], v[2]), tuple(m)]
    return {canonical(t) for t in out}


def canonical(tri: tuple) -> tuple:
    """Rotate a triangle so its smallest label comes first (orientation kept)."""
    i = min(range(3), key=lambda k: tri[k])
    return tri[i:] + tri[:i]


CASES = [(kind, k, seed) for kind in KINDS for k in (0, 1) for seed in (0, 1)]


@pytest.mark.parametrize(("kind", "k", "seed"), CASES)
def test_topology_matches_loop_reference(kind, k, seed):
    mesh = make_mesh(kind, k, seed, jitter=0.1, ref_scale=1.0, ref_spread=0.3)
    topo = build_topology(mesh.faces, mesh.V)
    table = reference_edges(mesh.faces)
    keys = sorted(table)
    assert [tuple(e) for e in topo.edges.tolist()] == keys
    index = {key: e for e, key in enumerate(keys)}
    for f, tri in enumerate(mesh.faces.tolist()):
        for i in range(3):
            key = (min(tri[i], tri[(i + 1) % 3]), max(tri[i], tri[(i + 1) % 3]))
            assert topo.face_edges[f, i] == index[key]
    counts = np.array([len(table[key]) for key in keys])
    np.testing.assert_array_equal(topo.edge_count, counts)
    for e, key in enumerate(keys):
        faces = sorted(f for f, _ in table[key])
        got = sorted(int(f) for f in topo.edge_faces[e] if f >= 0)
        assert got == faces[:2]
        # the half-edge ids point at the right corners
        for h in topo.edge_halves[e]:
            if h >= 0:
                f, i = divmod(int(h), 3)
                assert (f, i) in table[key]
    valence = np.zeros(mesh.V, dtype=int)
    boundary = np.zeros(mesh.V, dtype=bool)
    for (a, b), halves in table.items():
        valence[a] += 1
        valence[b] += 1
        if len(halves) == 1:
            boundary[[a, b]] = True
    np.testing.assert_array_equal(topo.valence, valence)
    np.testing.assert_array_equal(topo.boundary_vertex, boundary)
    # find(): every edge is found in either order, a non-edge is not
    e = topo.edges
    np.testing.assert_array_equal(topo.find(e[:, 1], e[:, 0]), np.arange(topo.E))
    non = [(a, b) for a in range(min(mesh.V, 12)) for b in range(a + 1, min(mesh.V, 12))]
    non = [p for p in non if p not in table]
    if non:
        a, b = np.array(non).T
        assert (topo.find(a, b) == -1).all()


def test_nonmanifold_edges_are_detected():
    faces = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    topo = build_topology(faces)
    e = topo.find(np.array([0]), np.array([1]))[0]
    assert topo.edge_count[e] == 3 and topo.nonmanifold_edge[e]
    assert topo.nonmanifold_edge.sum() == 1


@pytest.mark.parametrize(("kind", "k", "seed"), CASES)
@pytest.mark.parametrize("scale", [0.6, 1.0, 1.6])
def test_split_matches_loop_reference(kind, k, seed, scale):
    mesh = make_mesh(kind, k, seed, jitter=0.2, ref_scale=scale, ref_spread=0.4)
    hi = mesh.attrs["ref_len"][:, 0]
    out, parents, count = split_edges(mesh, hi)
    assert out.V == mesh.V + count
    label = [("v", i) for i in range(mesh.V)]
    label += [("m", int(a), int(b)) for a, b in np.sort(parents[mesh.V :], axis=1)]
    got = {canonical(tuple(label[i] for i in tri)) for tri in out.faces.tolist()}
    assert len(got) == out.F
    assert got == reference_split(mesh.positions, mesh.faces, hi)
    np.testing.assert_allclose(
        out.positions[mesh.V :], mesh.positions[parents[mesh.V :]].mean(axis=1), atol=0
    )
