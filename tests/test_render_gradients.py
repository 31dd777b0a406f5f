"""vcolor_projective gradients against finite differences on tiny scenes.

Each case states its tolerance: |AD - FD| <= rtol * |FD|. The FD references use common
random numbers (same seeds at +h and -h) and many samples per pixel so that coverage
flips average out; the AD side averages a few seeds at the renderer's default spp.
"""

from __future__ import annotations

import numpy as np
import pytest
from _render_scenes import camera, finite_difference, gradient, sphere, weights

from mitremesh.config import RenderConfig
from mitremesh.io.camera import Camera
from mitremesh.render.renderer import MeshRenderer

RES = 40


@pytest.fixture(scope="module")
def scene():
    v, f, c = sphere(3)
    return v, f, c


def _renderer(spp_silhouette: int) -> MeshRenderer:
    return MeshRenderer([camera(RES)], RenderConfig(spp=8, spp_silhouette=spp_silhouette))


def _check(r, scene, dv, dc, channels, h, rtol, fd_spp=2048):
    v, f, c = scene
    w = {k: weights(RES)[k] for k in channels}
    fd = finite_difference(r, v, f, c, dv, dc, h, w, spp=fd_spp, seeds=(0, 1, 2))
    ad, err = gradient(r, v, f, c, dv, dc, w, n_seeds=12)
    return fd, ad, err, abs(ad - fd) <= rtol * abs(fd)


# (name, direction builder, channels, FD step, relative tolerance)
CASES = [
    (
        "translate_image_plane",
        lambda v: np.tile([1.0, 0, 0], (len(v), 1)),
        ("alpha", "rgb"),
        8e-3,
        0.05,
    ),
    (
        "translate_view_axis",
        lambda v: np.tile([-0.1, -0.07, -1.0], (len(v), 1)),
        ("depth", "alpha"),
        8e-3,
        0.05,
    ),
    ("scale", lambda v: v.copy(), ("rgb", "alpha", "depth", "normal"), 8e-3, 0.05),
    # a shear turns the normals (a scale does not): the vertex-normal derivative path
    (
        "shear",
        lambda v: np.stack([v[:, 1], 0 * v[:, 1], 0 * v[:, 1]], axis=1),
        ("normal",),
        8e-3,
        0.05,
    ),
]


@pytest.mark.parametrize("name,direction,channels,h,rtol", CASES, ids=[c[0] for c in CASES])
def test_position_gradients_match_fd(scene, name, direction, channels, h, rtol):
    r = _renderer(spp_silhouette=256)
    dv = direction(scene[0])
    fd, ad, err, ok = _check(r, scene, dv, np.zeros_like(dv), channels, h, rtol)
    assert ok, f"{name}: AD {ad:.3f} +- {err:.3f} vs FD {fd:.3f} (rtol {rtol})"


