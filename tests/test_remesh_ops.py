"""Unit tests of the individual remesh operations, their safety rules and the orchestrator."""

from __future__ import annotations

import numpy as np
import pytest
from _remesh_meshes import grid, icosphere, make_mesh, torus

from mitremesh.config import RemeshConfig
from mitremesh.errors import InputError
from mitremesh.geometry import edge_table
from mitremesh.mesh import Mesh
from mitremesh.remesh import (
    build_topology,
    collapse_edges,
    flip_due,
    flip_edges,
    pack,
    remesh,
    split_edges,
    vertex_thresholds,
)
from mitremesh.remesh.collapse import collapse_candidates, common_neighbor_count
from mitremesh.remesh.flip import flip_candidates

TET = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
TET_P = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])


def edge_index(topo, a, b):
    return int(topo.find(np.array([a]), np.array([b]))[0])


def test_link_condition_rejects_separating_triangle():
    # a tetrahedron with a vertex inserted into face (0, 2, 1): edge (0, 1) now has three
    # common neighbours (2, 3, 4) and must not collapse; edge (4, 0) may.
    P = np.vstack([TET_P, TET_P[[0, 2, 1]].mean(axis=0)])  # noqa: N806
    F = np.array([[0, 2, 4], [2, 1, 4], [1, 0, 4], [0, 1, 3], [1, 2, 3], [0, 3, 2]])  # noqa: N806
    mesh = Mesh(P, F)
    topo = build_topology(F, 5)
    e01, e04 = edge_index(topo, 0, 1), edge_index(topo, 0, 4)
    assert common_neighbor_count(topo, np.array([0, 0]), np.array([1, 4])).tolist() == [3, 2]
    cand, _ = collapse_candidates(mesh, topo, np.full(5, 10.0), np.random.default_rng(0), 0.8)
    assert e01 not in cand and e04 in cand


def test_tetrahedron_and_lone_triangle_never_collapse():
    for P, F in [(TET_P, TET), (TET_P[:3], np.array([[0, 1, 2]]))]:  # noqa: N806
        out, _, n = collapse_edges(Mesh(P, F), 100.0)
        assert n == 0
        np.testing.assert_array_equal(out.faces, F)


def test_interior_edge_with_one_boundary_vertex_merges_onto_it():
    P, F = grid(4, 4, seed=3)  # noqa: N806
    topo = build_topology(F, len(P))
    inner = np.flatnonzero(~topo.boundary_vertex)
    v = int(inner[0])
    nbrs = topo.edges[(topo.edges == v).any(axis=1)].ravel()
    b = int(next(u for u in nbrs if u != v and topo.boundary_vertex[u]))
    P = P.copy()  # noqa: N806
    P[v] = P[b] + 0.02 * (P[v] - P[b])  # a very short edge (v, b)
    mesh = Mesh(P, F, {"ref_len": np.full(len(P), 0.25)})
    out, parents, n = collapse_edges(mesh, 0.125, rng=np.random.default_rng(1), shortest_prob=1)
    assert n >= 1
    assert parents[b].tolist() == [b, b]  # copied, not averaged
    np.testing.assert_array_equal(out.positions[b], P[b])
    assert v not in out.faces


def test_interior_edge_between_boundary_vertices_is_kept():
    P, F = grid(1, 6, seed=0)  # noqa: N806 - every vertex lies on the border
    topo = build_topology(F, len(P))
    _, parents, n = collapse_edges(Mesh(P, F), 10.0)
    merged = parents[parents[:, 0] != parents[:, 1]]
    assert n > 0 and len(merged) == n  # boundary edges do collapse (at their midpoint) ...
    e = topo.find(merged[:, 0], merged[:, 1])
    assert (topo.edge_count[e] == 1).all()  # ... interior ones never


def test_folded_face_nominates_an_edge():
    P, F = grid(6, 6, seed=0)  # noqa: N806
    P = P.copy()  # noqa: N806
    centre = 3 * 7 + 3
    P[centre, 0] += 0.3  # pushed past its right neighbours: faces fold over
    mesh = Mesh(P, F)
    _, _, n = collapse_edges(mesh, 1e-3)  # no edge is short
    assert n >= 1


def test_split_respects_max_new():
    mesh = make_mesh("icosphere", 2, 0, 0.0, 0.3, 0.0)
    _, _, n_all = split_edges(mesh, mesh.attrs["ref_len"][:, 0])
    out, parents, n = split_edges(mesh, mesh.attrs["ref_len"][:, 0], max_new=7)
    assert n_all > 7 and n == 7 and out.V == mesh.V + 7
    lengths = np.linalg.norm(np.diff(mesh.positions[parents[mesh.V :]], axis=1)[:, 0], axis=1)
    topo = build_topology(mesh.faces, mesh.V)
    all_len = np.linalg.norm(
        mesh.positions[topo.edges[:, 0]] - mesh.positions[topo.edges[:, 1]], axis=1
    )
    assert lengths.min() >= np.sort(all_len)[-7] - 1e-12  # the longest ones


