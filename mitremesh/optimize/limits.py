"""How fine a run may make its mesh: edge-length bounds and a vertex budget, both from the
pixels of the training views (a vertex colour or an edge much finer than a photo pixel has
nothing in the photos to fit, yet costs every step).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from ..config import RefineConfig
from ..geometry import face_areas
from ..mesh import Mesh

log = logging.getLogger(__name__)


def active_edge_limits(cfg: RefineConfig, initial: Mesh, cams, diag: float) -> dict:
    """The reference-edge-length bounds a run enforces, and which setting set each.

    The pixel floor ``min_edge_pixels`` × the pixel footprint lifts ``lo`` above
    ``edge_limits[0]·diag`` when it is higher. When it lies above ``edge_limits[1]·diag``
    too (a preset's limits, the paper's, on photos too coarse for them), the floor wins:
    the pair moves up to (floor, floor × max/min), keeping its ratio, and a warning says
    what the preset's limits would cost. Measured (2026-12-24, band 24 views 256², good
    start, 300 steps, ``bench_refine.py --sections density``): the dtc limits held at
    0.5 / 1 vertex per px² of surface gave 52.6k / 105k vertices, Chamfer 0.00088 /
    0.00090 at 2.09 / 2.23 s a step; the pixel floor 34.2k vertices, 0.00083 at 1.08 s.
    ``min_edge_pixels`` = 0 keeps a preset's limits on any camera.

    Args:
        cfg: the run's settings (``edge_limits``, ``min_edge_pixels``).
        initial: the initial mesh (its centre's depth sets the pixel footprint).
        cams: the training cameras.
        diag: the initial mesh's bounding-box diagonal (world units).

    Returns:
        JSON-ready dict: ``lo``/``hi`` (world units), ``lo_frac``/``hi_frac`` (fractions of
        ``diag``), ``lo_source``/``hi_source`` (``"edge_limits"``, ``"min_edge_pixels"`` or
        ``"min_edge_pixels x edge_limits ratio"``), ``telc_min``/``telc_min_frac`` (how
        short texture may make an edge: ``telc_min_pixels`` pixels) and, with a floor,
        ``pixel_floor`` (world) and ``pixel_floor_frac``.
    """
    lo, hi = (float(x) * diag for x in cfg.edge_limits)
    out: dict = {"lo_source": "edge_limits", "hi_source": "edge_limits"}
    footprint = pixel_footprint(initial, cams)
    out.update(telc_min=cfg.telc_min_pixels * footprint)
    out.update(telc_min_frac=out["telc_min"] / diag)
    if cfg.min_edge_pixels > 0:
        floor = cfg.min_edge_pixels * footprint
        out.update(pixel_floor=floor, pixel_floor_frac=floor / diag)
        if floor > hi:
            ratio = hi / lo
            log.warning(
                "edge_limits (%g, %g) of the diagonal lie under the pixel floor (min_edge_pixels"
                " = %g: %.3g of the diagonal): the limits move up to (%.3g, %.3g), as fine as the"
                " photos resolve; min_edge_pixels = 0 keeps edge_limits, at about %.2gx the "
                "vertices and their cost per step",
                cfg.edge_limits[0],
                cfg.edge_limits[1],
                cfg.min_edge_pixels,
                floor / diag,
                floor / diag,
                floor * ratio / diag,
                (floor / hi) ** 2,
            )
            lo, out["lo_source"] = floor, "min_edge_pixels"
            hi, out["hi_source"] = floor * ratio, "min_edge_pixels x edge_limits ratio"
        elif floor > lo:
            lo, out["lo_source"] = floor, "min_edge_pixels"
    out.update(lo=lo, hi=hi, lo_frac=lo / diag, hi_frac=hi / diag)
    log.info(
        "edge limits: lo %.4g (%.3g of the diagonal, from %s), hi %.4g (%.3g, from %s)",
        lo,
        out["lo_frac"],
        out["lo_source"],
        hi,
        out["hi_frac"],
        out["hi_source"],
    )
    return out


def pixel_footprint(mesh: Mesh, cams) -> float:
    """Median over ``cams`` of the size of one pixel at the mesh centre's depth."""
    c = mesh.positions.mean(axis=0, keepdims=True)
    sizes = [float(cam.to_camera(c)[0, 2]) / cam.fx for cam in cams]
    return float(np.median(np.abs(sizes)))


def vertex_budget(cfg: RefineConfig, initial: Mesh, cams) -> dict:
    """The vertex cap of a run: ``cfg.vertex_budget`` vertices per square pixel of the
    initial mesh's surface (its area over the squared :func:`pixel_footprint`), and
    ``cfg.remesh.max_vertices``, whichever is lower (0 = no cap).

    Returns:
        JSON-ready dict: ``cap`` (vertices, 0 = none), ``surface_px`` (the surface in square
        pixels), ``per_px`` (``cfg.vertex_budget``), ``max_vertices``, ``source`` (which of
        the two set the cap) and ``hit_step`` (None until a remesh call reaches it).
    """
    footprint = pixel_footprint(initial, cams)
    area = float(face_areas(initial.positions, initial.faces).sum())
    surface_px = area / max(footprint, 1e-300) ** 2
    caps = {}
    if cfg.vertex_budget > 0:
        caps["vertex_budget"] = max(int(math.ceil(cfg.vertex_budget * surface_px)), initial.V)
    if cfg.remesh.max_vertices > 0:
        caps["max_vertices"] = int(cfg.remesh.max_vertices)
    source = min(caps, key=caps.get) if caps else None
    out = {
        "cap": caps.get(source, 0),
        "surface_px": surface_px,
        "per_px": float(cfg.vertex_budget),
        "max_vertices": int(cfg.remesh.max_vertices),
        "source": source,
        "hit_step": None,
    }
    log.info(
        "vertex cap %s (%s; the surface spans %.0f px² of the training views)",
        out["cap"] or "none",
        source or "off",
        surface_px,
    )
    return out
