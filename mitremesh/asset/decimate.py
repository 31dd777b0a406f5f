"""Quadric-error decimation to a face budget (pymeshlab), checked to stay a manifold.

The library is pymeshlab (MeshLab's ``meshing_decimation_quadric_edge_collapse``, from
vcglib): it keeps open boundaries in place (``preserveboundary``), refuses collapses that
change the topology (``preservetopology``: the link condition, so no non-manifold edge
appears) or flip a face normal (``preservenormal``), and weighs planar quadrics so that flat
regions do not grow slivers. fast-simplification, the lighter alternative, checks none of
these; on a real capture its output had non-manifold edges that our loader refuses.

The result goes through :func:`mitremesh.mesh.validate` with repair (degenerate and
duplicate faces, unreferenced vertices). Should non-manifold edges remain, the faces on
them are dropped and the mesh is validated again; if that still fails, the
:class:`~mitremesh.mesh.MeshError` reaches the caller (nothing is written).
"""

from __future__ import annotations

import logging

import numpy as np

from ..geometry import edge_table
from ..mesh import Mesh, MeshError, validate

log = logging.getLogger(__name__)


def _nonmanifold_faces(faces: np.ndarray) -> np.ndarray:
    """(F,) bool: faces with an edge shared by more than two faces."""
    table = edge_table(faces, int(faces.max()) + 1)
    return (table.count > 2)[table.face_edges].any(axis=1)


def _quadric_collapse(positions: np.ndarray, faces: np.ndarray, target: int):
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(positions, np.float64), np.asarray(faces, np.int32)))
    ms.meshing_decimation_quadric_edge_collapse(
        targetfacenum=int(target),
        preserveboundary=True,
        boundaryweight=2.0,
        preservetopology=True,
        preservenormal=True,
        optimalplacement=True,
        planarquadric=True,
        qualitythr=0.3,
        autoclean=True,
    )
    m = ms.current_mesh()
    return m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64)


def decimate(mesh: Mesh, faces: int) -> tuple[Mesh, list[str]]:
    """``mesh`` decimated to at most about ``faces`` faces (geometry only, no attributes).

    A mesh already at or below the budget is returned as it is (positions and faces).

    Returns:
        (light, report): the validated manifold mesh and one line per repair made.

    Raises:
        ValueError: ``faces`` below 4. MeshError: the result is not a manifold mesh.
    """
    if faces < 4:
        raise ValueError(f"faces: expected at least 4, got {faces}")
    if mesh.F <= faces:
        return Mesh(mesh.positions, mesh.faces), [f"kept all {mesh.F} faces (budget {faces})"]
    pos, tri = _quadric_collapse(mesh.positions, mesh.faces, faces)
    report = [f"decimated {mesh.F} -> {len(tri)} faces (quadric error, pymeshlab)"]
    light = Mesh(pos, tri)
    try:
        light, fixes = validate(light, source="decimated mesh", repair=True)
    except MeshError:
        bad = _nonmanifold_faces(light.faces)
        report.append(f"dropped {int(bad.sum())} faces on non-manifold edges")
        light, fixes = validate(Mesh(pos, tri[~bad]), source="decimated mesh", repair=True)
    for line in report + fixes:
        log.info("%s", line)
    return light, report + fixes
