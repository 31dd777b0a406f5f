"""Stop a refinement run whose mesh runs away (grows into the background, splits without end).

A run that refines an object keeps its surface near the initial one: its bounding box moves
by a few edge lengths, its vertex count stays near what the photos support. A run whose
surface spreads over the background (a capture without masks, a background setting that
does not match the photos) or whose splits run away drifts far from both, and every step
after that costs more and is wasted. :class:`RunawayGuard` checks each step and raises
:class:`RunawayError`, an :class:`~mitremesh.errors.InputError` (the CLI prints it as one
line, exit code 2), whose message names the likely cause and how to continue; the run
checks before it writes a checkpoint, so the one on disk is the last good state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..geometry import bounding_box

_AXES = ("x", "y", "z")


class RunawayError(InputError):
    """A refinement run stopped by :class:`RunawayGuard` (the message says why)."""


@dataclass
class RunawayGuard:
    """Limits of a run, from its initial mesh.

    Attributes:
        lo, hi: (3,) corners of the initial mesh's bounding box.
        diag: its diagonal.
        max_vertices: the vertex count above which the run stops (0 = no limit).
        bbox_frac: how far (fraction of ``diag``) the box may grow beyond the initial one
            on any side (0 = no limit).
        masked: every training view has a mask (for the message).
    """

    lo: np.ndarray
    hi: np.ndarray
    diag: float
    max_vertices: int
    bbox_frac: float
    masked: bool

    @classmethod
    def for_run(
        cls, initial_positions: np.ndarray, supported: float, cfg, masked: bool
    ) -> RunawayGuard:
        """The guard of a run: ``cfg.runaway_vertices`` times the larger of the initial
        vertex count and ``supported`` (the vertices the photos support: one per square
        pixel of the initial surface, :func:`.limits.vertex_budget`'s ``surface_px``),
        and ``cfg.runaway_bbox``."""
        p = np.asarray(initial_positions, np.float64)
        lo, hi = bounding_box(p)
        base = max(len(p), int(math.ceil(supported)))
        limit = int(math.ceil(cfg.runaway_vertices * base)) if cfg.runaway_vertices > 0 else 0
        diag = float(np.linalg.norm(hi - lo))
        return cls(lo, hi, diag, limit, float(cfg.runaway_bbox), masked)

    def growth(self, positions: np.ndarray) -> tuple[float, str]:
        """How far (fraction of the initial diagonal) ``positions`` (V, 3) reach beyond
        the initial box, and on which sides (e.g. ``"+x, -z"``)."""
        lo, hi = bounding_box(positions)
        over = np.stack([self.lo - lo, hi - self.hi]) / self.diag
        worst = float(over.max())
        sides = [f"{'-+'[s]}{_AXES[a]}" for s, a in zip(*np.nonzero(over > 0.5 * worst))]
        return worst, ", ".join(sides)

    def check(self, positions: np.ndarray, step: int, checkpoint: str) -> None:
        """Raise :class:`RunawayError` when the mesh (``positions`` (V, 3)) at ``step`` has
        passed a limit; ``checkpoint`` says what is kept (e.g. "the checkpoint of step 200
        in out/checkpoint.npz")."""
        V = len(positions)
        if self.max_vertices and V > self.max_vertices:
            what = f"the mesh has {V} vertices (limit {self.max_vertices}, runaway_vertices)"
            cause = (
                "the splits run away (texture density on a noisy background?); lower "
                "vertex_budget or remesh.max_vertices"
            )
            raise RunawayError(self._message(step, what, cause, checkpoint))
        if self.bbox_frac > 0:
            worst, sides = self.growth(positions)
            if worst > self.bbox_frac:
                what = (
                    f"its bounding box grew {100 * worst:.1f}% of the initial diagonal beyond "
                    f"the initial mesh's ({sides}; limit {100 * self.bbox_frac:g}%, runaway_bbox)"
                )
                raise RunawayError(self._message(step, what, self._bbox_cause(), checkpoint))

    def _bbox_cause(self) -> str:
        if self.masked:
            return (
                "the surface is likely growing into the background: check that the masks "
                "cover the object and that the background (stats.json) matches the photos "
                "(--background R,G,B)"
            )
        return (
            "the surface is likely growing into the background, as no mask tells the "
            "object from it: add masks (a mask/ folder), give a plain backdrop's colour "
            "(--background R,G,B), or lower loss.trust_px in a --config file"
        )

    @staticmethod
    def _message(step: int, what: str, cause: str, checkpoint: str) -> str:
        return (
            f"refine stopped at step {step}: {what}; {cause} (or raise the limit, 0 = off); "
            f"{checkpoint}"
        )


__all__ = ["RunawayError", "RunawayGuard"]
