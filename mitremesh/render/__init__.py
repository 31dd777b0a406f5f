"""Rendering layer: scene assembly, the vertex-colour integrator, view batches, visibility."""
