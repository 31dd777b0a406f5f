"""Conflict-free selection of local operations by parallel rank rounds.

Each candidate operation touches a few vertices (its members). Candidates get unique
ranks (priority, then a seeded random tie-break). In one round a candidate wins when it
outranks every live candidate it conflicts with; winners block their conflicts, and the
next round repeats on what is left. A few rounds approach a maximal independent set
while every step stays a handful of ``np.maximum.at`` passes.
"""

from __future__ import annotations

import numpy as np


def unique_ranks(priority: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(C,) int64 ranks 1..C ordered by ``priority`` (C,), ties broken at random."""
    order = np.lexsort((rng.random(len(priority)), priority))
    rank = np.empty(len(priority), dtype=np.int64)
    rank[order] = np.arange(1, len(priority) + 1)
    return rank


def select_independent(
    members: np.ndarray,
    priority: np.ndarray,
    num_vertices: int,
    rng: np.random.Generator,
    edges: np.ndarray | None = None,
    rounds: int = 3,
) -> np.ndarray:
    """Pick candidates that pairwise do not conflict, highest priority first.

    Args:
        members: (C, k) int64 vertices each candidate touches.
        priority: (C,) float priorities (higher wins).
        num_vertices: V.
        rng: random generator for tie-breaks.
        edges: (E, 2) mesh edges. When given, two candidates conflict if a member of one
            equals or neighbours a member of the other (chosen sets are two rings apart);
            otherwise only if they share a member.
        rounds: number of rank rounds (>= 1).

    Returns:
        (C,) bool mask of the chosen candidates.
    """
    C, k = members.shape  # noqa: N806
    chosen = np.zeros(C, dtype=bool)
    if C == 0:
        return chosen
    rank = unique_ranks(priority, rng)
    alive = np.ones(C, dtype=bool)
    if edges is not None:  # only edges at candidate vertices carry ranks or blocks
        touched = np.zeros(num_vertices, dtype=bool)
        touched[members.ravel()] = True
        edges = edges[touched[edges[:, 0]] | touched[edges[:, 1]]]
    for _ in range(max(int(rounds), 1)):
        live = np.flatnonzero(alive)
        if len(live) == 0:
            break
        best = np.zeros(num_vertices, dtype=np.int64)  # best live rank at each vertex
        np.maximum.at(best, members[live].ravel(), np.repeat(rank[live], k))
        if edges is not None:
            ring = best.copy()  # ... over each vertex's closed 1-ring
            np.maximum.at(ring, edges[:, 0], best[edges[:, 1]])
            np.maximum.at(ring, edges[:, 1], best[edges[:, 0]])
            best = ring
        win = live[best[members[live]].max(axis=1) == rank[live]]
        chosen[win] = True
        blocked = np.zeros(num_vertices, dtype=bool)
        blocked[members[win].ravel()] = True
        if edges is not None:
            near = blocked[edges[:, 0]] | blocked[edges[:, 1]]
            blocked[edges[near].ravel()] = True
        alive &= ~blocked[members].any(axis=1)
        alive[win] = False
    return chosen
