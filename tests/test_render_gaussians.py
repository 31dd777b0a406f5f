"""Rendering Gaussians with Mitsuba's ellipsoids shape: colour, opacity and depth channels."""

from __future__ import annotations

import numpy as np
import pytest

from mitremesh.io.camera import Camera, look_at
from mitremesh.io.gaussian_ply import SH_C0, Gaussians, quat_to_matrix, save_gaussians

EXTENT = 3.0


def camera(eye=(0.0, 0.0, 3.0), size=48, f=60.0) -> Camera:
    return Camera(f, f, size / 2, size / 2, size, size, look_at(eye, (0.0, 0.0, 0.0)), near=0.1)


def few_gaussians() -> Gaussians:
    rng = np.random.default_rng(0)
    n = 6
    q = rng.normal(size=(n, 4))
    return Gaussians(
        means=rng.uniform(-0.5, 0.5, size=(n, 3)),
        scales=rng.uniform(0.05, 0.25, size=(n, 3)),
        quats=q / np.linalg.norm(q, axis=1, keepdims=True),
        opacities=rng.uniform(0.5, 0.95, size=n),
        sh=rng.normal(scale=0.8, size=(n, 1, 3)),
    )


def reference_render(g: Gaussians, cam: Camera, min_t: float = 0.01):
    """Slow, obvious per-pixel compositing (pixel centres) with the same model."""
    o, d = cam.pixel_rays()
    rot = quat_to_matrix(g.quats)  # (N, 3, 3)
    # ray in each Gaussian's unit-sphere frame: (P, N, 3)
    lo = np.einsum("nji,pnj->pni", rot, o[:, None, :] - g.means[None]) / g.scales[None]
    ld = np.einsum("nji,pj->pni", rot, d) / g.scales[None]
    a = (ld * ld).sum(-1)
    b = (lo * ld).sum(-1)
    t_peak = -b / a
    m2 = ((lo + t_peak[..., None] * ld) ** 2).sum(-1)
    # shell of radius EXTENT: entry distance, or no hit
    disc = b * b - a * ((lo * lo).sum(-1) - EXTENT**2)
    t_in = (-b - np.sqrt(np.maximum(disc, 0))) / a
    hit = (disc > 0) & (t_in > 0)
    alpha_i = np.minimum(g.opacities[None] * np.exp(-0.5 * m2), 0.9999) * hit
    z_i = (o[:, None, :] + t_peak[..., None] * d[:, None, :] - cam.center) @ cam.forward
    color = np.clip(g.colors, 0, None)
    order = np.argsort(np.where(hit, t_in, np.inf), axis=1)
    P = len(o)
    rgb, T, zs = np.zeros((P, 3)), np.ones(P), np.zeros(P)
    for k in range(g.N):
        i = order[:, k]
        live = T > min_t
        w = T * alpha_i[np.arange(P), i] * live
        rgb += w[:, None] * color[i]
        zs += w * z_i[np.arange(P), i]
        T = np.where(live, T * (1 - alpha_i[np.arange(P), i]), T)
    shape = (cam.height, cam.width)
    alpha = 1 - T
    depth = np.where(alpha > 1e-4, zs / np.maximum(alpha, 1e-4), 0)
    return rgb.reshape(*shape, 3), alpha.reshape(shape), depth.reshape(shape)


def test_matches_reference_compositing(mi):
    from mitremesh.render.gaussians import render_gaussians

    g = few_gaussians()
    cam = camera()
    out = render_gaussians(g, cam, spp=64, channels=("rgb", "alpha", "depth"))
    rgb, alpha, depth = reference_render(g, cam)
    assert out["rgb"].shape == (48, 48, 3) and out["alpha"].shape == (48, 48)
    assert np.abs(out["rgb"] - rgb).mean() < 0.01
    assert np.abs(out["alpha"] - alpha).mean() < 0.01
    inside = (alpha > 0.5) & (out["alpha"] > 0.5)
    assert inside.sum() > 100
    assert np.median(np.abs(out["depth"] - depth)[inside]) < 0.01


def test_colour_equals_volprim_rf_basic(mi, tmp_path):
    """Same compositing as Mitsuba's integrator (with its stopping rule: transmittance 0.01)."""
    from mitremesh.render.gaussians import render_gaussians
    from mitremesh.render.sensors import sensor_dict

    g = few_gaussians()
    cam = camera()
    p = tmp_path / "g.ply"
    save_gaussians(p, g)
    scene = mi.load_dict(
        {
            "type": "scene",
            "integrator": {"type": "volprim_rf_basic", "srgb_primitives": False},
            "sensor": sensor_dict(cam, spp=4),
            "g": {"type": "ellipsoids", "filename": str(p)},
        }
    )
    ref = np.array(mi.render(scene, seed=3))
    ours = render_gaussians(p, cam, spp=4, seed=3, channels=("rgb",), min_transmittance=0.01)
    # equal up to rounding, except where Mitsuba's fixed 1e-4 spawn offset skips a shell
    # entered less than 1e-4 after the previous one (ours: 1e-6 relative)
    diff = np.abs(ours["rgb"] - ref)
    assert (diff > 2e-3).mean() < 2e-3 and diff.max() < 0.02


