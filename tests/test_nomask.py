"""Captures without masks: the trust region that holds the surface near its initial
silhouette (optimize/trust.py) and the guard that stops a run whose mesh runs away
(optimize/guard.py)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from mitremesh import config
from mitremesh.optimize.guard import RunawayError, RunawayGuard
from mitremesh.optimize.trust import trust_penalty, trust_weights


def _disk(h=40, w=40, r=8):
    yy, xx = np.mgrid[:h, :w]
    return (((yy - h / 2) ** 2 + (xx - w / 2) ** 2) <= r * r).astype(np.float32)


def test_trust_weights_free_near_the_silhouette_then_ramp():
    alpha = _disk()
    w = trust_weights(alpha, 3.0)
    assert w.shape == alpha.shape and w.dtype == np.float32
    assert (w[alpha > 0.5] == 0).all()
    yy, xx = np.mgrid[:40, :40]
    dist = np.hypot(yy - 20, xx - 20) - 8  # px beyond the disk
    assert (w[dist < 2.5] == 0).all()  # within trust_px: free
    assert (w[dist > 6.5] == 1).all()  # beyond 2 trust_px: full weight
    ramp = (dist > 3.5) & (dist < 5.5)
    assert ((w[ramp] > 0) & (w[ramp] < 1)).all()
    assert (trust_weights(np.zeros((8, 8)), 2.0) == 1).all()  # mesh out of view
    with pytest.raises(ValueError, match="trust_px"):
        trust_weights(alpha, 0.0)


def test_trust_penalty_gradient_is_the_weight():
    w = trust_weights(_disk(), 2.0)
    alpha = np.random.default_rng(0).random(w.shape).astype(np.float32)
    val, g = trust_penalty(alpha, w)
    assert val == pytest.approx(float((alpha * w).mean()), rel=1e-6)
    eps, k = 1e-3, np.unravel_index(np.argmax(w), w.shape)
    bumped = alpha.copy()
    bumped[k] += eps
    assert (trust_penalty(bumped, w)[0] - val) / eps == pytest.approx(g[k], rel=1e-3)


def _cube(n=100):
    return np.random.default_rng(1).uniform(-1, 1, (n, 3))


def test_guard_stops_a_growing_box_with_one_line_naming_the_cause():
    cfg = config.RefineConfig()
    p0 = _cube()
    guard = RunawayGuard.for_run(p0, supported=10, cfg=cfg, masked=False)
    diag = float(np.linalg.norm(p0.max(0) - p0.min(0)))
    guard.check(p0 * 0.5, 5, "kept")  # shrinking is fine
    grown = p0.copy()
    grown[0] = p0.max(0) + [0.09 * diag, 0, 0]  # inside the 10 % limit
    guard.check(grown, 5, "kept")
    grown[1] = p0.min(0) - [0, 0, 0.12 * diag]
    with pytest.raises(RunawayError) as e:
        guard.check(grown, 7, "the checkpoint of step 6 is kept")
    msg = str(e.value)
    assert "\n" not in msg and "step 7" in msg and "-z" in msg
    assert "mask" in msg and "--background" in msg and "step 6 is kept" in msg
    masked = RunawayGuard.for_run(p0, 10, cfg, masked=True)
    with pytest.raises(RunawayError, match="check that the masks"):
        masked.check(grown, 7, "kept")
    cfg.runaway_bbox = 0.0  # off
    RunawayGuard.for_run(p0, 10, cfg, masked=False).check(grown, 7, "kept")


def test_guard_vertex_limit_is_relative_to_what_the_photos_support():
    cfg = config.RefineConfig()
    p0 = _cube(100)
    # the photos support 1000 vertices: x3 of that, not of the 100 initial ones
    guard = RunawayGuard.for_run(p0, supported=1000, cfg=cfg, masked=True)
    assert guard.max_vertices == 3000
    guard.check(np.resize(p0, (3000, 3)), 3, "kept")
    with pytest.raises(RunawayError, match="3001 vertices"):
        guard.check(np.resize(p0, (3001, 3)), 3, "kept")
    assert RunawayGuard.for_run(p0, 10, cfg, True).max_vertices == 300
    cfg.runaway_vertices = 0.0
    assert RunawayGuard.for_run(p0, 10, cfg, True).max_vertices == 0


@pytest.fixture(scope="module")
def noise_scene(tmp_path_factory, mi):
    """A generated band on a cluttered (noise) background, its masks removed."""
    from mitremesh.scenegen import SceneConfig, make_scene

    out = tmp_path_factory.mktemp("band_noise")
    meta = make_scene("band", out, SceneConfig(views=12, resolution=48, spp=4, background="noise"))
    shutil.rmtree(out / "masks")
    return out, meta


def _fast(iterations):
    cfg = config.preset("fast")
    cfg.iterations, cfg.remesh_every, cfg.checkpoint_every = iterations, 8, 0
    return cfg


def test_refine_without_masks_stays_on_the_object(noise_scene):
    from mitremesh.io.meshes import load_mesh
    from mitremesh.optimize.refine import refine
    from mitremesh.pipeline import load_capture

    out, meta = noise_scene
    cap, init = load_capture(out), load_mesh(out / meta["init_mesh"])
    assert all(v.mask is None for v in cap.views)
    res = refine(cap, init, _fast(40), progress=False)
    assert res.background.mode == "photo"
    assert "trust" in res.stats["steps"][-1]
    guard = RunawayGuard.for_run(init.positions, 0, config.RefineConfig(), masked=False)
    growth, _ = guard.growth(res.mesh.positions)
    assert growth < 0.02, growth
    assert res.mesh.V < 1.5 * init.V


def test_runaway_stops_the_run_and_keeps_the_last_good_checkpoint(
    noise_scene, tmp_path, monkeypatch
):
    from mitremesh.io.meshes import load_mesh
    from mitremesh.optimize import guard as guard_mod
    from mitremesh.optimize.checkpoint import load_checkpoint
    from mitremesh.optimize.refine import CHECKPOINT, refine
    from mitremesh.pipeline import load_capture

    out, meta = noise_scene
    cap, init = load_capture(out), load_mesh(out / meta["init_mesh"])
    check = guard_mod.RunawayGuard.check

    def trip_at_3(self, positions, step, kept):  # as if the mesh ran away at step 3
        if step >= 3:
            self.max_vertices = 1
        check(self, positions, step, kept)

    monkeypatch.setattr(guard_mod.RunawayGuard, "check", trip_at_3)
    cfg = _fast(10)
    cfg.checkpoint_every = 2
    with pytest.raises(RunawayError, match="step 3: .*checkpoint of step 2 is kept"):
        refine(cap, init, cfg, out_dir=tmp_path, progress=False)
    _, step, _ = load_checkpoint(tmp_path / CHECKPOINT)
    assert step == 2


def test_cli_exits_2_on_a_runaway(noise_scene, tmp_path, capsys):
    from mitremesh.cli import main

    out, meta = noise_scene
    toml = tmp_path / "cfg.toml"
    cfg = _fast(4)
    cfg.runaway_vertices = 1e-9  # a limit of 1 vertex: trips at step 1
    config.save(cfg, toml)
    argv = ["refine", "--capture", str(out), "--mesh", str(out / meta["init_mesh"])]
    argv += ["--out", str(tmp_path / "run"), "--config", str(toml), "--quiet"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "refine stopped at step" in err[0] and "Traceback" not in err[0]


def test_bench_section_skips_the_dtu_row_without_the_capture(tmp_path, capsys):
    from argparse import Namespace

    from _scripts import load_script

    bench = load_script("_bench_nomask")
    args = Namespace(dtu=str(tmp_path / "absent"), nomask_downscale=4.0, nomask_steps=1)
    args.nomask_scene_steps = 0
    res, md = bench.section_nomask(args, tmp_path, None, lambda rows, cols, title: title)
    assert "skipped" in res and "absent" in res["skipped"] and res["rows"] == []
    assert "DTU row skipped" in capsys.readouterr().out and "skipped" in md
