"""The remesh orchestrator: collapse -> split -> pack -> (every m-th call) flip -> order.

Thresholds come from the mesh's ``ref_len`` column, ε and (with TELC on) its ``density``
column; they are recomputed after the collapse because merged vertices carry merged
``ref_len`` / ``density`` values.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from ..config import RemeshConfig
from ..errors import InputError
from ..geometry import EdgeTable
from ..mesh import Mesh
from .carry import carry_column
from .collapse import collapse_edges
from .flip import flip_edges
from .order import spatial_order
from .pack import pack
from .split import split_edges
from .thresholds import mesh_thresholds
from .topology import build_topology

log = logging.getLogger(__name__)


@dataclass
class RemeshReport:
    """What one :func:`remesh` call did.

    Attributes:
        collapsed, split, flipped: operation counts.
        vertices_before, faces_before, vertices_after, faces_after: mesh sizes.
        parents: operation name -> (V_op, 2) int64 parent map, in the order applied
            ("collapse", "split", "pack", when flips ran "flip", and with
            ``cfg.spatial_order`` "order").
        seconds: operation name -> wall time in seconds.
    """

    collapsed: int = 0
    split: int = 0
    flipped: int = 0
    vertices_before: int = 0
    faces_before: int = 0
    vertices_after: int = 0
    faces_after: int = 0
    parents: dict[str, np.ndarray] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)

    def carry(self, values: np.ndarray, rule: str = "mean") -> np.ndarray:
        """Carry any per-vertex array of the input mesh to the output mesh.

        Args:
            values: (V_before, ...) array.
            rule: its merge rule ("mean", "rms", "max", "min").

        Returns:
            (V_after, ...) array, merged exactly as the mesh's own columns.
        """
        values = np.asarray(values)
        if values.shape[0] != self.vertices_before:
            raise ValueError(
                f"carry: expected {self.vertices_before} rows (vertices before remeshing), "
                f"got {values.shape[0]}"
            )
        for parents in self.parents.values():
            values = carry_column(values, parents, rule)
        return values

    def counts(self) -> dict[str, int]:
        """The integer fields as a dict (for logs and metrics)."""
        names = ("collapsed", "split", "flipped", "vertices_before", "faces_before")
        names += ("vertices_after", "faces_after")
        return {k: int(getattr(self, k)) for k in names}


def flip_due(cfg: RemeshConfig, call_index: int, flip: bool | None = None) -> bool:
    """Whether call number ``call_index`` (0-based) runs flips."""
    if flip is not None:
        return bool(flip)
    m = int(cfg.flip_every)
    return m > 0 and call_index % m == m - 1


def split_budget(cfg: RemeshConfig, vertices_before: int, live: int) -> int | None:
    """How many vertices a split may add given ``max_vertices`` and ``max_growth``."""
    caps = []
    if cfg.max_vertices > 0:
        caps.append(cfg.max_vertices - live)
    if cfg.max_growth > 0:
        caps.append(int(np.floor(cfg.max_growth * vertices_before)) - live)
    return max(min(caps), 0) if caps else None


def remesh(
    mesh: Mesh,
    cfg: RemeshConfig,
    call_index: int = 0,
    flip: bool | None = None,
    min_length: float = 0.0,
    table: EdgeTable | None = None,
) -> tuple[Mesh, RemeshReport]:
    """One remeshing pass: collapse, split, pack, and flips when due.

    Args:
        mesh: the mesh; ``mesh.attrs["ref_len"]`` (V, 1) is required, ``density`` (V, 1)
            is used when present and ``cfg.use_density``; every column is carried with its
            merge rule.
        cfg: thresholds (ε, density floor), flip schedule, vertex caps and seed.
        call_index: 0-based number of this call (seeds the RNG, schedules flips).
        flip: force flips on (True) or off (False); None follows ``cfg.flip_every``.
        min_length: texture density shortens no target edge length below this (world
            units; :func:`~mitremesh.remesh.thresholds.vertex_thresholds`).
        table: the :func:`~mitremesh.geometry.edge_table` of ``mesh.faces``, when the
            caller has it (saves building it again for the collapses).

    Returns:
        (new mesh, report). The same inputs give the same result.

    Raises:
        InputError: when ``ref_len`` is missing or invalid, or seed / call_index < 0.
    """
    if int(cfg.seed) < 0 or int(call_index) < 0:
        raise InputError(
            f"remesh: RemeshConfig.seed and call_index must be >= 0, got {cfg.seed}, {call_index}"
        )
    lo, _ = mesh_thresholds(mesh, cfg, min_length)
    rng = np.random.default_rng([int(cfg.seed), int(call_index)])
    rep = RemeshReport(vertices_before=mesh.V, faces_before=mesh.F)
    if mesh.F == 0:
        rep.vertices_after, rep.faces_after = mesh.V, mesh.F
        return mesh, rep

    t = time.perf_counter()
    topo = None if table is None else build_topology(mesh.faces, mesh.V, table)
    mesh, rep.parents["collapse"], rep.collapsed = collapse_edges(
        mesh, lo, rng=rng, shortest_prob=cfg.shortest_prob, topology=topo
    )
    rep.seconds["collapse"] = time.perf_counter() - t

    t = time.perf_counter()
    _, hi = mesh_thresholds(mesh, cfg, min_length)
    budget = split_budget(cfg, rep.vertices_before, mesh.V - rep.collapsed)
    mesh, rep.parents["split"], rep.split = split_edges(mesh, hi, max_new=budget)
    rep.seconds["split"] = time.perf_counter() - t

    t = time.perf_counter()
    mesh, rep.parents["pack"], _ = pack(mesh)
    rep.seconds["pack"] = time.perf_counter() - t

    if flip_due(cfg, call_index, flip):
        t = time.perf_counter()
        mesh, rep.parents["flip"], rep.flipped = flip_edges(mesh, rng=rng)
        rep.seconds["flip"] = time.perf_counter() - t

    if cfg.spatial_order:
        t = time.perf_counter()
        mesh, rep.parents["order"], _ = spatial_order(mesh)
        rep.seconds["order"] = time.perf_counter() - t

    rep.vertices_after, rep.faces_after = mesh.V, mesh.F
    log.debug("remesh call %d: %s", call_index, rep.counts())
    return mesh, rep