def _flip_fixture(with_cd: bool, nonconvex: bool = False) -> Mesh:
    """Edge (0, 1) between high-valence vertices, quad 0-3-1-2; optionally edge (2, 3)."""
    P = [[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0], [0.5, 0, 1]]  # noqa: N806
    if nonconvex:
        P[3] = [2.2, -0.1, 0]
    F = [[0, 1, 2], [1, 0, 3]]  # noqa: N806
    if with_cd:
        F.append([2, 3, 4])
    for centre, x in ((0, -1.0), (1, 2.0)):  # fans raise the valence of 0 and 1
        ring = [len(P) + i for i in range(4)]
        P += [[x, y, 0] for y in (-1, -0.33, 0.33, 1)]
        F += [[centre, ring[i + 1], ring[i]] for i in range(3)]
    return Mesh(np.array(P, dtype=float), np.array(F))


def test_flip_rejects_existing_diagonal_and_nonconvex_quads():
    def flippable(mesh: Mesh) -> bool:
        topo = build_topology(mesh.faces, mesh.V)
        cand, _, _ = flip_candidates(mesh, topo)
        return edge_index(topo, 0, 1) in cand

    assert flippable(_flip_fixture(with_cd=False))
    assert not flippable(_flip_fixture(with_cd=True))
    assert not flippable(_flip_fixture(with_cd=False, nonconvex=True))
    out, _, n = flip_edges(_flip_fixture(with_cd=False))
    assert n >= 1
    assert edge_index(build_topology(out.faces, out.V), 2, 3) >= 0


def test_flip_lowers_valence_energy_and_keeps_vertices():
    mesh = make_mesh("torus", 2, 0, 0.05, 0.6, 0.3)
    mesh = split_edges(mesh, 0.9 * mesh.attrs["ref_len"][:, 0]).mesh

    def energy(m: Mesh) -> int:
        t = build_topology(m.faces, m.V)
        return int(((t.valence - np.where(t.boundary_vertex, 4, 6)) ** 2).sum())

    out, parents, n = flip_edges(mesh)
    assert n > 0 and energy(out) < energy(mesh)
    np.testing.assert_array_equal(parents[:, 0], np.arange(mesh.V))
    assert out.F == mesh.F and out.V == mesh.V


def test_pack_drops_unreferenced_vertices_and_degenerate_faces():
    P = np.arange(18.0).reshape(6, 3)  # noqa: N806
    F = np.array([[0, 2, 3], [3, 3, 5], [2, 5, 3]])  # noqa: N806
    mesh = Mesh(P, F, {"color": P / 20, "m2": np.arange(6.0)})
    out, parents, removed = pack(mesh)
    assert removed == 2 and out.V == 4
    assert parents[:, 0].tolist() == [0, 2, 3, 5]
    np.testing.assert_array_equal(out.faces, [[0, 1, 2], [1, 3, 2]])
    np.testing.assert_array_equal(out.attrs["m2"][:, 0], [0, 2, 3, 5])


def test_thresholds_follow_the_formula():
    ref = np.array([1.0, 2.0, 1.0])
    f = np.array([0.0, 0.5, 1.0])
    lo, hi = vertex_thresholds(ref, f, epsilon=0.5, floor=0.2)
    np.testing.assert_allclose(lo, [0.5, 0.5, 0.1])
    np.testing.assert_allclose(hi, [1.5, 1.5, 0.3])
    lo0, _ = vertex_thresholds(ref, None, epsilon=0.25)
    np.testing.assert_allclose(lo0, 0.75 * ref)
    with pytest.raises(InputError, match="ref_len"):
        vertex_thresholds(np.array([1.0, 0.0]))


def test_min_length_bounds_only_the_texture_shortening():
    ref = np.array([1.0, 1.0, 1.0, 0.2])
    f = np.array([0.0, 0.5, 1.0, 1.0])
    lo, hi = vertex_thresholds(ref, f, epsilon=0.5, floor=0.2, min_length=0.4)
    # targets: ref (untextured), ref*0.5 (above the bound), the bound 0.4 instead of 0.2,
    # and a reference already under the bound keeps itself (never lengthened)
    np.testing.assert_allclose(lo, 0.5 * np.array([1.0, 0.5, 0.4, 0.2]))
    np.testing.assert_allclose(hi, 1.5 * np.array([1.0, 0.5, 0.4, 0.2]))
    same = vertex_thresholds(ref, f, 0.5, 0.2, min_length=0.0)
    np.testing.assert_allclose(same[0], 0.5 * ref * np.maximum(1 - f, 0.2))
    with pytest.raises(InputError, match="min_length"):
        vertex_thresholds(ref, f, min_length=-1.0)


