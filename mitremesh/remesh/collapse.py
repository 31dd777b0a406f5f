"""Edge collapse (DESIGN §5): flagged faces nominate edges, rank rounds pick a safe set.

A face is flagged when its normal opposes the sum of its vertex normals (a fold-over) or
its area is below ½·lo². A flagged face nominates its shortest edge with probability
``shortest_prob`` and a random one otherwise. Priority = nominated + max(0, 1 - L/lo);
every edge with positive priority that passes the link condition is a candidate, and rank
rounds keep candidates that outrank every candidate touching their closed 1-rings, so no
two chosen collapses lie within two rings of each other and all can run at once.

Boundary rules: a boundary edge collapses only if its face has an interior edge; an
interior edge never joins two boundary vertices; an interior edge with one boundary
endpoint merges onto that endpoint (so open borders do not shrink), all others merge at
the midpoint.
"""

from __future__ import annotations

import numpy as np

from ..geometry import mean_edge_length
from ..mesh import Mesh
from .carry import Step, carry_mesh, identity_parents
from .pack import pack
from .ranks import select_independent
from .thresholds import as_vertex_array, edge_mean
from .topology import Topology, build_topology
from .vec import lengths, norm, soa, triangle_normals


def vertex_normal_sums(faces: np.ndarray, face_normals: np.ndarray, num_vertices: int):
    """(3, V) sums of the (3, F) unnormalized face normals around each vertex."""
    out = np.zeros((3, num_vertices))
    for corner in range(3):
        idx = faces[:, corner]
        for k in range(3):
            out[k] += np.bincount(idx, face_normals[k], minlength=num_vertices)
    return out


