"""Gaussians bound one-to-one to mesh vertices, and mesh-driven deformation (layer 4)."""

from __future__ import annotations

from .binding import VertexFrames, bind_gaussians, vertex_frames
from .deform import bend, deform, displace, load_displacement, scale, twist

__all__ = [
    "VertexFrames",
    "bend",
    "bind_gaussians",
    "deform",
    "displace",
    "load_displacement",
    "scale",
    "twist",
    "vertex_frames",
]
