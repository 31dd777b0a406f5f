"""Chamfer distance with a physical scale and a reporting unit (DTC style, layer 8).

Benchmarks such as the Digital Twin Catalog report the Chamfer distance between a
reconstructed and a scanned mesh in physical units (and often multiplied by a power of
ten), others as a fraction of the object size, some with squared distances. This module
computes all of them from one set of area-weighted surface samples:

- ``scale`` converts scene units to metres; ``unit`` picks the reported unit (``scene``,
  ``m``, ``cm``, ``mm``, ``um``) or ``diag`` (fraction of the GT bounding-box diagonal);
- ``squared`` averages squared distances; ``reduction`` combines the two directions by
  their ``mean`` or ``sum``;
- ``cap`` (in the reported unit) clips or drops outliers; ``threshold`` sets the F-score.
"""

from __future__ import annotations

import numpy as np

from ..config import ChamferConfig
from ..geometry import bbox_diagonal
from ..mesh import Mesh
from ..metrics import capped_mean, nearest_distances, precision_recall, surface_points
from .observed import observed_samples

#: metres -> unit factors of the metric units
UNITS = {"m": 1.0, "cm": 100.0, "mm": 1000.0, "um": 1e6}


def unit_factor(cfg: ChamferConfig, gt_positions: np.ndarray) -> float:
    """Multiplier from scene coordinates to the reported unit."""
    if cfg.unit == "scene":
        return 1.0
    if cfg.unit == "diag":
        return 1.0 / bbox_diagonal(gt_positions)
    if cfg.unit in UNITS:
        if not cfg.scale > 0:
            raise ValueError(f"ChamferConfig.scale must be > 0 (metres per unit), got {cfg.scale}")
        return cfg.scale * UNITS[cfg.unit]
    raise ValueError(
        f"ChamferConfig.unit: expected one of scene, diag, {', '.join(UNITS)}; got {cfg.unit!r}"
    )


def chamfer_scaled(rec, gt, cfg: ChamferConfig | None = None, cameras=None) -> dict:
    """Chamfer distance of reconstruction ``rec`` against ground truth ``gt``.

    Args:
        rec, gt: :class:`~mitremesh.mesh.Mesh` (sampled ``cfg.samples`` times, area
            weighted) or (N, 3) point arrays (used as they are), in scene units.
        cfg: scale, unit, cap, threshold, squared/reduction (see the module doc).
        cameras: when given, only the surface these cameras observe counts
            (:mod:`.observed`; ``gt`` must then be a mesh): the result also holds
            ``observed_gt_fraction`` and ``observed_rec_fraction``.

    Returns:
        dict with ``accuracy`` (rec -> gt), ``completeness`` (gt -> rec), ``chamfer``
        (their mean or sum), ``precision``, ``recall``, ``fscore``, ``threshold`` (in the
        unit), ``unit`` and ``factor`` (scene -> unit multiplier).
    """
    cfg = cfg or ChamferConfig()
    if cfg.samples <= 0:
        raise ValueError(f"ChamferConfig.samples must be > 0, got {cfg.samples}")
    if cfg.reduction not in ("mean", "sum"):
        raise ValueError(f"ChamferConfig.reduction: expected mean or sum, got {cfg.reduction!r}")
    if cfg.cap_mode not in ("clip", "drop"):
        raise ValueError(f"ChamferConfig.cap_mode: expected clip or drop, got {cfg.cap_mode!r}")
    pa, _ = surface_points(rec, cfg.samples, cfg.seed, "rec")
    pb, gt_pos = surface_points(gt, cfg.samples, cfg.seed + 1, "gt")
    extra: dict = {}
    if cameras is not None:
        if not isinstance(gt, Mesh):
            raise ValueError("chamfer_scaled: the observed surface needs gt as a Mesh")
        pa, pb, extra = observed_samples(pa, pb, gt, cameras)
    k = unit_factor(cfg, gt_pos)
    thr = cfg.threshold if cfg.threshold is not None else 0.01 * bbox_diagonal(gt_pos) * k
    d_ab, d_ba = nearest_distances(pa * k, pb * k, rec, gt, scale=k)  # in the unit
    acc = capped_mean(d_ab, cfg.cap, cfg.cap_mode, cfg.squared)
    comp = capped_mean(d_ba, cfg.cap, cfg.cap_mode, cfg.squared)
    return {
        "accuracy": acc,
        "completeness": comp,
        "chamfer": acc + comp if cfg.reduction == "sum" else 0.5 * (acc + comp),
        **precision_recall(d_ab, d_ba, thr),
        "threshold": float(thr),
        "unit": cfg.unit + ("^2" if cfg.squared else ""),
        "factor": float(k),
        **extra,
    }
