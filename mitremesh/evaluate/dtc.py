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
from scipy.spatial import cKDTree

from ..config import ChamferConfig
from ..geometry import bbox_diagonal, sample_surface
from ..mesh import Mesh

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


def _samples(x, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(samples (N, 3), reference positions) of a Mesh or an (N, 3) point array."""
    if isinstance(x, Mesh):
        if x.F == 0:
            raise ValueError("chamfer: a mesh without faces cannot be sampled")
        return sample_surface(x.positions, x.faces, count, seed)[0], x.positions
    pts = np.asarray(x, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or not len(pts):
        raise ValueError(f"chamfer: expected a Mesh or a non-empty (N, 3) array, got {pts.shape}")
    return pts, pts


def _reduce(d: np.ndarray, cfg: ChamferConfig) -> float:
    if cfg.cap is not None:
        if cfg.cap_mode == "clip":
            d = np.minimum(d, cfg.cap)
        elif cfg.cap_mode == "drop":
            d = d[d <= cfg.cap]
            if not len(d):
                return float(cfg.cap**2 if cfg.squared else cfg.cap)
        else:
            raise ValueError(f"ChamferConfig.cap_mode: expected clip or drop, got {cfg.cap_mode!r}")
    return float(np.mean(d**2) if cfg.squared else np.mean(d))


def chamfer_scaled(rec, gt, cfg: ChamferConfig | None = None) -> dict:
    """Chamfer distance of reconstruction ``rec`` against ground truth ``gt``.

    Args:
        rec, gt: :class:`~mitremesh.mesh.Mesh` (sampled ``cfg.samples`` times, area
            weighted) or (N, 3) point arrays (used as they are), in scene units.
        cfg: scale, unit, cap, threshold, squared/reduction (see the module doc).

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
    pa, _ = _samples(rec, cfg.samples, cfg.seed)
    pb, gt_pos = _samples(gt, cfg.samples, cfg.seed + 1)
    k = unit_factor(cfg, gt_pos)
    pa, pb = pa * k, pb * k
    d_ab = cKDTree(pb).query(pa, k=1)[0]  # (Na,) in the unit
    d_ba = cKDTree(pa).query(pb, k=1)[0]  # (Nb,)
    acc, comp = _reduce(d_ab, cfg), _reduce(d_ba, cfg)
    thr = cfg.threshold if cfg.threshold is not None else 0.01 * bbox_diagonal(gt_pos) * k
    prec, rec_ = float(np.mean(d_ab < thr)), float(np.mean(d_ba < thr))
    return {
        "accuracy": acc,
        "completeness": comp,
        "chamfer": acc + comp if cfg.reduction == "sum" else 0.5 * (acc + comp),
        "precision": prec,
        "recall": rec_,
        "fscore": 2 * prec * rec_ / (prec + rec_) if prec + rec_ > 0 else 0.0,
        "threshold": float(thr),
        "unit": cfg.unit + ("^2" if cfg.squared else ""),
        "factor": float(k),
    }
