"""Carrying per-vertex columns through a topology operation with their merge rules.

Every operation returns a parent map ``(V', 2)``: new vertex ``i`` is the merge of old
vertices ``parents[i, 0]`` and ``parents[i, 1]`` (equal for a plain copy). This is the
rule set of :meth:`mitremesh.mesh.Mesh.derive`; here a copied row is copied bit-exactly
(the ``rms`` rule would otherwise round it) and only merged rows are computed.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..mesh import Mesh, merge_columns


def carry_column(values: np.ndarray, parents: np.ndarray, rule: str = "mean") -> np.ndarray:
    """Follow one operation's parent map with one array.

    Args:
        values: (V, ...) per-vertex array of the old mesh.
        parents: (V', 2) int64 parent map of the operation.
        rule: merge rule of ``values`` (see :mod:`mitremesh.mesh`).

    Returns:
        (V', ...) array for the new mesh.
    """
    values = np.asarray(values)
    a, b = parents[:, 0], parents[:, 1]
    out = np.take(values, a, axis=0)  # faster than values[a] for 2-D arrays
    merged = np.flatnonzero(a != b)
    if len(merged):
        out[merged] = merge_columns(values, a[merged], b[merged], rule)
    return out


def carry_mesh(mesh: Mesh, parents: np.ndarray, faces: np.ndarray) -> Mesh:
    """The mesh whose vertex i merges ``parents[i]`` of ``mesh``; every column follows its rule.

    Args:
        mesh: the old mesh.
        parents: (V', 2) int64 parent map.
        faces: (F', 3) int64 faces of the new mesh.

    Returns:
        The new mesh (positions use the ``mean`` rule).
    """
    positions = carry_column(mesh.positions, parents, "mean")
    attrs = {k: carry_column(v, parents, mesh.rule(k)) for k, v in mesh.attrs.items()}
    return Mesh(positions, faces, attrs, dict(mesh.rules))


def identity_parents(num_vertices: int) -> np.ndarray:
    """(V, 2) int64 parent map of an operation that keeps every vertex."""
    idx = np.arange(num_vertices, dtype=np.int64)
    return np.stack([idx, idx], axis=1)


class Step(NamedTuple):
    """Result of one topology operation.

    Attributes:
        mesh: the new mesh (every attribute column carried).
        parents: (V', 2) int64 parent map into the old mesh's vertices.
        count: number of collapses / splits / flips done (removed vertices for pack).
    """

    mesh: Mesh
    parents: np.ndarray
    count: int
