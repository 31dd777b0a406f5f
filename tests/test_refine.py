"""End-to-end refinement on a small generated scene: improvement, resume, CLI, Ctrl-C."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys

import numpy as np
import pytest

from mitremesh import config
from mitremesh.config import ConfigError, RefineConfig


@pytest.fixture(scope="module")
def band_scene(tmp_path_factory):
    from mitremesh.scenegen import SceneConfig, make_scene

    out = tmp_path_factory.mktemp("band")
    meta = make_scene("band", out, SceneConfig(views=24, resolution=64, spp=4))
    return out, meta


@pytest.fixture(scope="module")
def loaded(band_scene, mi):
    from mitremesh.io.meshes import load_mesh
    from mitremesh.pipeline import load_capture
    from mitremesh.render.renderer import MeshRenderer

    out, meta = band_scene
    cap = load_capture(out)
    init = load_mesh(out / meta["init_mesh"])
    gt = load_mesh(out / meta["gt_mesh"])
    renderer = MeshRenderer([v.camera for v in cap.views])
    return cap, init, gt, renderer


def _cli(*args):
    """Run ``python -m mitremesh ARGS`` and return the completed process."""
    return subprocess.run(
        [sys.executable, "-m", "mitremesh", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=600,
    )


def _small_cfg(iterations: int) -> RefineConfig:
    cfg = config.preset("fast")
    cfg.iterations = iterations
    cfg.remesh_every = 8
    cfg.checkpoint_every = 0
    cfg.deterministic = True
    cfg.render.bvh_slack_min_faces = 0  # the lagging BVH on this small mesh too (resumes)
    return cfg


def test_config_toml_round_trip(tmp_path):
    cfg = config.preset("dtu")
    cfg.loss.w_geo = 0.0
    config.save(cfg, tmp_path / "c.toml")
    assert config.load(RefineConfig, tmp_path / "c.toml") == cfg
    (tmp_path / "bad.toml").write_text("[loss]\nw_rgbb = 1.0\n")
    with pytest.raises(ConfigError, match="w_rgbb"):
        config.load(RefineConfig, tmp_path / "bad.toml")


def test_retired_downscale_key(tmp_path):
    """Configs saved before downscale became an input setting still load (old default);
    another value is an error that says where the setting went."""
    (tmp_path / "old.toml").write_text("iterations = 7\ndownscale = 1.0\n")
    assert config.load(RefineConfig, tmp_path / "old.toml").iterations == 7
    assert not hasattr(RefineConfig(), "downscale")
    (tmp_path / "old2.toml").write_text("downscale = 2.0\n")
    with pytest.raises(ConfigError, match="old2.toml.*downscale.*--downscale"):
        config.load(RefineConfig, tmp_path / "old2.toml")


def test_coarse_phase_renders_the_first_steps_at_the_smaller_size(loaded, monkeypatch):
    """coarse_until 0.5 of 6 steps: steps 1-3 render 32² (the 64² photos halved, pseudo-GT
    maps at that size too), steps 4-6 64²; stats.json says so. An initial silhouette error
    under coarse_min_error_px or images under MIN_COARSE_PX skip the phase; bad settings
    are config errors."""
    import mitremesh.optimize.refine as refine_mod
    from mitremesh.render.renderer import MeshRenderer

    cap, init, _, renderer = loaded
    sizes = []
    real = MeshRenderer.render

    def recording(self, view, channels=("rgb",), **kw):
        out = real(self, view, channels=channels, **kw)
        sizes.append((out[channels[0]].shape[0], tuple(channels)))
        return out

    monkeypatch.setattr(MeshRenderer, "render", recording)
    cfg = _small_cfg(6)
    cfg.remesh_every = 0
    cfg.coarse_min_error_px = 1e9  # the initial mesh fits too well: no coarse phase
    res = refine_mod.refine(cap, init, cfg, progress=False, renderer=renderer)
    assert res.stats["coarse_phase"] == {"downscale": None, "steps": 0}
    assert {h for h, ch in sizes if "rgb" in ch} == {64}
    sizes.clear()
    cfg.coarse_min_error_px = 0.0  # always
    res = refine_mod.refine(cap, init, cfg, progress=False, renderer=renderer)
    assert res.stats["coarse_phase"] == {"downscale": 2.0, "steps": 3}
    steps = [h for h, ch in sizes if "rgb" in ch]
    per = cfg.views_per_step
    assert steps == [32] * (3 * per) + [64] * (3 * per)
    pseudo = [h for h, ch in sizes if ch == ("depth", "normal", "alpha")]
    assert sorted(set(pseudo)) == [32, 64]  # the pseudo-GT maps of both levels
    sizes.clear()
    monkeypatch.setattr(refine_mod, "MIN_COARSE_PX", 33)
    res = refine_mod.refine(cap, init, cfg, progress=False, renderer=renderer)
    assert res.stats["coarse_phase"] == {"downscale": None, "steps": 0}
    assert {h for h, ch in sizes if "rgb" in ch} == {64}
    for bad in ({"coarse_until": 1.5}, {"coarse_downscale": 0.5}):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            RefineConfig(**bad)


def test_coarse_phase_smooths_the_step_on_its_pixel_scale(loaded, monkeypatch):
    """optim.smooth_coarse_power 2: the step smoother of the coarse phase (steps 1-3 of 6,
    downscale 2) has λ = 4·smooth_lambda, from step 4 on smooth_lambda, also where no
    remesh falls on the phase boundary; power 0 keeps smooth_lambda throughout."""
    import mitremesh.optimize.refine as refine_mod

    cap, init, _, renderer = loaded
    lams = []
    real = refine_mod.AdaptiveOptimizer.step_positions

    def recording(self, state, grad, lap, smoother=None, extension=None):
        lams.append(smoother.lam)
        return real(self, state, grad, lap, smoother, extension)

    monkeypatch.setattr(refine_mod.AdaptiveOptimizer, "step_positions", recording)
    cfg = _small_cfg(6)
    cfg.remesh_every = 0  # no remesh: the switch itself rebuilds the smoother
    cfg.coarse_min_error_px = 0.0
    refine_mod.refine(cap, init, cfg, progress=False, renderer=renderer)
    lam = cfg.optim.smooth_lambda
    assert lams == [4 * lam] * 3 + [lam] * 3
    lams.clear()
    cfg.optim.smooth_coarse_power = 0.0
    refine_mod.refine(cap, init, cfg, progress=False, renderer=renderer)
    assert lams == [lam] * 6
    with pytest.raises(ConfigError, match="smooth_coarse_power"):
        config.OptimConfig(smooth_coarse_power=-1.0)


def test_refinement_improves_chamfer_and_psnr(loaded):
    from mitremesh.metrics import chamfer
    from mitremesh.optimize.refine import refine
    from mitremesh.optimize.report import render_metrics

    cap, init, gt, renderer = loaded
    cfg = _small_cfg(80)
    res = refine(cap, init, cfg, progress=False, renderer=renderer)
    # 30k samples: the estimate's spread (~0.6 %) is far inside the asserted 20 % gain
    cd0, cd1 = (chamfer(m, gt, samples=30_000)["mean"] for m in (res.initial, res.mesh))
    m0, _ = render_metrics(renderer, cap, res.initial, cap.test_ids)
    m1, _ = render_metrics(renderer, cap, res.mesh.with_attrs(["color"]), cap.test_ids)
    print(
        f"chamfer {cd0:.4f} -> {cd1:.4f}; masked PSNR {m0['psnr_masked']:.2f} -> "
        f"{m1['psnr_masked']:.2f}"
    )
    assert cd1 < 0.8 * cd0
    assert m1["psnr_masked"] > m0["psnr_masked"] + 1.5
    # every optimizer column still aligned with the positions after remeshing
    for name, col in res.mesh.attrs.items():
        assert col.shape[0] == res.mesh.V, name
    assert res.stats["remesh"], "remeshing ran"
    assert res.stats["bvh"]["kept"] > 0, "steps kept the BVH (RenderConfig.bvh_slack_pixels)"
    for key in ("render", "backward", "optimizer", "remesh", "scene_update"):
        assert res.stats["seconds"][key] > 0


def test_resume_is_bit_for_bit(loaded, tmp_path):
    """A 10-step run extended to 20 steps equals a 20-step run (no lr decay: its schedule
    depends on the total number of steps; same-config resume is tested with Ctrl-C below)."""
    from mitremesh.optimize.refine import refine

    cap, init, _, renderer = loaded

    def cfg(n):
        c = _small_cfg(n)
        c.optim.decay_start = 1.0
        c.coarse_until = 0.0  # the coarse phase's length, too, is a share of the total
        c.loss.geo_fade = (1.0, 1.0)  # and the pseudo-GT terms' fade
        return c

    full = refine(cap, init, cfg(20), out_dir=tmp_path / "a", progress=False, renderer=renderer)
    part = refine(cap, init, cfg(10), out_dir=tmp_path / "b", progress=False, renderer=renderer)
    resumed = refine(
        cap, init, cfg(20), out_dir=tmp_path / "b", resume=True, progress=False, renderer=renderer
    )
    assert resumed.mesh.V == full.mesh.V
    np.testing.assert_array_equal(resumed.mesh.positions, full.mesh.positions)
    np.testing.assert_array_equal(resumed.mesh.attrs["color"], full.mesh.attrs["color"])
    assert [s["total"] for s in resumed.stats["steps"]] == [s["total"] for s in full.stats["steps"]]
    # the extended run's time covers both segments
    t_part, t_all = part.stats["seconds"], resumed.stats["seconds"]
    assert t_all["total"] > t_part["total"] and t_all["render"] > t_part["render"]


def test_ctrl_c_writes_checkpoint_and_resume_finishes(loaded, tmp_path, monkeypatch):
    from mitremesh.optimize.checkpoint import load_checkpoint
    from mitremesh.optimize.refine import refine
    from mitremesh.render.renderer import MeshRenderer

    cap, init, _, renderer = loaded
    calls = {"n": 0}
    real = MeshRenderer.render

    def interrupting(*a, **k):
        calls["n"] += 1
        if calls["n"] == 6 * cfg.views_per_step + 1:  # first render of step 7 (w_geo = 0:
            raise KeyboardInterrupt  # no pseudo-GT renders before the loop)
        return real(*a, **k)

    cfg = _small_cfg(12)
    cfg.loss.w_geo = 0.0
    cfg.coarse_min_error_px = 0.0  # steps 1-6 at the coarse level: the resume crosses it
    full = refine(cap, init, cfg, progress=False, renderer=renderer)
    # on the class: the coarse phase (the first 6 steps) renders with a renderer of its own
    monkeypatch.setattr(MeshRenderer, "render", interrupting)
    with pytest.raises(KeyboardInterrupt):
        refine(cap, init, cfg, out_dir=tmp_path, progress=False, renderer=renderer)
    monkeypatch.setattr(MeshRenderer, "render", real)
    _, step, _ = load_checkpoint(tmp_path / "checkpoint.npz")
    assert step == 6
    resumed = refine(
        cap, init, cfg, out_dir=tmp_path, resume=True, progress=False, renderer=renderer
    )
    np.testing.assert_array_equal(resumed.mesh.positions, full.mesh.positions)


@pytest.mark.parametrize("where", ["backward", "remesh"])
def test_sigint_mid_step_resumes_exactly(loaded, tmp_path, monkeypatch, where):
    """A real Ctrl-C (SIGINT) inside the backward pass or inside remeshing: the checkpoint
    holds a whole step, and the resumed run equals the uninterrupted one bit for bit, with
    one stats entry per step."""
    import os
    import signal

    import mitremesh.optimize.refine as refine_mod
    from mitremesh.optimize.checkpoint import load_checkpoint

    cap, init, _, renderer = loaded
    cfg = _small_cfg(12)
    cfg.remesh_every = 4
    cfg.loss.w_geo = 0.0
    cfg.coarse_min_error_px = 0.0  # steps 1-6 at the coarse level: the resume crosses it
    full = refine_mod.refine(cap, init, cfg, progress=False, renderer=renderer)
    calls = {"n": 0}
    # the class, not ``renderer``: the coarse phase (steps 1-6) has a renderer of its own
    target = type(renderer) if where == "backward" else refine_mod
    real = getattr(target, where)
    nth = 5 * cfg.views_per_step + 2 if where == "backward" else 2  # step 6 / 2nd remesh

    def interrupting(*a, **k):
        calls["n"] += 1
        if calls["n"] == nth:
            os.kill(os.getpid(), signal.SIGINT)
        return real(*a, **k)

    monkeypatch.setattr(target, where, interrupting)
    with pytest.raises(KeyboardInterrupt):
        refine_mod.refine(cap, init, cfg, out_dir=tmp_path, progress=False, renderer=renderer)
    monkeypatch.setattr(target, where, real)
    _, step, extra = load_checkpoint(tmp_path / "checkpoint.npz")
    # mid-backward of step 6: nothing committed yet -> 5; mid-remesh after step 8: held -> 8
    assert step == (5 if where == "backward" else 8)
    assert len(extra["stats"]["steps"]) == step
    resumed = refine_mod.refine(
        cap, init, cfg, out_dir=tmp_path, resume=True, progress=False, renderer=renderer
    )
    np.testing.assert_array_equal(resumed.mesh.positions, full.mesh.positions)
    np.testing.assert_array_equal(resumed.mesh.attrs["color"], full.mesh.attrs["color"])
    assert [s["step"] for s in resumed.stats["steps"]] == list(range(1, 13))


def test_cli_refine_writes_outputs_and_keeps_input(band_scene, tmp_path):
    out, meta = band_scene
    init = out / meta["init_mesh"]
    digest = hashlib.sha256(init.read_bytes()).hexdigest()
    run = tmp_path / "run"
    r = _cli(
        "refine",
        "--capture",
        str(out),
        "--mesh",
        str(init),
        "--gt",
        out / meta["gt_mesh"],
        "--out",
        str(run),
        "--preset",
        "fast",
        "--iterations",
        "6",
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    for name in (
        "refined.ply",
        "stats.json",
        "config.toml",
        "before_after.png",
        "loss.png",
        "checkpoint.npz",
    ):
        assert (run / name).is_file(), name
    stats = json.loads((run / "stats.json").read_text())
    assert {"cd_init", "cd_refined", "psnr_init", "psnr_refined"} <= set(stats["summary"])
    assert hashlib.sha256(init.read_bytes()).hexdigest() == digest
    # refusing to write over the input
    r = _cli(
        "refine",
        "--capture",
        str(out),
        "--mesh",
        str(run / "refined.ply"),
        "--out",
        str(run),
        "--iterations",
        "1",
        "--quiet",
    )
    assert r.returncode == 2 and "overwrite" in r.stderr, r.stderr


def test_cli_refine_from_scene_xml(band_scene, loaded, tmp_path):
    """`mitremesh refine --scene scene.xml`: sensors + mesh from the XML, photos in images/."""
    import shutil

    from test_scene_xml import sensor_xml

    out, meta = band_scene
    cap = loaded[0]
    (tmp_path / "images").mkdir()
    sensors = []
    for k, view in enumerate(cap.views):
        sid = f"cam{k:02d}"
        sensors.append(sensor_xml(view.camera, sid))
        shutil.copy(out / "images" / f"{view.name}.png", tmp_path / "images" / f"{sid}.png")
    shutil.copy(out / meta["init_mesh"], tmp_path / "init.ply")
    shape = '<shape type="ply" id="obj"><string name="filename" value="init.ply"/></shape>'
    (tmp_path / "scene.xml").write_text(
        f'<scene version="3.0.0">{"".join(sensors)}\n  {shape}\n</scene>'
    )
    r = _cli(
        "refine",
        "--scene",
        str(tmp_path / "scene.xml"),
        "--out",
        str(tmp_path / "run"),
        "--preset",
        "fast",
        "--iterations",
        "4",
        "--quiet",
        "--format",
        "glb",
    )
    assert r.returncode == 0, r.stderr
    stats = json.loads((tmp_path / "run" / "stats.json").read_text())
    assert stats["summary"]["vertices_init"] > 1000
    import trimesh

    from mitremesh.io.meshes import load_mesh

    ply = load_mesh(tmp_path / "run" / "refined.ply")
    glb = trimesh.load(tmp_path / "run" / "refined.glb", force="mesh", process=False)
    assert len(glb.vertices) == ply.V and len(glb.faces) == ply.F


def test_colours_of_an_uncoloured_mesh_come_from_the_photos(loaded):
    from mitremesh.optimize.refine import prepare_initial

    cap, _, gt, renderer = loaded
    bare = gt.with_attrs([])
    est = prepare_initial(cap, bare, renderer, cap.train_ids).attrs["color"]
    err = np.abs(est - gt.attrs["color"]).mean()
    const = np.abs(gt.attrs["color"].mean(0) - gt.attrs["color"]).mean()
    # 64² photos of a 20k-vertex mesh: pixel footprints span several vertices
    assert err < 0.1 and err < 0.5 * const, (err, const)


def test_vertices_no_view_sees_keep_their_initial_colours(loaded, caplog):
    """Two training views leave part of the band unseen: counted, warned, not recoloured."""
    import dataclasses

    from mitremesh.optimize.refine import VIEWS_SEEN, refine

    cap, init, _, renderer = loaded
    few = dataclasses.replace(cap, train_ids=list(cap.train_ids[:2]))
    cfg = _small_cfg(4)
    cfg.remesh_every = 0
    cfg.loss.w_geo = 0.0
    with caplog.at_level("WARNING"):
        res = refine(few, init, cfg, progress=False, renderer=renderer)
    cover = res.stats["coverage"]
    assert cover["vertices"] == init.V and 0 < cover["unseen"] < init.V
    assert cover["below_two_fraction"] >= cover["unseen_fraction"] > 0
    assert any("seen by no training view" in r.message for r in caplog.records)
    unseen = res.mesh.attrs[VIEWS_SEEN][:, 0] == 0
    assert unseen.sum() == cover["unseen"]
    before, after = res.initial.attrs["color"], res.mesh.attrs["color"]
    np.testing.assert_array_equal(after[unseen], before[unseen])
    assert np.abs(after[~unseen] - before[~unseen]).max() > 0


@pytest.mark.parametrize("extend", [True, False])
def test_vertices_no_view_sees_move_with_their_seen_neighbours(loaded, extend):
    """With two training views the unseen part of the band takes the harmonic extension of
    the seen part's motion (graph Laplace equation on its displacement); without the
    extension it follows its own (regularizer) gradient and the equation does not hold."""
    import dataclasses

    from mitremesh.geometry import adjacency
    from mitremesh.optimize.refine import VIEWS_SEEN, refine

    cap, init, _, renderer = loaded
    few = dataclasses.replace(cap, train_ids=list(cap.train_ids[:2]))
    cfg = _small_cfg(6)
    cfg.remesh_every = 0
    cfg.loss.w_geo = 0.0
    cfg.optim.extend_unseen = extend
    cfg.optim.unseen_own = 0.0
    cfg.optim.position_ema = 0.0
    res = refine(few, init, cfg, progress=False, renderer=renderer)
    free = res.mesh.attrs[VIEWS_SEEN][:, 0] <= 0
    assert 0 < free.sum() < init.V
    d = res.mesh.positions - res.initial.positions
    a = adjacency(init.V, init.faces)
    deg = np.asarray(a.sum(axis=1)).ravel()
    residual = np.abs(deg[free, None] * d[free] - (a @ d)[free]).max()
    scale = np.abs(d[~free]).max()
    assert scale > 0
    if extend:
        assert residual < 1e-5 * scale, (residual, scale)
    else:
        assert residual > 1e-3 * scale, (residual, scale)


@pytest.mark.parametrize("every", [1, 2, 0])
def test_view_counts_are_redone_every_visibility_every_remesh_calls(loaded, monkeypatch, every):
    """``visibility_every`` n: the view counts are re-rendered after every n-th remesh call
    (0: never); between, the remesher carries them like any column (one row per vertex)."""
    import mitremesh.optimize.refine as refine_mod

    cap, init, _, renderer = loaded
    calls = []
    counts = refine_mod.seen_counts
    monkeypatch.setattr(refine_mod, "seen_counts", lambda *a: calls.append(1) or counts(*a))
    cfg = _small_cfg(10)
    cfg.remesh_every, cfg.remesh_in_decay, cfg.visibility_every = 2, True, every
    res = refine_mod.refine(cap, init, cfg, progress=False, renderer=renderer)
    n = len(res.stats["remesh"])
    assert n == 4
    assert len(calls) == (sum(k % every == 0 for k in range(1, n + 1)) if every else 0)
    assert res.mesh.attrs[refine_mod.VIEWS_SEEN].shape == (res.mesh.V, 1)


def test_position_average_of_the_final_phase():
    """The returned positions are the EMA of the iterates of the decayed steps."""
    from mitremesh.mesh import Mesh
    from mitremesh.optimize.optimizer import POSITION_EMA, AdaptiveOptimizer

    cfg = config.OptimConfig(position_ema=0.5, decay_start=0.5)
    opt = AdaptiveOptimizer(cfg, total_steps=4)
    mesh = Mesh(np.zeros((3, 3)), np.array([[0, 1, 2]]))
    expect = None
    for step in range(1, 5):
        opt.advance()
        mesh.positions = np.full((3, 3), float(step))
        opt.average_positions(mesh)
        if step <= 2:  # lr factor 1 until half of the steps
            assert POSITION_EMA not in mesh.attrs
        else:
            expect = float(step) if expect is None else 0.5 * expect + 0.5 * step
            np.testing.assert_allclose(mesh.attrs[POSITION_EMA], expect)
    assert expect == 3.5
    with pytest.raises(ConfigError, match="position_ema"):
        config.OptimConfig(position_ema=1.0)
    with pytest.raises(ConfigError, match="unseen_own"):
        config.OptimConfig(unseen_own=-1.0)


@pytest.mark.parametrize("in_decay, steps", [(False, [4, 8]), (True, [4, 8, 12])])
def test_no_remeshing_during_the_final_decay_unless_asked(loaded, in_decay, steps):
    from mitremesh.optimize.refine import refine

    cap, init, _, renderer = loaded
    cfg = _small_cfg(16)
    cfg.remesh_every = 4
    cfg.optim.decay_start = 0.5
    cfg.remesh_in_decay = in_decay
    res = refine(cap, init, cfg, progress=False, renderer=renderer)
    assert [r["step"] for r in res.stats["remesh"]] == steps


def test_the_vertex_budget_holds_the_mesh_and_is_recorded(loaded, caplog):
    """Splits stop at the vertex cap derived from the photos; the first hit is logged once
    and stats.json says when it happened."""
    import logging

    from mitremesh.optimize.refine import refine, vertex_budget

    cap, init, _, renderer = loaded
    cfg = _small_cfg(12)
    cfg.remesh_every, cfg.remesh_in_decay = 2, True
    cfg.edge_limits, cfg.min_edge_pixels, cfg.telc_min_pixels = (0.002, 0.01), 0.0, 0.0
    cams = [cap.views[i].camera for i in cap.train_ids]
    surface = vertex_budget(cfg, init, cams)["surface_px"]
    cfg.vertex_budget = 1.1 * init.V / surface  # room for 10 % more vertices
    with caplog.at_level(logging.INFO, logger="mitremesh.optimize.refine"):
        res = refine(cap, init, cfg, progress=False, renderer=renderer)
    budget = res.stats["vertex_budget"]
    assert budget["source"] == "vertex_budget"
    assert budget["cap"] == pytest.approx(1.1 * init.V, abs=2)
    assert max(v for _, v in res.stats["vertices"]) <= budget["cap"]
    assert budget["hit_step"] is not None and budget["hit_step"] % 2 == 0
    assert sum("reached its vertex cap" in r.message for r in caplog.records) == 1