def common_neighbor_count(topo: Topology, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) number of vertices adjacent to both ``a[i]`` and ``b[i]`` (N,) int64."""
    V = topo.num_vertices  # noqa: N806
    # expand the endpoint with the smaller valence, look the other one up
    swap = topo.valence[a] > topo.valence[b]
    u, w = np.where(swap, b, a), np.where(swap, a, b)
    need = np.zeros(V, dtype=bool)
    need[u] = True
    e = topo.edges
    src = np.concatenate([e[:, 0], e[:, 1]])  # directed edges ...
    dst = np.concatenate([e[:, 1], e[:, 0]])
    keep = np.flatnonzero(need[src])  # ... leaving the expanded vertices only
    order = np.argsort(src[keep], kind="stable")
    src, nbr = src[keep][order], dst[keep][order]  # CSR rows of the needed vertices
    start = np.searchsorted(src, u)
    n = topo.valence[u]
    total = int(n.sum())
    owner = np.repeat(np.arange(len(u)), n)  # (total,) candidate of each probe
    local = np.arange(total) - np.repeat(np.cumsum(n) - n, n)
    x = nbr[start[owner] + local]  # (total,) neighbours of u
    found = topo.find(w[owner], x) >= 0
    return np.bincount(owner, weights=found, minlength=len(u)).astype(np.int64)


def collapse_candidates(
    mesh: Mesh,
    topo: Topology,
    lo: np.ndarray,
    rng: np.random.Generator,
    shortest_prob: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Valid collapse candidates and their priorities.

    Returns:
        cand: (C,) int64 edge indices; priority: (C,) float64.
    """
    F = mesh.faces  # noqa: N806
    xyz = soa(mesh.positions)
    edges = topo.edges
    length = lengths(xyz, edges[:, 0], edges[:, 1])  # (E,)
    lo_e = edge_mean(lo, edges)

    f0, f1, f2 = F[:, 0].copy(), F[:, 1].copy(), F[:, 2].copy()
    fn = triangle_normals(xyz, f0, f1, f2)  # (3, F)
    vn = vertex_normal_sums(F, fn, mesh.V)  # (3, V)
    folded = sum(fn[k] * (vn[k][f0] + vn[k][f1] + vn[k][f2]) for k in range(3)) < 0
    lo_f = (lo[f0] + lo[f1] + lo[f2]) / 3.0
    flagged = np.flatnonzero(folded | (0.5 * norm(fn) < 0.5 * lo_f**2))
    fe = topo.face_edges[flagged]  # (k, 3)
    pick = np.argmin(length[fe], axis=1)
    rand = rng.random(len(flagged)) >= shortest_prob
    pick[rand] = rng.integers(0, 3, int(rand.sum()))
    priority = np.maximum(0.0, 1.0 - length / np.maximum(lo_e, 1e-300))
    priority[fe[np.arange(len(flagged)), pick]] += 1.0

    cand = np.flatnonzero(priority > 0)
    count = topo.edge_count[cand]
    bv = topo.boundary_vertex
    a, b = edges[cand, 0], edges[cand, 1]
    interior, border = count == 2, count == 1
    ok = (interior | border) & ~(interior & bv[a] & bv[b])
    # a boundary edge of a face whose three edges are all boundary (a lone triangle)
    fe_c = topo.face_edges[topo.edge_halves[cand, 0] // 3]  # (C, 3)
    ec = topo.edge_count
    lone = (ec[fe_c[:, 0]] == 1) & (ec[fe_c[:, 1]] == 1) & (ec[fe_c[:, 2]] == 1)
    ok &= ~(border & lone)
    # the opposite vertices lose one edge each: keep them at valence >= 3 (2 on a border)
    val = topo.valence
    for side in (0, 1):
        opp = topo.opposite(side, cand)
        o = np.maximum(opp, 0)
        ok &= (opp < 0) | (val[o] >= np.where(bv[o], 3, 4))
    cand, interior = cand[ok], interior[ok]
    # link condition: the endpoints share exactly the opposite vertices of the edge
    common = common_neighbor_count(topo, edges[cand, 0], edges[cand, 1])
    keep = common == np.where(interior, 2, 1)
    return cand[keep], priority[cand[keep]]


def collapse_edges(
    mesh: Mesh,
    lo: float | np.ndarray,
    *,
    rng: np.random.Generator | None = None,
    shortest_prob: float = 0.8,
    rounds: int = 3,
    topology: Topology | None = None,
) -> Step:
    """Collapse short edges and edges of flagged faces.

    Removed vertices stay in the arrays, referenced by no face, until :func:`pack`.

    Args:
        mesh: the mesh (manifold edges; orientation consistent).
        lo: lower edge-length threshold, a scalar or (V,) per vertex.
        rng: random generator for nominations and tie-breaks (default: seed 0).
        shortest_prob: probability that a flagged face nominates its shortest edge.
        rounds: rank rounds of the conflict-free selection.
        topology: the mesh's :func:`build_topology`, when already at hand.

    Returns:
        Step: mesh with V vertices, parent map (V, 2) (a kept endpoint lists both
        endpoints), number of collapses.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    V = mesh.V  # noqa: N806
    lo = as_vertex_array(lo, V, "collapse_edges lo")
    topo = build_topology(mesh.faces, V) if topology is None else topology
    cand, priority = collapse_candidates(mesh, topo, lo, rng, shortest_prob)
    pick = select_independent(topo.edges[cand], priority, V, rng, topo.edges, rounds)
    chosen = cand[pick]
    a, b = topo.edges[chosen, 0], topo.edges[chosen, 1]
    bv = topo.boundary_vertex
    swap = bv[b] & ~bv[a]  # keep the boundary endpoint
    keep, gone = np.where(swap, b, a), np.where(swap, a, b)
    midpoint = bv[a] == bv[b]
    remap = np.arange(V, dtype=np.int64)
    remap[gone] = keep
    faces = remap[mesh.faces]
    alive = (
        (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])
    )
    parents = identity_parents(V)
    parents[keep, 1] = np.where(midpoint, gone, keep)
    return Step(carry_mesh(mesh, parents, faces[alive]), parents, int(len(chosen)))


def degenerate_faces(mesh: Mesh, rel_area: float = 1e-8) -> np.ndarray:
    """(F,) bool: faces whose area is below ``rel_area`` × (mean edge length)²."""
    if len(mesh.faces) == 0:
        return np.zeros(0, dtype=bool)
    f = mesh.faces
    area = 0.5 * norm(triangle_normals(soa(mesh.positions), f[:, 0], f[:, 1], f[:, 2]))
    return area < rel_area * mean_edge_length(mesh.positions, f) ** 2


def collapse_degenerate(
    mesh: Mesh, rel_area: float = 1e-8, max_rounds: int = 10
) -> tuple[Mesh, int]:
    """Collapse (near-)zero-area faces, e.g. marching-cubes slivers, keeping the mesh manifold.

    Each round collapses one edge of every degenerate face that passes the link condition
    (:func:`collapse_edges` with ``lo`` set so that only those faces are flagged), then packs.

    Args:
        mesh: a manifold, consistently oriented mesh.
        rel_area: a face is degenerate below ``rel_area`` × (mean edge length)².
        max_rounds: collapse rounds at most.

    Returns:
        (mesh, remaining): the cleaned mesh and the number of degenerate faces left (0
        unless the link condition blocked every collapse of some).
    """
    rng = np.random.default_rng(0)
    for _ in range(max_rounds):
        if not degenerate_faces(mesh, rel_area).any():
            return mesh, 0
        # area < lo²/2 flags exactly the degenerate faces (collapse_candidates' rule)
        lo = np.sqrt(2.0 * rel_area) * mean_edge_length(mesh.positions, mesh.faces)
        step = collapse_edges(mesh, lo, rng=rng, shortest_prob=1.0)
        if step.count == 0:
            break
        mesh = pack(step.mesh).mesh
    return mesh, int(degenerate_faces(mesh, rel_area).sum())
