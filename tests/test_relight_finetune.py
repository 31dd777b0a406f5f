"""Material fitting by differentiable path tracing (tiny scene: 162 vertices, 32 px)."""

from __future__ import annotations

import numpy as np
import pytest

from mitremesh.bench.materials import lit_test_scene, render_views
from mitremesh.config import RelightConfig
from mitremesh.relight.finetune import (
    colors_from_photos,
    estimate_materials,
    fit_materials,
)
from mitremesh.relight.scene import Envmap
from mitremesh.relight.shading import shading_init

CFG = dict(spp_train=8, views_per_iter=2, max_depth=3)


@pytest.fixture(scope="module")
def scene(mi):
    env = Envmap.load("sky")
    gt, views = lit_test_scene(subdivisions=2, views=6, resolution=32, envmap=env, spp=64,
                               max_depth=3)  # fmt: skip
    return gt, views, env


def _rmse(a, b):
    return float(np.sqrt(((a - b) ** 2).mean()))


def test_fit_reduces_albedo_error_and_respects_ranges(scene):
    gt, views, env = scene
    rng = np.random.default_rng(0)
    init = gt.copy()
    init.set_attr("base_color", np.clip(gt.attrs["base_color"] + 0.15, 0, 1))
    init.set_attr("roughness", np.clip(gt.attrs["roughness"] + rng.normal(0, 0.1, (gt.V, 1)),
                                       0, 1))  # fmt: skip
    cfg = RelightConfig(iterations=30, smooth_weight=0.05, **CFG)
    out, rep = fit_materials(init, views, env, cfg)
    before = _rmse(init.attrs["base_color"], gt.attrs["base_color"])
    after = _rmse(out.attrs["base_color"], gt.attrs["base_color"])
    assert after < 0.5 * before, (before, after)
    assert rep.iterations == 30 and len(rep.losses) == 30
    assert np.mean(rep.losses[-5:]) < np.mean(rep.losses[:5])
    assert out.attrs["roughness"].min() >= cfg.min_roughness - 1e-6
    assert 0 <= out.attrs["base_color"].min() and out.attrs["base_color"].max() <= 1
    np.testing.assert_array_equal(out.attrs["metallic"], init.attrs["metallic"])  # not fitted
    assert out.V == gt.V and out.positions is not init.positions


def test_smoothness_filters_noise(scene):
    """Transfer-like noise on a constant GT albedo: the Laplacian term removes more of it."""
    _, views, env = scene
    gt = scene[0].copy()
    gt.set_attr("base_color", np.full((gt.V, 3), 0.5))
    views_gt = render_views(gt, [v.camera for v in views], env, spp=64, max_depth=3)
    rng = np.random.default_rng(1)
    init = gt.copy()
    init.set_attr("base_color", np.clip(0.5 + rng.normal(0, 0.08, (gt.V, 3)), 0, 1))
    errs = {}
    for w in (0.0, 5.0):
        cfg = RelightConfig(iterations=20, lr=0.02, smooth_weight=w, **CFG)
        out, _ = fit_materials(init, views_gt, env, cfg)
        errs[w] = _rmse(out.attrs["base_color"], gt.attrs["base_color"])
    assert errs[5.0] < errs[0.0] < _rmse(init.attrs["base_color"], gt.attrs["base_color"])


def test_estimate_from_photo_colours(scene):
    gt, views, env = scene
    bare = gt.with_attrs([])
    col = colors_from_photos(bare, views)
    assert col.shape == (gt.V, 3) and 0 <= col.min() and col.max() <= 1
    cfg = RelightConfig(estimate_iterations=30, lr=0.03, **CFG)
    out, rep = estimate_materials(bare, views, env, cfg)
    assert rep.albedo_scale != 1.0  # photo colours are shaded radiance, rescaled first
    err = _rmse(out.attrs["base_color"], gt.attrs["base_color"])
    init_err = _rmse(np.clip(col * rep.albedo_scale, 0, 1), gt.attrs["base_color"])
    assert err < 0.75 * init_err, (init_err, err)


def test_bad_inputs(scene):
    gt, views, env = scene
    with pytest.raises(ValueError, match="no photos"):
        fit_materials(gt, [], env)
    with pytest.raises(ValueError, match="loss"):
        fit_materials(gt, views, env, RelightConfig(loss="huber"))
    out, rep = fit_materials(gt, views, env, RelightConfig(iterations=0))
    assert rep.iterations == 0
    np.testing.assert_array_equal(out.attrs["base_color"], gt.attrs["base_color"])


def test_shading_init_fits_albedo_and_roughness_per_vertex(scene):
    """Photo colours are shaded radiance; the per-vertex fit over views against path-traced
    shading recovers the albedo far better than one global factor, and tells rough from
    glossy vertices."""
    gt, views, env = scene
    bare = gt.with_attrs([])
    radiance = colors_from_photos(bare, views)
    init = shading_init(bare, views, env, RelightConfig(**CFG))
    assert init.base_color.shape == init.diffuse.shape == (gt.V, 3)
    assert init.roughness.shape == (gt.V, 1) and init.seen.shape == (gt.V,)
    assert 0.02 <= init.base_color.min() and init.base_color.max() <= 1.0
    ok = init.diffuse.min(axis=1) > 0
    assert ok.mean() > 0.5 and np.ptp(init.diffuse[ok].mean(axis=1)) > 0.1  # varies
    truth = gt.attrs["base_color"][ok]
    scale = np.median(truth / np.maximum(radiance[ok], 1e-4), axis=0)
    err_global = _rmse(np.clip(radiance[ok] * scale, 0, 1), truth)
    err_init = _rmse(init.base_color[ok], truth)
    assert err_init < 0.6 * err_global, (err_init, err_global)
    r_gt = gt.attrs["roughness"][:, 0]
    chosen = init.roughness[:, 0][init.seen >= 3]
    r_gt = r_gt[init.seen >= 3]
    glossy, rough = r_gt < np.quantile(r_gt, 0.3), r_gt > np.quantile(r_gt, 0.7)
    assert chosen[glossy].mean() < chosen[rough].mean(), (
        chosen[glossy].mean(),
        chosen[rough].mean(),
    )
    assert np.all(init.roughness[init.seen < 3] == 0.5)


def test_estimate_init_modes(scene):
    gt, views, env = scene
    bare = gt.with_attrs([])
    for mode in ("shading", "scale"):
        cfg = RelightConfig(estimate_iterations=0, estimate_init=mode, **CFG)
        out, _ = estimate_materials(bare, views, env, cfg)
        assert out.attrs["base_color"].shape == (gt.V, 3)
    with pytest.raises(ValueError, match="estimate_init"):
        estimate_materials(bare, views, env, RelightConfig(estimate_init="none", **CFG))