def test_vertex_colour_gradient_matches_fd(scene):
    """Colours enter linearly: FD is exact up to float32 rounding (rtol 1e-3)."""
    v, f, c = scene
    r = _renderer(spp_silhouette=1)
    r.set_mesh(v, f, c)
    ids, _ = r.triangle_ids(0)
    i = int(f[ids[RES // 2, RES // 2], 0])
    dc = np.zeros_like(c)
    dc[i] = [1.0, -0.5, 0.25]
    dv = np.zeros_like(v)
    w = {"rgb": weights(RES)["rgb"]}
    fd = finite_difference(r, v, f, c, dv, dc, 1e-2, w, spp=8, seeds=(0,))
    r.set_mesh(v, f, c)
    r.render(0, channels=("rgb",), seed=0)
    r.backward(0, w)
    _, g_c = r.gradients()
    ad = float((g_c * dc).sum())
    assert abs(fd) > 1e-3
    assert abs(ad - fd) <= 1e-3 * abs(fd), (ad, fd)


def test_silhouette_vertex_gradient_matches_fd():
    """One outline vertex of a coarse sphere moved outwards in the image plane: only the
    silhouette terms see it (rtol 0.05). The mesh is coarse so that no adjacent face flips
    between front and back facing within the FD step."""
    v, f, c = sphere(1)
    cam = camera(RES)
    r = _renderer(spp_silhouette=256)
    r.set_mesh(v, f, c)
    n = v / np.linalg.norm(v, axis=1, keepdims=True)
    view = cam.center - v
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    facing = np.abs((n * view).sum(1))
    i = int(np.argmin(np.where(r.visibility(0), facing, np.inf)))
    dv = np.zeros_like(v)
    dv[i] = n[i] - (n[i] @ view[i]) * view[i]
    fd, ad, err, ok = _check(
        r, (v, f, c), dv, np.zeros_like(dv), ("alpha", "rgb"), 1e-2, 0.05, 4096
    )
    assert abs(fd) > 1.0, "vertex does not move the outline"
    assert ok, f"AD {ad:.4f} +- {err:.4f} vs FD {fd:.4f}"


def test_interior_only_fails_silhouette_check(scene):
    """With the silhouette pass off (spp_silhouette=0, an interior-only estimator like
    prb/aov), the image-plane translation check above fails: the test can fail."""
    name, direction, channels, h, rtol = CASES[0]
    r = _renderer(spp_silhouette=0)
    dv = direction(scene[0])
    fd, ad, err, ok = _check(r, scene, dv, np.zeros_like(dv), channels, h, rtol)
    assert not ok, f"interior-only AD {ad:.3f} unexpectedly matches FD {fd:.3f}"
    assert abs(ad - fd) > 0.15 * abs(fd)


def test_open_quad_boundary_translation_matches_analytic():
    """A fronto-parallel square translated along x: d/dtx sum(ramp * alpha) has the closed
    form (f/z) * h_px * w_px / W (only its boundary edges move; rtol 0.03)."""
    res = 48
    f_px = 0.5 * res / np.tan(np.radians(20))
    c2w = np.eye(4)
    c2w[2, 3] = -3.0
    cam = Camera(f_px, f_px, res / 2, res / 2, res, res, c2w, 0.1, 10.0)
    s = 0.5
    v = np.array([[-s, -s, 0], [s, -s, 0], [s, s, 0], [-s, s, 0.0]]) + [0.05, 0.02, 0]
    f = np.array([[0, 1, 2], [0, 2, 3]])
    r = MeshRenderer([cam], RenderConfig(spp=4, spp_silhouette=1024))
    r.set_mesh(v, f, np.full((4, 3), 0.5))
    yy, xx = np.mgrid[0:res, 0:res]
    ramp = ((xx + 0.5 * yy) / res).astype(np.float32)
    width_px = f_px * 2 * s / 3.0
    exact = {0: (f_px / 3) * width_px * width_px / res, 1: 0.5 * (f_px / 3) * width_px**2 / res}
    for axis, ref in exact.items():
        vals = []
        for seed in range(16):
            r.render(0, channels=("alpha",), seed=seed)
            r.backward(0, {"alpha": ramp}, seed=seed)
            vals.append(r.gradients()[0][:, axis].sum())
        assert abs(np.mean(vals) - ref) < 0.03 * ref, (axis, np.mean(vals), ref)


def test_stratified_silhouette_unbiased_and_less_noisy(scene):
    """At a low silhouette budget (4 samples per pixel of outline) both silhouette
    samplers match FD of the image-plane translation, and stratification (the default)
    has well under half the per-call spread of independent draws."""
    v, f, c = scene
    name, direction, channels, h, rtol = CASES[0]
    dv = direction(v)
    w = {k: weights(RES)[k] for k in channels}
    fd = None
    spread = {}
    for sampling in ("stratified", "independent"):
        cfg = RenderConfig(spp=8, spp_silhouette=4, silhouette_sampling=sampling)
        r = MeshRenderer([camera(RES)], cfg)
        if fd is None:
            fd = finite_difference(r, v, f, c, dv, np.zeros_like(c), h, w, 2048, (0, 1, 2))
        ad, err = gradient(r, v, f, c, dv, np.zeros_like(c), w, n_seeds=24)
        assert abs(ad - fd) <= max(rtol * abs(fd), 3 * err), f"{sampling}: {ad} +- {err} vs {fd}"
        spread[sampling] = err
    assert spread["stratified"] < 0.5 * spread["independent"], spread


def test_silhouette_sampling_is_validated():
    with pytest.raises(ValueError, match="silhouette_sampling"):
        MeshRenderer([camera(RES)], RenderConfig(silhouette_sampling="sobol"))