def test_remesh_requires_ref_len_and_a_valid_seed():
    P, F = icosphere(1)  # noqa: N806
    with pytest.raises(InputError, match="ref_len"):
        remesh(Mesh(P, F), RemeshConfig())
    mesh = Mesh(P, F, {"ref_len": np.ones(len(P))})
    with pytest.raises(InputError, match="seed"):
        remesh(mesh, RemeshConfig(seed=-1))


def test_flip_schedule():
    cfg = RemeshConfig(flip_every=3)
    assert [flip_due(cfg, i) for i in range(6)] == [False, False, True, False, False, True]
    assert not any(flip_due(RemeshConfig(flip_every=0), i) for i in range(4))
    assert flip_due(cfg, 0, flip=True) and not flip_due(cfg, 2, flip=False)
    mesh = make_mesh("torus", 2, 0, 0.05, 0.6, 0.3)
    _, rep = remesh(mesh, cfg, 0)
    assert "flip" not in rep.parents and rep.flipped == 0
    _, rep = remesh(mesh, cfg, 2)
    assert "flip" in rep.parents


def test_remesh_is_deterministic_and_reports():
    mesh = make_mesh("torus", 3, 1, 0.3, 1.2, 0.5)
    cfg = RemeshConfig(seed=5)
    a, ra = remesh(mesh, cfg, 1, flip=True)
    b, rb = remesh(mesh, cfg, 1, flip=True, table=edge_table(mesh.faces, mesh.V))
    np.testing.assert_array_equal(a.faces, b.faces)  # (the caller's table: the same result)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert ra.counts() == rb.counts()
    assert ra.collapsed > 0 and ra.split > 0 and ra.flipped > 0
    assert list(ra.parents) == ["collapse", "split", "pack", "flip", "order"]
    assert ra.vertices_before == mesh.V and ra.vertices_after == a.V
    with pytest.raises(ValueError, match="rows"):
        ra.carry(np.zeros(mesh.V + 1))


def test_vertex_caps():
    P, F = torus(12, 8)  # noqa: N806
    mesh = Mesh(P, F, {"ref_len": np.full(len(P), 0.05)})
    out, rep = remesh(mesh, RemeshConfig(max_vertices=len(P) + 20), 0)
    assert out.V == len(P) + 20 and rep.split == 20
    out, _ = remesh(mesh, RemeshConfig(max_growth=1.5, max_vertices=0), 0)
    assert out.V == int(1.5 * len(P))


def test_density_shrinks_thresholds_and_the_switch_turns_it_off():
    P, F = torus(16, 8)  # noqa: N806
    base = {"ref_len": np.full(len(P), 0.6)}
    plain = Mesh(P, F, base)
    dense = Mesh(P, F, {**base, "density": np.ones(len(P))})
    _, r0 = remesh(plain, RemeshConfig(), 0)
    _, r1 = remesh(dense, RemeshConfig(), 0)
    _, r2 = remesh(dense, RemeshConfig(use_density=False), 0)
    assert r1.split > r0.split
    assert r2.counts() == r0.counts()


def test_spatial_order_keeps_the_surface_and_every_column():
    from mitremesh.geometry import face_normals
    from mitremesh.remesh.order import morton_codes, spatial_order

    mesh = make_mesh("torus", 3, 1, 0.3, 1.2, 0.5)
    rng = np.random.default_rng(0)
    perm = rng.permutation(mesh.V)  # a scrambled copy: neighbours far apart in memory
    inv = np.empty_like(perm)
    inv[perm] = np.arange(mesh.V)
    scrambled = Mesh(
        mesh.positions[perm],
        inv[mesh.faces][rng.permutation(mesh.F)],
        {"color": mesh.positions[perm] * 0.5, "ref_len": mesh.attrs["ref_len"][perm]},
    )
    out, parents, removed = spatial_order(scrambled)
    assert removed == 0 and out.V == scrambled.V and out.F == scrambled.F
    np.testing.assert_array_equal(out.positions, scrambled.positions[parents[:, 0]])
    np.testing.assert_array_equal(out.attrs["color"], out.positions * 0.5)  # rows follow
    codes = morton_codes(out.positions)
    assert (np.diff(codes.astype(np.int64)) >= 0).all()  # vertices along the curve

    # the same triangles with the same orientation (each as its rotation starting at min)
    def canonical(p, f):
        tri = p[f]  # (F, 3, 3)
        n = face_normals(p, f)
        key = np.round(np.concatenate([tri.mean(axis=1), n], axis=1), 9)
        return key[np.lexsort(key.T[::-1])]

    np.testing.assert_allclose(
        canonical(out.positions, out.faces), canonical(scrambled.positions, scrambled.faces)
    )
