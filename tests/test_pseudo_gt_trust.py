"""The pseudo-GT term's weight follows how well the initial mesh fits the masks."""

from __future__ import annotations

import numpy as np
import pytest

from mitremesh import config
from mitremesh.config import ConfigError
from mitremesh.optimize.views import (
    initial_silhouette_error,
    pseudo_gt_trust,
    silhouette_error_px,
)


def _disc(radius: float, size: int = 96) -> np.ndarray:
    y, x = np.mgrid[:size, :size] + 0.5
    return np.hypot(x - size / 2, y - size / 2) < radius


@pytest.mark.parametrize("grow", [0.0, 1.0, 3.0, -2.0])
def test_silhouette_error_is_the_boundary_offset_in_pixels(grow):
    mask = _disc(30.0)
    alpha = _disc(30.0 + grow).astype(np.float32)
    e = silhouette_error_px(alpha, mask)
    # the annulus between the circles over the inner one's length: |d|·(1 + d / 2r)
    assert e == pytest.approx(abs(grow) * (1 + grow / 60.0), abs=0.12)


def test_initial_silhouette_error_is_the_median_over_views_with_masks():
    mask = _disc(30.0)
    pseudo = {i: {"alpha": _disc(30.0 + g).astype(np.float32)} for i, g in enumerate((1, 2, 6))}
    e = initial_silhouette_error(pseudo, {0: mask, 1: mask, 2: mask, 3: mask})
    assert e == pytest.approx(2.0, abs=0.25)
    assert initial_silhouette_error(pseudo, {0: None, 1: None}) is None


def test_trust_factor():
    assert pseudo_gt_trust(None, 0.5) == 1.0  # no masks: the configured weight
    assert pseudo_gt_trust(3.0, 0.0) == 1.0  # off
    assert pseudo_gt_trust(0.5, 0.5) == pytest.approx(0.5)
    values = [pseudo_gt_trust(e, 0.5) for e in (0.0, 0.25, 1.0, 2.0)]
    assert values[0] == 1.0 and all(a > b for a, b in zip(values, values[1:], strict=False))


def test_config_rejects_bad_trust_scales():
    with pytest.raises(ConfigError, match="geo_trust_px"):
        config.LossConfig(geo_trust_px=(0.5, -1.0))
    with pytest.raises(ConfigError, match="geo_trust_px"):
        config.LossConfig(geo_trust_px=(0.5,))


def test_a_coarse_start_weighs_its_pseudo_gt_less(mi, tmp_path_factory):
    from mitremesh.io.meshes import load_mesh
    from mitremesh.optimize.refine import refine
    from mitremesh.pipeline import load_capture
    from mitremesh.scenegen import SceneConfig, make_scene

    out = tmp_path_factory.mktemp("band_trust")
    meta = make_scene("band", out, SceneConfig(views=8, resolution=48, spp=4))
    cap = load_capture(out)
    init, gt = load_mesh(out / meta["init_mesh"]), load_mesh(out / meta["gt_mesh"])
    cfg = config.preset("fast")
    cfg.iterations, cfg.remesh_every, cfg.checkpoint_every = 1, 0, 0
    got = {}
    for name, mesh in (("coarse", init), ("gt", gt)):
        stats = refine(cap, mesh, cfg, progress=False).stats["pseudo_gt"]
        got[name] = stats
        e = stats["silhouette_error_px"]
        for key, half in zip(("w_depth", "w_normal"), cfg.loss.geo_trust_px, strict=True):
            assert stats[key] == pytest.approx(cfg.loss.w_geo / (1 + (e / half) ** 2))
    assert got["coarse"]["silhouette_error_px"] > 2 * got["gt"]["silhouette_error_px"]
    assert got["coarse"]["w_depth"] < 0.5 * got["gt"]["w_depth"]
    cfg.loss.geo_trust_px = (0.0, 0.0)
    stats = refine(cap, init, cfg, progress=False).stats["pseudo_gt"]
    assert stats["w_depth"] == stats["w_normal"] == cfg.loss.w_geo


@pytest.mark.parametrize("fade", [(0.0, 0.5), (0.5, 1.0), (0.2, 0.2)])
def test_pseudo_gt_weights_fade_to_zero(fade):
    from types import SimpleNamespace

    from mitremesh.optimize.refine import _geo_weights

    cfg = config.preset("synthetic")
    cfg.iterations, cfg.loss.geo_fade = 200, fade
    run = SimpleNamespace(cfg=cfg, w_geo=(0.08, 0.1))
    w = np.array([_geo_weights(run, s) for s in range(cfg.iterations)])
    a, b = (int(x * cfg.iterations) for x in fade)
    assert (w[:a] == (0.08, 0.1)).all()  # full weight until the fade starts
    assert np.all(np.diff(w[a:b], axis=0) < 0)  # then falling every step
    assert (w[max(b - 1, a) :] == 0).all()  # and none from its end on
    if b - a > 1:
        assert w[a] == pytest.approx(np.array([0.08, 0.1]) * (1 - 1 / (b - a)))


def test_no_fade_keeps_the_weights():
    from types import SimpleNamespace

    from mitremesh.optimize.refine import _geo_weights

    cfg = config.preset("synthetic")
    cfg.loss.geo_fade = (1.0, 1.0)
    run = SimpleNamespace(cfg=cfg, w_geo=(0.08, 0.1))
    assert all(_geo_weights(run, s) == (0.08, 0.1) for s in range(cfg.iterations))
    with pytest.raises(ConfigError, match="geo_fade"):
        config.LossConfig(geo_fade=(0.5, 1.5))
    with pytest.raises(ConfigError, match="geo_fade"):
        config.LossConfig(geo_fade=(0.6, 0.5))
