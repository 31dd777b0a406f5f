"""Pack (DESIGN §5): drop deleted faces and unreferenced vertices in one compaction."""

from __future__ import annotations

import numpy as np

from ..mesh import Mesh
from .carry import Step


def pack(mesh: Mesh) -> Step:
    """Remove degenerate faces (a repeated or negative index) and unreferenced vertices.

    Every attribute column is compacted with the same vertex mask.

    Args:
        mesh: the mesh.

    Returns:
        Step: packed mesh, parent map (V', 2) (both columns = old index), number of
        vertices removed.
    """
    f = mesh.faces
    alive = (f >= 0).all(axis=1)
    alive &= (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])
    faces = f[alive] if not alive.all() else f
    used = np.zeros(mesh.V, dtype=bool)
    used[faces.ravel()] = True
    kept = np.flatnonzero(used)
    parents = np.stack([kept, kept], axis=1)
    if len(kept) == mesh.V and faces is f:
        return Step(mesh, parents, 0)
    new_index = np.full(mesh.V, -1, dtype=np.int64)
    new_index[kept] = np.arange(len(kept))
    out = Mesh(
        np.take(mesh.positions, kept, axis=0),
        new_index[faces],
        {k: np.take(v, kept, axis=0) for k, v in mesh.attrs.items()},
        dict(mesh.rules),
    )
    return Step(out, parents, int(mesh.V - len(kept)))
