"""Small closed and open test meshes for the remesher tests (numpy + trimesh)."""

from __future__ import annotations

import numpy as np
import trimesh

from mitremesh.mesh import Mesh
from mitremesh.remesh import build_topology


def grid(n: int, m: int, seed: int = 0, size: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """An open (n+1)x(m+1) planar grid in z = 0 with random quad diagonals."""
    rng = np.random.default_rng(seed)
    i, j = np.meshgrid(np.arange(n + 1), np.arange(m + 1), indexing="ij")
    P = np.stack([i.ravel() * size / n, j.ravel() * size / n, np.zeros(i.size)], axis=1)
    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    a = (i * (m + 1) + j).ravel()
    b, c, d = a + (m + 1), a + (m + 2), a + 1
    flip = rng.random(a.size) < 0.5
    f1 = np.where(flip[:, None], np.stack([a, b, d], 1), np.stack([a, b, c], 1))
    f2 = np.where(flip[:, None], np.stack([b, c, d], 1), np.stack([a, c, d], 1))
    return P, np.concatenate([f1, f2])


def torus(n: int, m: int, closed_v: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """A torus (or, with ``closed_v`` false, an open tube) of n x m quads split in two."""
    mv = m if closed_v else m + 1
    i, j = np.meshgrid(np.arange(n), np.arange(mv), indexing="ij")
    u = 2 * np.pi * i / n
    v = 2 * np.pi * j / m if closed_v else np.pi * j / m
    R, r = 1.0, 0.4  # noqa: N806
    P = np.stack(
        [(R + r * np.cos(v)) * np.cos(u), (R + r * np.cos(v)) * np.sin(u), r * np.sin(v)], -1
    ).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    a = (i * mv + j).ravel()
    b = (((i + 1) % n) * mv + j).ravel()
    c = (((i + 1) % n) * mv + (j + 1) % mv).ravel()
    d = (i * mv + (j + 1) % mv).ravel()
    return P, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def icosphere(level: int) -> tuple[np.ndarray, np.ndarray]:
    s = trimesh.creation.icosphere(subdivisions=level)
    return np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)


def hemisphere(level: int, cut: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """An icosphere keeping the faces with centroid z below ``cut`` (open), packed."""
    P, F = icosphere(level)
    F = F[P[F].mean(axis=1)[:, 2] < cut]
    used = np.unique(F)
    remap = np.full(len(P), -1)
    remap[used] = np.arange(len(used))
    return P[used], remap[F]


def box(level: int) -> tuple[np.ndarray, np.ndarray]:
    s = trimesh.creation.box()
    for _ in range(level):
        s = s.subdivide()
    return np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)


def islands(k: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Separate pieces in one mesh: a grid, a lone triangle, a tetrahedron and a strip."""
    parts = [grid(2 + k, 2 + k, seed), (np.eye(3) + [2.0, 0, 0], np.array([[0, 1, 2]]))]
    tet = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]) * 0.5 + [0, 3.0, 0]
    parts.append((tet, np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])))
    P, F = grid(1, 4 + k, seed)  # noqa: N806 - one row of quads: every vertex on the border
    parts.append((P + [0, -2.0, 0], F))
    offset, Ps, Fs = 0, [], []  # noqa: N806
    for P, F in parts:  # noqa: N806
        Ps.append(P)
        Fs.append(F + offset)
        offset += len(P)
    return np.concatenate(Ps), np.concatenate(Fs)


def stellar(P: np.ndarray, F: np.ndarray, fraction: float, seed: int):  # noqa: N803
    """Insert a vertex at the centroid of a random ``fraction`` of the faces (1-to-3 split).

    This creates valence-3 vertices and separating triangles, where an edge collapse
    would break the link condition.
    """
    rng = np.random.default_rng(seed + 1)
    pick = rng.random(len(F)) < fraction
    if not pick.any():
        return P, F
    sel = F[pick]
    c = len(P) + np.arange(len(sel))
    new = [F[~pick]] + [np.stack([sel[:, i], sel[:, (i + 1) % 3], c], 1) for i in range(3)]
    return np.concatenate([P, P[sel].mean(axis=1)]), np.concatenate(new)


KINDS = {
    "icosphere": lambda k, seed: icosphere(min(k, 3)),
    "torus": lambda k, seed: torus(6 + 3 * k, 4 + 2 * k),
    "box": lambda k, seed: box(min(k, 3)),
    "grid": lambda k, seed: grid(3 + 3 * k, 2 + 3 * k, seed),
    "tube": lambda k, seed: torus(6 + 3 * k, 3 + 2 * k, closed_v=False),
    "hemisphere": lambda k, seed: hemisphere(min(k + 1, 3), cut=0.3),
    "islands": islands,
}
CLOSED = ("icosphere", "torus", "box")

#: Fixed linear colour field: color = positions @ A + C.
A = np.array([[0.2, -0.1, 0.05], [0.03, 0.15, -0.2], [-0.1, 0.07, 0.1]])
C = np.array([0.5, 0.4, 0.6])


def make_mesh(
    kind: str,
    k: int,
    seed: int,
    jitter: float,
    ref_scale: float,
    ref_spread: float,
    stellar_fraction: float = 0.0,
) -> Mesh:
    """A test mesh with a linear colour field, ``ref_len`` and optimizer columns.

    ``jitter`` moves vertices by that fraction of the mean edge length; ``ref_len`` is
    ``ref_scale`` times the mean edge length, varied per vertex by ``±ref_spread``;
    ``stellar_fraction`` of the faces get a centroid vertex first.
    """
    P, F = stellar(*KINDS[kind](k, seed), stellar_fraction, seed)
    rng = np.random.default_rng(seed)
    topo = build_topology(F, len(P))
    mean_len = np.linalg.norm(P[topo.edges[:, 0]] - P[topo.edges[:, 1]], axis=1).mean()
    P = P + rng.normal(0.0, jitter * mean_len, P.shape)
    ref = ref_scale * mean_len * (1 + ref_spread * rng.uniform(-1, 1, len(P)))
    V = len(P)  # noqa: N806
    attrs = {
        "color": P @ A + C,
        "ref_len": ref,
        "density": rng.uniform(0, 1, V),
        "m1": rng.normal(size=(V, 3)),
        "m2": rng.uniform(0, 2, (V, 1)),
        "nu": rng.uniform(0, 1, V),
    }
    return Mesh(P, F, attrs)