def test_plane_depth_is_camera_z(mi):
    """A dense plane of flat Gaussians at z = 0 seen from z = 2.5: z-depth 2.5 everywhere."""
    from mitremesh.render.gaussians import GaussianRenderer

    u = np.linspace(-3, 3, 61)
    x, y = np.meshgrid(u, u)
    n = x.size
    g = Gaussians(
        means=np.stack([x.ravel(), y.ravel(), np.zeros(n)], axis=1),
        scales=np.tile([0.1, 0.1, 0.002], (n, 1)),
        # tilted by ~0.5 degree at random: with exactly coplanar, axis-aligned thin shells
        # Mitsuba's ellipsoid intersection misses ~1 ray in 3000 (measured)
        quats=np.tile([1.0, 0, 0, 0], (n, 1)) + np.random.default_rng(0).normal(0, 4e-3, (n, 4)),
        opacities=np.full(n, 0.9),
        sh=np.tile(((np.array([0.2, 0.4, 0.6]) - 0.5) / SH_C0)[None, None], (n, 1, 1)),
    )
    r = GaussianRenderer(g, min_transmittance=1e-3)
    cam = Camera(40, 40, 24, 24, 48, 48, look_at((0.3, 0.2, 2.5), (0.3, 0.2, 0.0)))
    out = r.render(cam, spp=4, channels=("rgb", "depth", "median_depth", "alpha"))
    assert out["alpha"].min() > 0.99
    np.testing.assert_allclose(out["depth"], 2.5, atol=4e-3)
    np.testing.assert_allclose(out["median_depth"], 2.5, atol=4e-3)
    np.testing.assert_allclose(
        out["rgb"],
        np.broadcast_to([0.2, 0.4, 0.6], (48, 48, 3)) * out["alpha"][..., None],
        atol=2e-3,
    )
    # a second camera reuses the sensor: its depth is again its own z
    side = Camera(40, 40, 24, 24, 48, 48, look_at((0.0, -1.0, 1.0), (0.0, 0.0, 0.0)))
    z_expected = np.sqrt(2.0)  # plane point on the optical axis is at distance sqrt(2)
    assert abs(r.render(side)["depth"][24, 24] - z_expected) < 0.02


def test_empty_and_bad_channels(mi):
    from mitremesh.render.gaussians import render_gaussians

    g = few_gaussians()
    empty = Gaussians(
        np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0), np.zeros((0, 1, 3))
    )
    out = render_gaussians(empty, camera(size=8), channels=("rgb", "alpha"))
    assert out["rgb"].shape == (8, 8, 3) and not out["alpha"].any()
    with pytest.raises(ValueError, match="normal"):
        render_gaussians(g, camera(size=8), channels=("normal",))
    outs = render_gaussians(
        g, [camera(size=8), camera(eye=(3.0, 0, 0), size=8)], channels=("alpha",)
    )
    assert len(outs) == 2 and all(o["alpha"].max() > 0.3 for o in outs)


def test_reused_sensor_equals_fresh_one_and_projects_like_camera(mi):
    """Cameras of one size share a sensor updated in place (no recompiles): the result must
    equal a fresh renderer's, and a small Gaussian must land where Camera.project says."""
    from mitremesh.render.gaussians import GaussianRenderer

    point = np.array([[0.3, -0.2, 0.1]])
    g = Gaussians(point, np.full((1, 3), 0.01), [[1.0, 0, 0, 0]], [0.9], np.zeros((1, 1, 3)))
    a = Camera(50, 50, 24, 24, 48, 48, look_at((0.0, 0.0, 3.0), (0.0, 0.0, 0.0)))
    b = Camera(70, 70, 20, 29, 48, 48, look_at((1.0, 1.0, 2.0), (0.0, 0.0, 0.0)))
    shared = GaussianRenderer(g)
    shared.render(a, channels=("alpha",))
    reused = shared.render(b, spp=16, channels=("alpha", "depth"))
    fresh = GaussianRenderer(g).render(b, spp=16, channels=("alpha", "depth"))
    np.testing.assert_allclose(reused["alpha"], fresh["alpha"], atol=1e-6)
    uv, z = b.project(point)
    peak = np.unravel_index(np.argmax(reused["alpha"]), reused["alpha"].shape)
    assert abs(peak[1] + 0.5 - uv[0, 0]) <= 1.0 and abs(peak[0] + 0.5 - uv[0, 1]) <= 1.0
    assert reused["depth"][peak] == pytest.approx(z[0], abs=1e-3)
