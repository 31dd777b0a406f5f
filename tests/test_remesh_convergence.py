"""Repeated remeshing with a fixed reference length brings >= 95% of edges into [lo, hi]."""

from __future__ import annotations

import numpy as np
import pytest
from _remesh_meshes import grid, hemisphere, icosphere, torus

from mitremesh.config import RemeshConfig
from mitremesh.mesh import Mesh
from mitremesh.remesh import build_topology, mesh_thresholds, remesh

SHAPES = {
    "icosphere": lambda: icosphere(3),
    "torus": lambda: torus(40, 16),
    "grid": lambda: grid(20, 20),
    "hemisphere": lambda: hemisphere(3),
}


def fraction_in_range(mesh: Mesh, cfg: RemeshConfig) -> float:
    lo, hi = mesh_thresholds(mesh, cfg)
    e = build_topology(mesh.faces, mesh.V).edges
    length = np.linalg.norm(mesh.positions[e[:, 0]] - mesh.positions[e[:, 1]], axis=1)
    lo_e, hi_e = 0.5 * (lo[e[:, 0]] + lo[e[:, 1]]), 0.5 * (hi[e[:, 0]] + hi[e[:, 1]])
    return float(np.mean((length >= lo_e) & (length <= hi_e)))


def mean_edge(P: np.ndarray, F: np.ndarray) -> float:  # noqa: N803
    e = build_topology(F, len(P)).edges
    return float(np.linalg.norm(P[e[:, 0]] - P[e[:, 1]], axis=1).mean())


@pytest.mark.parametrize("shape", sorted(SHAPES))
@pytest.mark.parametrize("scale", [0.3, 0.5, 2.0, 3.0])
def test_fixed_ref_len_converges(shape, scale):
    P, F = SHAPES[shape]()  # noqa: N806
    ref = scale * mean_edge(P, F)
    mesh = Mesh(P, F, {"ref_len": np.full(len(P), ref)})
    cfg = RemeshConfig(seed=1)
    start = fraction_in_range(mesh, cfg)
    for call in range(20):
        mesh, _ = remesh(mesh, cfg, call)
    assert start < 0.9  # the mesh has to change to pass
    assert fraction_in_range(mesh, cfg) >= 0.95


def test_spatially_varying_ref_len_converges():
    P, F = torus(48, 20)  # noqa: N806

    def field(p: np.ndarray) -> np.ndarray:  # 0.03 .. 0.09 around the ring
        return 0.06 + 0.03 * np.sin(2 * np.arctan2(p[:, 1], p[:, 0]))

    mesh = Mesh(P, F, {"ref_len": field(P)})
    cfg = RemeshConfig(seed=2)
    for call in range(20):
        mesh, _ = remesh(mesh, cfg, call)
        mesh.set_attr("ref_len", field(mesh.positions))  # as the optimizer would update it
    assert fraction_in_range(mesh, cfg) >= 0.95
    # the fine side really is finer
    e = build_topology(mesh.faces, mesh.V).edges
    mid = 0.5 * (mesh.positions[e[:, 0]] + mesh.positions[e[:, 1]])
    length = np.linalg.norm(mesh.positions[e[:, 0]] - mesh.positions[e[:, 1]], axis=1)
    f = field(mid)
    assert length[f < 0.04].mean() < 0.6 * length[f > 0.08].mean()
