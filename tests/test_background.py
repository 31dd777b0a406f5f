"""Backgrounds (io.background): detection, straight-alpha photos, composited gradients,
and refinement on white / textured backgrounds and without masks."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from mitremesh.config import EvalConfig
from mitremesh.errors import InputError
from mitremesh.io.background import (
    Background,
    composite,
    detect_background,
    fill_background,
    parse_background,
    resolve_background,
)


def _disk(h=32, w=32, r=9):
    yy, xx = np.mgrid[0:h, 0:w]
    return (yy - h / 2) ** 2 + (xx - w / 2) ** 2 < r * r


def test_parse_background():
    assert parse_background("auto") == "auto" and parse_background("Photo") == "photo"
    assert parse_background("white") == (1.0, 1.0, 1.0)
    assert parse_background("0.2, 0.4,0.6") == (0.2, 0.4, 0.6)
    assert parse_background([0, 0, 0]) == (0.0, 0.0, 0.0)
    for bad in ("purple", "1,2,3", "0.1,0.2", ""):
        with pytest.raises(InputError, match="background: expected"):
            parse_background(bad)


def test_detect_constant_is_robust_to_object_bleed_and_noise():
    rng = np.random.default_rng(0)
    mask = _disk()
    img = np.full((32, 32, 3), [0.9, 0.8, 0.7], np.float32) + rng.normal(0, 0.01, (32, 32, 3))
    img[mask] = [0.1, 0.2, 0.3]
    # a blurred edge the mask does not cover (anti-aliasing): the dilation skips it
    ring = _disk(r=10) & ~mask
    img[ring] = 0.5 * img[ring] + 0.5 * np.float32([0.1, 0.2, 0.3])
    color, spread, n = detect_background([img], [mask])
    np.testing.assert_allclose(color, [0.9, 0.8, 0.7], atol=0.01)
    assert spread < 0.03 and n < (~mask).sum()


def test_fill_background_keeps_outside_and_fills_inside():
    mask = _disk()
    img = np.zeros((32, 32, 3), np.float32)
    img[..., 0] = np.linspace(0, 1, 32)[None, :]
    img[mask] = [0.0, 1.0, 0.0]  # the object
    b = fill_background(img, mask, (0.5, 0.5, 0.5))
    far = ~_disk(r=15)
    np.testing.assert_array_equal(b[far], img[far])
    assert b[mask][:, 1].max() <= 0.5 + 1e-6  # the object green (1.0) is not in B
    assert 0.3 < b[16, 16, 0] < 0.7  # deep inside: the median colour
    assert abs(b[16, 8, 0] - img[16, 5, 0]) < 0.1  # near the edge: the local background


class _Cap:
    def __init__(self, views, train_ids):
        self.views, self.train_ids = views, train_ids


class _View:
    def __init__(self, image, mask, alpha=None, name="v"):
        self.image, self.mask, self.alpha, self.name = image, mask, alpha, name


def test_resolve_picks_constant_or_photo():
    mask = _disk()
    rng = np.random.default_rng(1)
    white = np.ones((32, 32, 3), np.float32)
    white[mask] = 0.3
    bg = resolve_background(_Cap([_View(white, mask)], [0]), "auto", [0])
    assert bg.mode == "constant" and bg.color == pytest.approx((1, 1, 1))
    assert "detected" in bg.source and bg.image(0) is None
    clutter = rng.random((32, 32, 3)).astype(np.float32)
    bg = resolve_background(_Cap([_View(clutter, mask)], [0]), "auto", [0])
    assert bg.mode == "photo" and bg.image(0).shape == (32, 32, 3)
    assert bg.summary()["mode"] == "photo" and bg.render_color == (0.0, 0.0, 0.0)
    # no masks: the caller's coverage masks are used; none at all is an error
    bg = resolve_background(_Cap([_View(white, None)], [0]), "auto", [0], masks={0: mask})
    assert bg.color == pytest.approx((1, 1, 1))
    with pytest.raises(InputError, match="no masks"):
        resolve_background(_Cap([_View(white, None)], [0]), "auto", [0])
    assert resolve_background(_Cap([], []), "0,0,1", []).color == (0.0, 0.0, 1.0)


def test_rgba_photos_are_straight_alpha(tmp_path):
    """Straight alpha: stored RGB is the object's colour; over B the photo is a·RGB+(1-a)·B."""
    from mitremesh.io.images import read_image, read_rgba, write_image

    rgba = np.zeros((4, 4, 4), np.float32)
    rgba[..., :3] = [0.8, 0.4, 0.2]
    rgba[..., 3] = 0.5
    rgba[0, 0, 3] = 1.0
    write_image(tmp_path / "a.png", rgba, bits=16)
    img, alpha = read_rgba(tmp_path / "a.png")
    np.testing.assert_allclose(alpha[1, 1], 0.5, atol=1e-4)
    np.testing.assert_allclose(img[1, 1], [0.4, 0.2, 0.1], atol=1e-4)  # over black
    np.testing.assert_allclose(img[0, 0], [0.8, 0.4, 0.2], atol=1e-4)
    view = _View(img, alpha > 0.5, alpha)
    on_white = Background("constant", (1.0, 1.0, 1.0), "test").photo(view)
    np.testing.assert_allclose(on_white[1, 1], [0.9, 0.7, 0.6], atol=1e-4)
    assert read_image(tmp_path / "a.png")[0][1, 1] == pytest.approx(img[1, 1])


