"""Edge limits that act (issue #12): the pixel floor never lifts a preset's maximum, the
active bounds are reported, and the vertex count follows the limits (Table 6 analogue)."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from mitremesh import config
from mitremesh.io.camera import orbit_cameras
from mitremesh.mesh import Mesh
from mitremesh.optimize.refine import active_edge_limits, pixel_footprint, vertex_budget


def _cube() -> Mesh:
    v = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    f = np.array(
        [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1]]
        + [[2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    )
    return Mesh(v.astype(np.float64), f)


@pytest.fixture
def setup():
    mesh = _cube()
    cams = orbit_cameras(6, radius=3.0, width=64, height=64)
    return mesh, cams, float(np.sqrt(3.0)), pixel_footprint(mesh, cams)


def test_pixel_floor_above_the_max_moves_the_limits_up_and_warns(setup, caplog):
    mesh, cams, diag, foot = setup
    cfg = config.preset("dtu")  # the paper's DTU limits, far below 2 px on 64x64 views
    floor = cfg.min_edge_pixels * foot
    assert floor > cfg.edge_limits[1] * diag
    with caplog.at_level(logging.WARNING, logger="mitremesh.optimize.limits"):
        lim = active_edge_limits(cfg, mesh, cams, diag)
    ratio = cfg.edge_limits[1] / cfg.edge_limits[0]
    assert lim["lo"] == pytest.approx(floor) and lim["hi"] == pytest.approx(floor * ratio)
    assert lim["lo_source"] == "min_edge_pixels"
    assert lim["hi_source"] == "min_edge_pixels x edge_limits ratio"
    assert lim["pixel_floor"] == pytest.approx(floor)
    assert "lie under the pixel floor" in caplog.text and "min_edge_pixels = 0" in caplog.text
    cfg.min_edge_pixels = 0.0  # the way to keep the preset's limits on any camera
    kept = active_edge_limits(cfg, mesh, cams, diag)
    assert (kept["lo_frac"], kept["hi_frac"]) == pytest.approx(cfg.edge_limits)


def test_pixel_floor_between_the_limits_lifts_only_lo(setup):
    mesh, cams, diag, foot = setup
    floor = 2.0 * foot
    cfg = config.RefineConfig(edge_limits=(0.5 * floor / diag, 4 * floor / diag))
    lim = active_edge_limits(cfg, mesh, cams, diag)
    assert lim["lo"] == pytest.approx(floor) and lim["lo_source"] == "min_edge_pixels"
    assert lim["hi_frac"] == pytest.approx(cfg.edge_limits[1])
    assert lim["lo_frac"] == pytest.approx(floor / diag)


def test_without_a_floor_the_limits_are_the_settings(setup):
    mesh, cams, diag, _ = setup
    cfg = config.RefineConfig(edge_limits=(0.01, 0.1), min_edge_pixels=0.0)
    lim = active_edge_limits(cfg, mesh, cams, diag)
    assert (lim["lo_frac"], lim["hi_frac"]) == pytest.approx((0.01, 0.1))
    assert lim["lo_source"] == lim["hi_source"] == "edge_limits" and "pixel_floor" not in lim


def test_the_texture_bound_is_telc_min_pixels_pixels(setup):
    mesh, cams, diag, foot = setup
    lim = active_edge_limits(config.RefineConfig(telc_min_pixels=1.5), mesh, cams, diag)
    assert lim["telc_min"] == pytest.approx(1.5 * foot)
    assert lim["telc_min_frac"] == pytest.approx(1.5 * foot / diag)
    assert (
        active_edge_limits(config.RefineConfig(telc_min_pixels=0), mesh, cams, diag)["telc_min"]
        == 0.0
    )
    with pytest.raises(config.ConfigError, match="telc_min_pixels"):
        config.RefineConfig(telc_min_pixels=-1)


def test_the_vertex_budget_follows_the_pixels(setup):
    mesh, cams, _, foot = setup
    cfg = config.RefineConfig(vertex_budget=2.0)
    cfg.remesh.max_vertices = 0
    small = vertex_budget(cfg, mesh, cams)
    large = vertex_budget(cfg, mesh, orbit_cameras(6, radius=3.0, width=128, height=128))
    assert small["surface_px"] == pytest.approx(6.0 / foot**2)  # the cube's area in px²
    assert small["cap"] == int(np.ceil(2.0 * small["surface_px"]))
    assert large["surface_px"] == pytest.approx(4 * small["surface_px"], rel=0.01)
    assert small["source"] == "vertex_budget" and small["hit_step"] is None
    for s in (0.1, 10.0):  # world units x s: the same budget
        scaled = Mesh(mesh.positions * s, mesh.faces)
        cams_s = [c.in_units(s) for c in cams]
        assert vertex_budget(cfg, scaled, cams_s)["surface_px"] == pytest.approx(
            small["surface_px"]
        )
    cfg.remesh.max_vertices = 100  # the lower of the two caps holds
    capped = vertex_budget(cfg, mesh, cams)
    assert (capped["cap"], capped["source"]) == (100, "max_vertices")
    cfg.vertex_budget, cfg.remesh.max_vertices = 0.0, 0
    assert vertex_budget(cfg, mesh, cams)["cap"] == 0  # both off: no cap
    cfg.vertex_budget = 1e-9  # never below the initial mesh's own count
    assert vertex_budget(cfg, mesh, cams)["cap"] == mesh.V


@pytest.mark.slow
def test_vertex_count_follows_the_edge_limits(tmp_path, mi):
    """Table 6 analogue on a tiny generated scene: smaller limits, more vertices."""
    from mitremesh.io.meshes import load_mesh
    from mitremesh.optimize.refine import refine
    from mitremesh.pipeline import load_capture
    from mitremesh.render.renderer import MeshRenderer
    from mitremesh.scenegen import SceneConfig, make_scene

    meta = make_scene("band", tmp_path, SceneConfig(views=8, resolution=32, spp=2))
    cap = load_capture(tmp_path)
    init = load_mesh(tmp_path / meta["init_mesh"])
    renderer = MeshRenderer([v.camera for v in cap.views])
    counts = []
    for lo, hi in ((0.04, 0.4), (0.01, 0.1), (0.004, 0.04)):
        cfg = config.preset("fast")
        cfg.iterations, cfg.remesh_every, cfg.checkpoint_every = 20, 2, 0
        cfg.edge_limits, cfg.min_edge_pixels, cfg.init_edge = (lo, hi), 0.0, (lo * hi) ** 0.5
        cfg.telc_min_pixels = cfg.vertex_budget = 0.0  # no pixel bound: the limits alone act
        res = refine(cap, init, cfg, progress=False, renderer=renderer)
        lim = res.stats["edge_limits_active"]
        assert (lim["lo_frac"], lim["hi_frac"]) == pytest.approx((lo, hi))
        counts.append(res.mesh.V)
    assert counts[0] < counts[1] < counts[2], counts
