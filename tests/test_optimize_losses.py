"""Finite-difference checks of the numpy losses, regularizers and the optimizer."""

from __future__ import annotations

import numpy as np
import pytest

from mitremesh.config import OptimConfig
from mitremesh.geometry import uniform_laplacian
from mitremesh.mesh import Mesh
from mitremesh.optimize.losses import l1_loss, rgb_loss, ssim_loss
from mitremesh.optimize.optimizer import AdaptiveOptimizer, init_state
from mitremesh.optimize.regularizers import (
    Regularizer,
    face_adjacency_mean,
    laplacian_loss,
    normal_consistency_loss,
)


def _fd_check(fun, x, grad, idx, h=1e-3, rtol=2e-2, atol=1e-6):
    for i in idx:
        xp, xm = x.copy(), x.copy()
        xp.flat[i] += h
        xm.flat[i] -= h
        fd = (fun(xp) - fun(xm)) / (2 * h)
        assert abs(fd - grad.flat[i]) <= atol + rtol * abs(fd), (i, fd, grad.flat[i])


def test_ssim_identical_is_zero_loss():
    rng = np.random.default_rng(0)
    img = rng.random((20, 24, 3)).astype(np.float32)
    v, g = ssim_loss(img, img)
    assert abs(v) < 1e-5
    assert np.abs(g).max() < 1e-4


@pytest.mark.parametrize("masked", [False, True])
def test_ssim_gradient_matches_finite_differences(masked):
    rng = np.random.default_rng(1)
    x = rng.random((16, 18, 3)).astype(np.float64)
    y = rng.random((16, 18, 3)).astype(np.float64)
    mask = (rng.random((16, 18)) > 0.3) if masked else None
    _, g = ssim_loss(x.astype(np.float32), y.astype(np.float32), mask)
    idx = rng.choice(x.size, 25, replace=False)
    _fd_check(
        lambda z: ssim_loss(z.astype(np.float32), y.astype(np.float32), mask)[0],
        x,
        g,
        idx,
        h=1e-2,
        rtol=5e-2,
        atol=2e-5,
    )


def test_l1_and_rgb_gradients():
    rng = np.random.default_rng(2)
    x = rng.random((8, 8, 3))
    y = rng.random((8, 8, 3))
    _, g = l1_loss(x, y)
    idx = rng.choice(x.size, 20, replace=False)
    _fd_check(lambda z: l1_loss(z, y)[0], x, g, idx, h=1e-5)
    v, g = rgb_loss(x.astype(np.float32), y.astype(np.float32), None, 0.2)
    assert v > 0
    _fd_check(
        lambda z: rgb_loss(z.astype(np.float32), y.astype(np.float32), None, 0.2)[0],
        x,
        g,
        idx,
        h=1e-2,
        rtol=5e-2,
        atol=2e-5,
    )


def _icosphere(subdiv=2):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdiv)
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def test_regularizer_gradients():
    v, f = _icosphere(1)
    rng = np.random.default_rng(3)
    v = v + 0.05 * rng.normal(size=v.shape)
    lap = uniform_laplacian(len(v), f)
    _, g = laplacian_loss(v, lap, 0.3)
    idx = rng.choice(v.size, 20, replace=False)
    _fd_check(lambda z: laplacian_loss(z, lap, 0.3)[0], v, g, idx, h=1e-5)
    mean = face_adjacency_mean(f)
    _, g = normal_consistency_loss(v, f, mean)
    _fd_check(lambda z: normal_consistency_loss(z, f, mean)[0], v, g, idx, h=1e-6, atol=1e-7)


def test_regularizer_matches_reference_and_differences():
    """The Dr.Jit Regularizer: the numpy reference's values and gradients (float64 to
    rounding, float32 to its precision) and a finite-difference check of its own."""
    v, f = _icosphere(2)
    rng = np.random.default_rng(5)
    v = v + 0.03 * rng.normal(size=v.shape) + np.array([300.0, -200.0, 100.0])  # far off
    lap = uniform_laplacian(len(v), f)
    v_lap, g_lap = laplacian_loss(v, lap, 0.2)
    v_nc, g_nc = normal_consistency_loss(v, f, face_adjacency_mean(f))
    ref_g = g_lap + 0.5 * g_nc
    for dtype, tol in ((np.float64, 1e-9), (np.float32, 1e-4)):
        reg = Regularizer(len(v), f, dtype=dtype)
        val, g, parts = reg(v, 0.2, 0.5)
        assert g.shape == v.shape and g.dtype == np.float64
        assert parts["laplacian"] == pytest.approx(v_lap, rel=tol)
        assert parts["normal_consistency"] == pytest.approx(v_nc, rel=tol)
        assert val == pytest.approx(v_lap + 0.5 * v_nc, rel=tol)
        assert np.linalg.norm(g - ref_g) <= tol * np.linalg.norm(ref_g)
    reg = Regularizer(len(v), f, dtype=np.float64)
    _, g, _ = reg(v, 0.2, 1.0)  # (a given scale: the gradient holds the mean edge fixed)
    idx = rng.choice(v.size, 20, replace=False)
    _fd_check(lambda z: reg(z, 0.2, 1.0)[0], v, g, idx, h=1e-6, atol=1e-7)