def test_nerf_lego_rgba_is_straight(shared_data):
    """Real NeRF-synthetic PNGs: partial pixels hold colours above their alpha (not
    premultiplied); the loader returns alpha·RGB, which never exceeds alpha."""
    from mitremesh.io.images import read_raw, read_rgba

    path = shared_data / "formats" / "nerf_lego" / "train" / "r_0.png"
    if not path.is_file():
        pytest.skip(f"{path} not present")
    raw = read_raw(path).astype(np.float32) / 255
    a = raw[..., 3]
    partial = (a > 0.05) & (a < 0.95)
    assert (raw[partial][:, :3].max(axis=1) > a[partial] + 0.02).mean() > 0.2
    img, alpha = read_rgba(path)
    assert (img.max(axis=2) <= alpha + 1e-6).all()


# ---------------------------------------------------------------------------------------
# rendering: a per-pixel background composited in numpy, gradients by finite differences
# ---------------------------------------------------------------------------------------

RES = 32


@pytest.fixture(scope="module")
def sphere_scene(mi):
    from _render_scenes import camera, sphere

    v, f, c = sphere(3)
    yy, xx = np.mgrid[0:RES, 0:RES] / RES
    bg = np.stack([xx, 1 - yy, 0.5 + 0.4 * np.sin(6 * xx)], -1).astype(np.float32)
    return v, f, c, camera(RES), bg


def _loss_cfg():
    from mitremesh.config import RefineConfig

    cfg = RefineConfig()
    cfg.loss.ssim_weight, cfg.loss.w_mask, cfg.loss.w_geo, cfg.loss.w_rgb = 0.0, 0.0, 0.0, 1.0
    return cfg


def _value(r, v, f, c, bg, photo, spp, seed):
    from collections import defaultdict

    from mitremesh.optimize.refine import _image_losses

    out = r.render(0, channels=("rgb", "alpha"), spp=spp, seed=seed)
    terms = defaultdict(float)
    full = np.ones((RES, RES), bool)
    grads = _image_losses(out, photo, full, full, None, _loss_cfg(), 1.0, terms, 1, bg)
    return terms["rgb"], grads


def test_constant_background_equals_composited_image(sphere_scene):
    from mitremesh.config import RenderConfig
    from mitremesh.render.renderer import MeshRenderer

    v, f, c, cam, _ = sphere_scene
    r = MeshRenderer([cam], RenderConfig(spp=16))
    r.set_mesh(v, f, c, requires_grad=False)
    black = r.render(0, channels=("rgb", "alpha"), seed=3)
    r.set_background((0.2, 0.9, 0.4))
    assert r.background == (0.2, 0.9, 0.4)
    on = r.render(0, channels=("rgb",), seed=3)["rgb"]
    np.testing.assert_allclose(
        on, composite(black["rgb"], black["alpha"], np.float32([0.2, 0.9, 0.4])), atol=1e-5
    )


def test_per_pixel_background_gradient_matches_fd(sphere_scene):
    """d(loss of the composite)/d(translation): the alpha term -Σ g·B carries the
    background; without it the gradient is far off (the test can fail)."""
    from mitremesh.config import RenderConfig
    from mitremesh.render.renderer import MeshRenderer

    v, f, c, cam, bg = sphere_scene
    photo = np.full((RES, RES, 3), 2.0, np.float32)  # above every composite: L1 is linear
    r = MeshRenderer([cam], RenderConfig(spp=8, spp_silhouette=256))
    dv, h = np.tile([1.0, 0.0, 0.0], (len(v), 1)), 8e-3
    vals = []
    for sgn in (1.0, -1.0):
        r.set_mesh(v + sgn * h * dv, f, c, requires_grad=False)
        vals.append(np.mean([_value(r, v, f, c, bg, photo, 1024, s)[0] for s in (0, 1, 2)]))
    fd = (vals[0] - vals[1]) / (2 * h)
    ad, ad_no_bg = [], []
    r.set_mesh(v, f, c)
    for s in range(12):
        _, grads = _value(r, v, f, c, bg, photo, None, s)
        r.backward(0, grads, seed=s)
        ad.append(float((r.gradients()[0] * dv).sum()))
        _value(r, v, f, c, bg, photo, None, s)
        r.backward(0, {"rgb": grads["rgb"]}, seed=s)
        ad_no_bg.append(float((r.gradients()[0] * dv).sum()))
    sem = float(np.std(ad) / np.sqrt(len(ad)))  # silhouette sampling noise of the AD side
    ad, ad_no_bg = float(np.mean(ad)), float(np.mean(ad_no_bg))
    assert abs(ad - fd) <= 0.05 * abs(fd) + 2 * sem, f"AD {ad:.4f} +- {sem:.4f} vs FD {fd:.4f}"
    assert sem < 0.2 * abs(fd)
    assert abs(ad_no_bg - fd) > 0.2 * abs(fd), f"background ignored: {ad_no_bg:.4f}"


