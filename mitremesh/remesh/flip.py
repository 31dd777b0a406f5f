"""Valence-driven edge flips (DESIGN §5).

An interior edge (a, b) with faces (a, b, c) and (b, a, d) becomes the diagonal (c, d) with
faces (a, d, c) and (d, b, c) when that lowers Σ (valence - target)² over a, b, c, d
(target 6 inside, 4 on the boundary). With deviations δ = valence - target the change is
4 - 2 (δa + δb - δc - δd), so a flip helps when δa + δb - δc - δd > 2. Flips are rejected
when the new diagonal already exists, when a or b would drop below valence 3 (2 on the
boundary), or when a new face normal disagrees with the old pair or with the other new
face. Rank rounds keep flips that share no vertex, so they all run at once.
"""

from __future__ import annotations

import numpy as np

from ..mesh import Mesh
from .carry import Step, identity_parents
from .ranks import select_independent
from .topology import Topology, build_topology
from .vec import dot, norm, soa, triangle_normals


def unit(v: np.ndarray) -> np.ndarray:
    """(3, N) vectors scaled to unit length (zero vectors stay zero)."""
    return v / np.maximum(norm(v), 1e-300)


def flip_candidates(mesh: Mesh, topo: Topology) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edges whose flip improves valence and passes the checks.

    Returns:
        cand: (C,) int64 edge indices; quad: (C, 4) int64 vertices (a, b, c, d) with
        faces (a, b, c) and (b, a, d); gain: (C,) int64 decrease of Σ (valence - target)².
    """
    P = mesh.positions  # noqa: N806
    interior = np.flatnonzero(topo.edge_count == 2)
    h0, h1 = topo.edge_halves[interior, 0], topo.edge_halves[interior, 1]
    a, c = topo.half_start(h0), topo.half_opposite(h0)
    b, d = topo.half_start(h1), topo.half_opposite(h1)
    bv = topo.boundary_vertex
    val = topo.valence
    dev = val - np.where(bv, 4, 6)
    gain = 2 * (dev[a] + dev[b] - dev[c] - dev[d]) - 4
    sel = np.flatnonzero(gain > 0)
    a, b, c, d, cand, gain = a[sel], b[sel], c[sel], d[sel], interior[sel], gain[sel]
    h0 = h0[sel]
    # the second face must run b -> a (consistent orientation) and c, d must differ
    ok = (topo.half_start(h0 + 1 - 3 * (h0 % 3 == 2)) == b) & (c != d)
    ok &= (val[a] >= np.where(bv[a], 3, 4)) & (val[b] >= np.where(bv[b], 3, 4))
    ok &= topo.find(c, d) < 0
    xyz = soa(P)
    n1 = unit(triangle_normals(xyz, a, b, c))  # (3, C) the old pair ...
    n2 = unit(triangle_normals(xyz, b, a, d))
    m1 = unit(triangle_normals(xyz, a, d, c))  # ... and the new one
    m2 = unit(triangle_normals(xyz, d, b, c))
    for new in (m1, m2):
        ok &= (dot(new, n1) > 0) & (dot(new, n2) > 0)
    ok &= dot(m1, m2) > 0
    quad = np.stack([a, b, c, d], axis=1)
    return cand[ok], quad[ok], gain[ok]


def flip_edges(
    mesh: Mesh,
    *,
    rng: np.random.Generator | None = None,
    rounds: int = 3,
    topology: Topology | None = None,
) -> Step:
    """Flip an independent set of valence-improving interior edges.

    Args:
        mesh: the mesh (manifold edges; orientation consistent).
        rng: random generator for tie-breaks (default: seed 0).
        rounds: rank rounds of the conflict-free selection.
        topology: the mesh's :func:`build_topology`, when already at hand.

    Returns:
        Step: mesh with the same vertices (parents = identity), parent map (V, 2),
        number of flips.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    V = mesh.V  # noqa: N806
    topo = build_topology(mesh.faces, V) if topology is None else topology
    cand, quad, gain = flip_candidates(mesh, topo)
    parents = identity_parents(V)
    if len(cand) == 0:
        return Step(mesh, parents, 0)
    keep = select_independent(quad, gain, V, rng, rounds=rounds)
    cand, quad = cand[keep], quad[keep]
    a, b, c, d = quad.T
    faces = mesh.faces.copy()
    f0, f1 = topo.edge_faces[cand, 0], topo.edge_faces[cand, 1]
    faces[f0] = np.stack([a, d, c], axis=1)
    faces[f1] = np.stack([d, b, c], axis=1)
    out = Mesh(mesh.positions, faces, mesh.attrs, dict(mesh.rules))
    return Step(out, parents, int(len(cand)))
