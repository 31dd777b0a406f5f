"""Optimization layer: losses, the adaptive optimizer, the refinement loop, checkpoints."""
