"""Rendering layer: scene assembly, the vertex-colour integrator, view batches, visibility."""

from . import integrator as integrator  # registers the vcolor_projective plugin factory
