"""Palfinger's adaptive vertex step plus Adam on vertex colours (DESIGN §6), numpy.

All per-vertex optimizer state lives in the mesh's attribute table (``m1``, ``m2``, ``nu``,
``ref_len``, ``c_m1``, ``c_m2``) so that the remesher carries it through split and collapse
with the merge rules of :mod:`mitremesh.mesh` (second moments merge as ((√a+√b)/2)²).
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp

from ..config import OptimConfig
from ..geometry import nonfinite_rows
from ..mesh import Mesh
from .smoothing import HarmonicExtension, LaplacianSmoother

log = logging.getLogger(__name__)

#: CG tolerance of the gradient's smoothing: a few iterations from the Jacobi start already
#: act as the low-pass filter (5 iterations; 24 views 128², 150 steps: band 0.00542 and
#: cup 0.0143 with 0.3, 0.00545 and 0.0142-0.0146 with 0.1, 12 iterations).
GRADIENT_TOL = 0.3

STATE = {"m1": 3, "m2": 1, "nu": 1, "c_m1": 3, "c_m2": 3}

#: per-vertex column: the last smoothed position step, the start of the next step's solve
#: (the step's moments change by a fifth per step, so the previous solution is close).
#: 311k vertices, tolerance 0.1: 10 CG iterations from the Jacobi start, ITERS_WARM from it.
STEP_PREV = "step_prev"

#: per-vertex column: the exponential moving average of the positions in the final phase.
POSITION_EMA = "pos_ema"


def ramp(count: float, start: float, end: float) -> float:
    """0 up to ``start``, rising linearly to 1 at ``end`` (one step when ``end`` <= ``start``
    + 1), 1 after it: the shape of every schedule of a run (lr decay, pseudo-GT fade)."""
    return min(1.0, max(0.0, (count - start) / max(end - start, 1.0)))


def init_state(mesh: Mesh, ref_len: float) -> None:
    """Add zeroed optimizer columns and a constant ``ref_len`` to ``mesh`` (in place)."""
    for name, k in STATE.items():
        if name not in mesh.attrs:
            mesh.set_attr(name, np.zeros((mesh.V, k)))
    if "ref_len" not in mesh.attrs:
        mesh.set_attr("ref_len", np.full((mesh.V, 1), float(ref_len)))


class AdaptiveOptimizer:
    """One step updates positions and colours of a :class:`Mesh` in place.

    Args:
        cfg: optimizer settings.
        step: number of steps already taken (for bias correction and the lr ramp; restored
            from checkpoints).
        total_steps: steps of the whole run (for the final learning-rate decay).
        length_unit: the scene's bounding-box diagonal: gradients and the Laplacian term are
            expressed in a scene scaled to a unit diagonal, so that the same settings give
            the same run whatever the capture's units.
    """

    def __init__(
        self, cfg: OptimConfig, step: int = 0, total_steps: int = 0, length_unit: float = 1.0
    ):
        if not length_unit > 0:
            raise ValueError(f"AdaptiveOptimizer: length_unit must be > 0, got {length_unit}")
        self.cfg = cfg
        self.length_unit = float(length_unit)
        self.step_count = int(step)
        self.total_steps = int(total_steps)
        #: gradient rows dropped because they held NaN or infinity (never enter the state)
        self.dropped = {"positions": 0, "colors": 0}

    def _finite(self, grad: np.ndarray, name: str) -> np.ndarray:
        """``grad`` (V, k) with its non-finite rows set to zero (counted, warned once)."""
        bad = nonfinite_rows(grad)
        if not bad.any():
            return grad
        if not any(self.dropped.values()):
            log.warning(
                "%d of %d %s gradient rows are not finite (degenerate faces?); they are "
                "dropped, and the total is counted in stats.json",
                int(bad.sum()),
                len(grad),
                name,
            )
        self.dropped[name] += int(bad.sum())
        grad = grad.copy()
        grad[bad] = 0.0
        return grad

    def decay(self) -> float:
        """Learning-rate factor of the final phase: 1 until ``decay_start``·total steps, then
        linear down to ``decay_final`` at the last step (1 when total_steps is unknown)."""
        cfg = self.cfg
        if self.total_steps <= 0 or cfg.decay_start >= 1:
            return 1.0
        t = ramp(self.step_count, cfg.decay_start * self.total_steps, self.total_steps)
        return 1.0 + t * (cfg.decay_final - 1.0)

    def _lr(self) -> float:
        ramp = max(self.cfg.lr_ramp, 1)
        return self.cfg.lr * min(1.0, self.step_count / ramp) * self.decay()

    def step_positions(
        self,
        mesh: Mesh,
        grad: np.ndarray,
        lap: sp.csr_matrix | None,
        smoother: LaplacianSmoother | None = None,
        extension: HarmonicExtension | None = None,
    ) -> None:
        """Adaptive step of positions from the loss gradient ``grad`` (V, 3).

        ``lap`` is the uniform Laplacian (I - D⁻¹A) of the current topology: the ν-scaled
        term ``w_lap·ν·(v − mean of 1-ring)`` (lengths in units of ``length_unit``) is added
        to the gradient (None: ``cfg.w_lap`` must be 0). With a ``smoother``
        S = (I + λL)⁻¹ the step is smoothed after the per-vertex normalization, so the noise of the normalized directions cancels while
        smooth motion is kept; with ``cfg.smooth_gradient`` the gradient is smoothed before
        the moments too (LargeSteps' parametrization u = (I + λL)x has gradient S·∂x and
        step S·Δu). Smoothing the gradient leaks a small share of it to vertices no view
        sees, which a plain per-vertex normalization would turn into full-size steps; the
        normalization's floor ``cfg.step_floor`` (a fraction of the median RMS gradient)
        keeps those steps as small as their gradient. With an ``extension`` the steps of
        the vertices no view sees are then replaced by the harmonic extension of the
        others' (they move with the seen surface around them) plus ``cfg.unseen_own``
        times their own step normalized by the median RMS gradient instead of their own.
        """
        cfg = self.cfg
        b1, b2 = cfg.betas
        t = self.step_count
        unit = self.length_unit
        m1, m2, nu = mesh.attrs["m1"], mesh.attrs["m2"], mesh.attrs["nu"]
        g = grad * unit  # unit-scene gradient
        if cfg.w_lap > 0:
            if lap is None:
                raise ValueError("step_positions: w_lap > 0 needs the Laplacian lap")
            g += cfg.w_lap * nu * (lap @ mesh.positions) / unit
        g = self._finite(g, "positions")
        if smoother is not None and cfg.smooth_gradient:
            g = smoother.solve(g, tol=GRADIENT_TOL)
        # In place where an expression's temporaries would be (V, 3) (same values); g is
        # this step's own array (grad * unit above).
        if t > 1 and cfg.clip > 0:
            lim = np.divide(m1, 1 - b1 ** (t - 1))
            np.abs(lim, out=lim)
            lim *= cfg.clip
            # A component that has had no gradient yet (lim == 0) must not stay frozen.
            np.clip(g, -lim, lim, out=g, where=lim > 0)
        m1 *= b1
        m1 += (1 - b1) * g
        m2 *= b2
        m2 += (1 - b2) * np.einsum("ij,ij->i", g, g)[:, None]
        m1h = m1 / (1 - b1**t)
        rms = m2 / (1 - b2**t)
        np.sqrt(rms, out=rms)
        median_rms = float(np.median(rms))
        floor = cfg.step_floor * median_rms if cfg.step_floor > 0 else 0.0
        velocity = m1h / (rms + max(floor, 1e-8))
        nu[:] = np.sqrt(np.einsum("ij,ij->i", velocity, velocity))[:, None]
        velocity *= mesh.attrs["ref_len"]
        step = velocity
        if smoother is not None:
            prev = mesh.attrs.get(STEP_PREV)
            warm = prev if prev is not None and prev.any() else None
            step = smoother.solve(step, x0=warm)
            if prev is None:
                mesh.set_attr(STEP_PREV, step.copy())
            else:
                prev[:] = step
        if extension is not None:
            free = extension.free
            # never larger than a seen vertex's normalized step: an own gradient 3e4x the
            # median (DTU scan 65, visual hull, no masks) jumped half the diagonal
            scale = np.maximum(rms[free], max(median_rms, 1e-8))
            own = mesh.attrs["ref_len"][free] * m1h[free] / scale
            step = extension(step)
            step[free] += cfg.unseen_own * own
        mesh.positions -= self._lr() * step

    def average_positions(self, mesh: Mesh) -> None:
        """Update the moving average ``mesh.attrs[POSITION_EMA]`` of the positions with
        factor ``cfg.position_ema`` during the final learning-rate decay (started at the
        first decayed step; carried through remeshing like any column)."""
        beta = self.cfg.position_ema
        if not (beta > 0 and self.decay() < 1):
            return
        if POSITION_EMA not in mesh.attrs:
            mesh.set_attr(POSITION_EMA, mesh.positions.copy())
            return
        ema = mesh.attrs[POSITION_EMA]
        ema[:] = beta * ema + (1 - beta) * mesh.positions

    def step_colors(self, mesh: Mesh, grad: np.ndarray) -> None:
        """Adam step of ``mesh.attrs['color']`` from ``grad`` (V, 3), clamped to [0, 1]."""
        b1, b2 = self.cfg.color_betas
        t = self.step_count
        m1, m2 = mesh.attrs["c_m1"], mesh.attrs["c_m2"]
        grad = self._finite(grad, "colors")
        # In place, in the order of the textbook expressions (same values): at 307k
        # vertices the temporaries of those expressions cost more than the arithmetic.
        m1 *= b1
        m1 += (1 - b1) * grad
        m2 *= b2
        sq = (1 - b2) * grad
        sq *= grad
        m2 += sq
        den = np.divide(m2, 1 - b2**t, out=sq)
        np.sqrt(den, out=den)
        den += 1e-8
        upd = m1 / (1 - b1**t)
        upd /= den
        upd *= self.cfg.color_lr * self.decay()
        c = mesh.attrs["color"]
        np.subtract(c, upd, out=upd)
        np.clip(upd, 0.0, 1.0, out=c)

    def advance(self) -> None:
        """Start a new step (call once per iteration before step_positions/step_colors)."""
        self.step_count += 1

    def update_ref_len(self, mesh: Mesh, lo: float, hi: float) -> None:
        """ref_len ← clamp(ref_len·(1 + gain·(ν − ν_ref)), lo, hi), per vertex."""
        cfg = self.cfg
        r = mesh.attrs["ref_len"]
        r[:] = np.clip(r * (1 + cfg.gain * (mesh.attrs["nu"] - cfg.nu_ref)), lo, hi)
