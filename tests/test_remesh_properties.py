"""Property tests of the remesher on random closed and open meshes (DESIGN §5 invariants).

The CI profile (tests/conftest.py, HYPOTHESIS_PROFILE=ci) runs 200 derandomized examples
per test; the dev profile runs 50.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from _remesh_meshes import KINDS, A, C, make_mesh
from hypothesis import given
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components

from mitremesh.config import RemeshConfig
from mitremesh.geometry import euler_characteristic
from mitremesh.mesh import Mesh
from mitremesh.remesh import (
    build_topology,
    collapse_edges,
    directed_edges_unique,
    flip_edges,
    pack,
    remesh,
    split_edges,
)

meshes = st.builds(
    make_mesh,
    kind=st.sampled_from(sorted(KINDS)),
    k=st.integers(0, 3),
    seed=st.integers(0, 10_000),
    jitter=st.sampled_from([0.0, 0.05, 0.3, 0.6]),
    ref_scale=st.sampled_from([0.3, 0.7, 1.0, 1.5, 3.0]),
    ref_spread=st.floats(0.0, 0.6),
    stellar_fraction=st.sampled_from([0.0, 0.0, 0.2, 0.6]),
)


def _next(h: np.ndarray) -> np.ndarray:
    return h - h % 3 + (h % 3 + 1) % 3


def fan_and_piece_counts(mesh: Mesh) -> tuple[int, int, int]:
    """(vertex fans, referenced vertices, connected pieces).

    Corners of one vertex are linked across each interior edge at that vertex; a vertex
    whose faces form one fan (manifold vertex) has one connected group of corners.
    """
    F = mesh.faces  # noqa: N806
    topo = build_topology(F, mesh.V)
    h0, h1 = topo.edge_halves[topo.edge_count == 2].T
    rows = np.concatenate([h0, _next(h0)])
    cols = np.concatenate([_next(h1), h1])
    graph = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(F.size, F.size))
    _, label = connected_components(graph, directed=False)
    fans = len(np.unique(F.ravel() * F.size + label))
    faces = sp.coo_matrix((np.ones(len(h0)), (h0 // 3, h1 // 3)), shape=(len(F), len(F)))
    pieces, _ = connected_components(faces, directed=False)
    return fans, len(np.unique(F)), pieces


def check_invariants(mesh: Mesh, closed: bool, chi: int, packed: bool = True) -> None:
    F = mesh.faces  # noqa: N806
    assert F.min() >= 0 and F.max() < mesh.V
    assert ((F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])).all()
    s = np.sort(F, axis=1)
    assert len(np.unique(s, axis=0)) == len(s), "duplicate faces"
    topo = build_topology(F, mesh.V)
    assert topo.edge_count.max() <= 2, "an edge with more than two faces"
    assert directed_edges_unique(F), "inconsistent orientation"
    if closed:
        assert topo.is_closed, "a closed mesh got a boundary"
        assert euler_characteristic(mesh.V, F) == chi, "Euler characteristic changed"
    for name, col in mesh.attrs.items():
        assert col.shape[0] == mesh.V, f"column {name} not aligned"
    if packed:
        assert len(np.unique(F)) == mesh.V, "unreferenced vertices after pack"


def signed_volume(mesh: Mesh) -> float:
    p = mesh.positions[mesh.faces]  # (F, 3, 3)
    return float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6)


def check_linear(mesh: Mesh) -> None:
    np.testing.assert_allclose(mesh.attrs["color"], mesh.positions @ A + C, rtol=0, atol=1e-10)


@given(mesh=meshes, seed=st.integers(0, 2**16), calls=st.integers(1, 3))
def test_remesh_keeps_invariants(mesh, seed, calls):
    closed = build_topology(mesh.faces, mesh.V).is_closed
    chi = euler_characteristic(mesh.V, mesh.faces)
    fans, used, pieces = fan_and_piece_counts(mesh)
    manifold = fans == used
    volume = signed_volume(mesh)
    cfg = RemeshConfig(seed=seed, flip_every=1)
    for call in range(calls):
        before = mesh
        mesh, rep = remesh(mesh, cfg, call)
        check_invariants(mesh, closed, chi)
        check_linear(mesh)
        if closed:  # orientation kept: the enclosed volume does not turn inside out
            assert signed_volume(mesh) * volume > 0
        fans, used, n = fan_and_piece_counts(mesh)
        assert n == pieces, "a connected piece vanished or split"
        if manifold:
            assert fans == used, "a non-manifold vertex appeared"
        assert rep.vertices_after == mesh.V and rep.faces_after == mesh.F
        # any array follows the report's parent maps exactly like the mesh's own columns
        np.testing.assert_array_equal(rep.carry(before.positions), mesh.positions)
        np.testing.assert_array_equal(rep.carry(before.attrs["m2"], "rms"), mesh.attrs["m2"])


@given(mesh=meshes, seed=st.integers(0, 2**16))
def test_each_operation_keeps_invariants(mesh, seed):
    closed = build_topology(mesh.faces, mesh.V).is_closed
    chi = euler_characteristic(mesh.V, mesh.faces)
    rng = np.random.default_rng(seed)
    ref = mesh.attrs["ref_len"][:, 0]
    m1, parents, n = collapse_edges(mesh, 0.5 * ref, rng=rng)
    assert m1.V == mesh.V and parents.shape == (mesh.V, 2)
    check_invariants(m1, closed, chi + (n if closed else 0), packed=False)
    m2, _, removed = pack(m1)
    assert removed == n  # every collapse removes exactly one vertex
    check_invariants(m2, closed, chi)
    check_linear(m2)
    m3, parents, s = split_edges(m2, 1.5 * m2.attrs["ref_len"][:, 0])
    assert m3.V == m2.V + s and parents.shape == (m3.V, 2)
    check_invariants(m3, closed, chi)
    check_linear(m3)
    m4, parents, _ = flip_edges(m3, rng=rng)
    check_invariants(m4, closed, chi)
    np.testing.assert_array_equal(m4.positions, m3.positions)
    for name in m3.attrs:
        np.testing.assert_array_equal(m4.attrs[name], m3.attrs[name])


@given(mesh=meshes)
def test_merge_rules(mesh):
    """Split midpoints: mean for first moments, ((sqrt a + sqrt b) / 2)^2 for second moments."""
    out, parents, s = split_edges(mesh, 0.8 * mesh.attrs["ref_len"][:, 0])
    a, b = parents[mesh.V :, 0], parents[mesh.V :, 1]
    src = mesh.attrs
    np.testing.assert_allclose(out.attrs["m1"][mesh.V :], 0.5 * (src["m1"][a] + src["m1"][b]))
    rms = (0.5 * (np.sqrt(src["m2"][a]) + np.sqrt(src["m2"][b]))) ** 2
    np.testing.assert_allclose(out.attrs["m2"][mesh.V :], rms)
    for name in src:
        np.testing.assert_array_equal(out.attrs[name][: mesh.V], src[name])
