"""Vectorized remeshing (DESIGN §5): collapse, split, flip and pack on numpy arrays.

Every operation takes a :class:`~mitremesh.mesh.Mesh` and returns a :class:`Step`
``(mesh, parents, count)``; ``parents`` (V', 2) says which old vertices each new vertex
merges, and every attribute column follows with its merge rule. :func:`remesh` runs one
full pass (collapse -> split -> pack -> flip every m-th call).
"""

from __future__ import annotations

from .carry import Step, carry_column, carry_mesh
from .collapse import collapse_degenerate, collapse_edges, degenerate_faces
from .flip import flip_edges
from .pack import pack
from .remesh import RemeshReport, flip_due, remesh
from .split import split_edges
from .thresholds import mesh_thresholds, vertex_thresholds
from .topology import Topology, build_topology, directed_edges_unique

__all__ = [
    "collapse_degenerate",
    "degenerate_faces",
    "RemeshReport",
    "Step",
    "Topology",
    "build_topology",
    "carry_column",
    "carry_mesh",
    "collapse_edges",
    "directed_edges_unique",
    "flip_due",
    "flip_edges",
    "mesh_thresholds",
    "pack",
    "remesh",
    "split_edges",
    "vertex_thresholds",
]