# ---------------------------------------------------------------------------------------
# refinement on a small generated scene
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def white_band(tmp_path_factory, mi):
    from mitremesh.io.meshes import load_mesh
    from mitremesh.pipeline import load_capture
    from mitremesh.scenegen import SceneConfig, make_scene

    out = tmp_path_factory.mktemp("band_white")
    meta = make_scene("band", out, SceneConfig(views=16, resolution=48, spp=4, background="white"))
    return load_capture(out), load_mesh(out / meta["init_mesh"]), load_mesh(out / meta["gt_mesh"])


def _cfg(iterations):
    from mitremesh import config

    cfg = config.preset("fast")
    cfg.iterations, cfg.remesh_every, cfg.checkpoint_every = iterations, 8, 0
    return cfg


def test_refine_detects_white_and_logs_it_in_stats(white_band, tmp_path):
    from mitremesh.pipeline import refine_to_folder

    cap, init, gt = white_band
    summary = refine_to_folder(cap, init, tmp_path, _cfg(4), gt=gt, progress=False)
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["background"]["mode"] == "constant"
    assert stats["background"]["color"] == pytest.approx([1, 1, 1], abs=0.01)
    assert "outside the masks" in stats["background"]["source"]
    assert summary["psnr_masked_init"] > 15  # compared on white, not on black
    # eval reads the run's background from its stats, or takes --background
    from mitremesh.evaluate.harness import evaluate_mesh
    from mitremesh.io.meshes import load_mesh

    refined = load_mesh(tmp_path / "refined.ply")
    m = evaluate_mesh(cap, refined, tmp_path / "eval", stats=stats, write_report=False)
    assert m["background"]["color"] == pytest.approx([1, 1, 1], abs=0.01)
    m_black = evaluate_mesh(
        cap, refined, tmp_path / "eval_b", EvalConfig(background="black"), write_report=False
    )
    assert m_black["background"]["color"] == [0, 0, 0]
    on_white, on_black = (x["render"]["evaluated"]["psnr"] for x in (m, m_black))
    assert on_white > on_black + 5  # renders on black against photos on white


def test_cli_rejects_a_bad_background(tmp_path, capsys):
    from mitremesh.cli import main

    argv = ["refine", "--capture", str(tmp_path), "--mesh", "m.ply", "--out", str(tmp_path)]
    assert main(argv + ["--background", "0.5,0.5"]) == 2
    assert "background: expected" in capsys.readouterr().err


@pytest.mark.slow
def test_refine_without_masks_improves_chamfer_and_psnr(white_band):
    """Masks removed: no silhouette term, RGB loss inside the eroded rendered coverage,
    the background detected outside the initial mesh's coverage."""
    from mitremesh.metrics import chamfer
    from mitremesh.optimize.refine import refine
    from mitremesh.optimize.report import render_metrics
    from mitremesh.render.renderer import MeshRenderer

    cap, init, gt = white_band
    bare = replace(cap, views=[replace(v, mask=None) for v in cap.views])
    renderer = MeshRenderer([v.camera for v in cap.views])
    res = refine(bare, init, _cfg(60), progress=False, renderer=renderer)
    assert "mask" not in res.stats["steps"][-1]
    assert res.background.color == pytest.approx((1, 1, 1), abs=0.02)
    # 30k samples: the estimate's spread (~0.6 %) is far inside the asserted 10 % gain
    cd0, cd1 = (chamfer(m, gt, samples=30_000)["mean"] for m in (res.initial, res.mesh))
    ids = cap.test_ids
    m0, _ = render_metrics(renderer, cap, res.initial, ids, background=res.background)
    m1, _ = render_metrics(renderer, cap, res.mesh.with_attrs(["color"]), ids, 4, res.background)
    print(
        f"no masks: CD {cd0:.4f} -> {cd1:.4f}, PSNR {m0['psnr_masked']:.2f} -> {m1['psnr_masked']:.2f}"
    )
    assert cd1 < 0.9 * cd0
    assert m1["psnr_masked"] > m0["psnr_masked"] + 1.0