def test_normal_consistency_zero_on_plane():
    xs, ys = np.meshgrid(np.arange(5.0), np.arange(5.0))
    v = np.stack([xs.ravel(), ys.ravel(), np.zeros(25)], 1)
    idx = np.arange(25).reshape(5, 5)
    a, b, c, d = (
        idx[:-1, :-1].ravel(),
        idx[:-1, 1:].ravel(),
        idx[1:, :-1].ravel(),
        idx[1:, 1:].ravel(),
    )
    f = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    val, _ = normal_consistency_loss(v, f, face_adjacency_mean(f))
    assert val < 1e-12
    assert Regularizer(25, f, dtype=np.float64)(v, 1.0)[2]["normal_consistency"] < 1e-12


def test_adaptive_optimizer_descends_quadratic():
    """Minimizing ‖v − target‖² moves every vertex to its target."""
    v, f = _icosphere(1)
    target = v * 1.3
    mesh = Mesh(v.copy(), f, {"color": np.full((len(v), 3), 0.5)})
    init_state(mesh, ref_len=0.1)
    opt = AdaptiveOptimizer(OptimConfig(w_lap=0.0, lr=0.3, lr_ramp=5))
    lap = uniform_laplacian(mesh.V, f)
    start = np.linalg.norm(mesh.positions - target, axis=1).mean()
    for _ in range(200):
        opt.advance()
        opt.step_positions(mesh, 2 * (mesh.positions - target), lap)
        opt.step_colors(mesh, 2 * (mesh.attrs["color"] - 0.8))
    end = np.linalg.norm(mesh.positions - target, axis=1).mean()
    assert end < 0.05 * start
    assert np.allclose(mesh.attrs["color"], 0.8, atol=0.02)


def test_clip_does_not_freeze_components_without_history():
    v, f = _icosphere(0)
    mesh = Mesh(v.copy(), f)
    init_state(mesh, ref_len=0.1)
    opt = AdaptiveOptimizer(OptimConfig(w_lap=0.0))
    lap = uniform_laplacian(mesh.V, f)
    g = np.zeros_like(v)
    g[:, 0] = 1.0
    opt.advance()
    opt.step_positions(mesh, g, lap)
    before = mesh.positions.copy()
    g2 = np.zeros_like(v)
    g2[:, 1] = 1.0  # a component that had no gradient in step 1
    opt.advance()
    opt.step_positions(mesh, g2, lap)
    assert np.all(np.abs(mesh.positions[:, 1] - before[:, 1]) > 0)


def _ssim_full_frame(x, y, mask):
    """The obvious full-frame SSIM loss and gradient (reference for the cropped one)."""
    from mitremesh.metrics import filter2d, gaussian_kernel1d

    k = gaussian_kernel1d()
    c1, c2 = 0.01**2, 0.03**2
    mx, my = filter2d(x, k), filter2d(y, k)
    sxx = filter2d(x * x, k) - mx * mx
    syy = filter2d(y * y, k) - my * my
    sxy = filter2d(x * y, k) - mx * my
    a1, a2, b1, b2 = 2 * mx * my + c1, 2 * sxy + c2, mx * mx + my * my + c1, sxx + syy + c2
    s = a1 * a2 / (b1 * b2)
    m = mask[..., None].astype(np.float64)
    n = m.sum() * x.shape[2]
    w = -m / n
    d_sxx, d_sxy = -s / b2, 2 * s / a2
    d_mx = s * (2 * my / a1 - 2 * mx / b1) - 2 * mx * d_sxx - my * d_sxy
    grad = filter2d(w * d_mx, k) + 2 * x * filter2d(w * d_sxx, k) + y * filter2d(w * d_sxy, k)
    return 1.0 - (s * m).sum() / n, grad


def test_masked_losses_on_the_mask_box_equal_the_full_frame():
    """The crop to the mask's bounding box changes neither the values nor the gradients."""
    rng = np.random.default_rng(4)
    x = rng.random((40, 52, 3)).astype(np.float32)
    y = rng.random((40, 52, 3)).astype(np.float32)
    mask = np.zeros((40, 52), bool)
    mask[14:25, 20:31] = rng.random((11, 11)) > 0.2
    v, g = ssim_loss(x, y, mask)
    v_ref, g_ref = _ssim_full_frame(x.astype(np.float64), y.astype(np.float64), mask)
    assert abs(v - v_ref) < 1e-5
    np.testing.assert_allclose(g, g_ref, atol=1e-6 * np.abs(g_ref).max() * 10)
    assert np.abs(g[:8]).max() == 0 and np.abs(g_ref[:8]).max() == 0  # zero far away
    v1, g1 = l1_loss(x, y, mask)
    d = x.astype(np.float64) - y
    assert abs(v1 - np.abs(d)[mask].mean()) < 1e-6
    np.testing.assert_allclose(g1, np.sign(d) * mask[..., None] / (3 * mask.sum()), atol=1e-9)
