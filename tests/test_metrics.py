"""Metrics against hand-computed values and slow direct formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from mitremesh.geometry import sample_surface
from mitremesh.mesh import Mesh
from mitremesh.metrics import (
    chamfer,
    gaussian_kernel1d,
    gaussian_window,
    psnr,
    ssim,
    ssim_map,
)

# -- Chamfer / F-score ------------------------------------------------------------------


def test_chamfer_of_point_sets_by_hand():
    a = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    b = np.array([[0.0, 0, 0.5]])
    r = chamfer(a, b, threshold=0.6)
    far = math.sqrt(1 + 0.25)
    assert r["accuracy"] == pytest.approx((0.5 + far) / 2)
    assert r["completeness"] == pytest.approx(0.5)
    assert r["mean"] == pytest.approx(((0.5 + far) / 2 + 0.5) / 2)
    assert r["precision"] == 0.5 and r["recall"] == 1.0
    assert r["fscore"] == pytest.approx(2 * 0.5 * 1.0 / 1.5)


def test_chamfer_cap_clip_and_drop():
    a = np.array([[0.0, 0, 0], [3.0, 0, 0]])
    b = np.array([[0.0, 0, 1.0]])
    clip = chamfer(a, b, cap=2.0, threshold=0.5)
    drop = chamfer(a, b, cap=2.0, threshold=0.5, cap_mode="drop")
    # a -> b distances: 1 and sqrt(10) (> cap)
    assert clip["accuracy"] == pytest.approx((1.0 + 2.0) / 2)
    assert drop["accuracy"] == pytest.approx(1.0)
    assert clip["completeness"] == drop["completeness"] == pytest.approx(1.0)


def test_chamfer_default_threshold_is_one_percent_of_reference_diagonal():
    b = np.array([[0.0, 0, 0], [3.0, 4.0, 0]])  # diagonal 5
    r = chamfer(b + [0.04, 0, 0], b)
    assert r["threshold"] == pytest.approx(0.05)
    assert r["fscore"] == 1.0
    assert chamfer(b + [0.06, 0, 0], b)["fscore"] == 0.0


def _square(z: float, size: float = 1.0) -> Mesh:
    p = np.array([[0, 0, z], [size, 0, z], [size, size, z], [0, size, z]], dtype=float)
    return Mesh(p, np.array([[0, 1, 2], [0, 2, 3]]))


def test_chamfer_of_parallel_squares_is_their_distance():
    r = chamfer(_square(0.1), _square(0.0), samples=20_000, seed=3)
    # nearest samples are 0.1 away plus a sub-spacing lateral offset
    assert r["accuracy"] == pytest.approx(0.1, abs=2e-3)
    assert r["completeness"] == pytest.approx(0.1, abs=2e-3)
    assert chamfer(_square(0.1), _square(0.0), samples=5000, threshold=0.05)["fscore"] == 0
    assert chamfer(_square(0.1), _square(0.0), samples=5000, threshold=0.2)["fscore"] == 1


def test_chamfer_samples_area_weighted():
    # a unit square split into a big and a tiny triangle still samples uniformly in area:
    # points of the reference square vs. a uniformly sampled point set agree closely.
    p = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.99, 0.0, 0]], dtype=float)
    skewed = Mesh(p, np.array([[0, 4, 2], [4, 1, 2], [0, 2, 3]]))
    rng = np.random.default_rng(0)
    uniform = np.column_stack([rng.random(20_000), rng.random(20_000), np.zeros(20_000)])
    r = chamfer(skewed, uniform, samples=20_000)
    assert r["mean"] < 0.004


def _tilted() -> Mesh:
    """The unit square with one corner lifted (distances to z = 0 vary over it)."""
    p = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0.3], [0, 1, 0]], dtype=float)
    return Mesh(p, np.array([[0, 1, 2], [0, 2, 3]]))


def test_chamfer_mesh_and_tuple_inputs_agree_and_are_seeded():
    m = _square(0.0)
    r1 = chamfer(m, _tilted(), samples=2000, seed=1)
    r2 = chamfer((m.positions, m.faces), _tilted(), samples=2000, seed=1)
    assert r1 == r2
    assert chamfer(m, _tilted(), samples=2000, seed=2)["mean"] != r1["mean"]


def test_chamfer_of_a_mesh_with_itself_is_zero():
    """Distances go to the other mesh's surface, not to its samples: no sampling floor."""
    s = trimesh.creation.icosphere(subdivisions=3)
    m = Mesh(np.asarray(s.vertices), np.asarray(s.faces))
    assert chamfer(m, m, samples=5000)["mean"] < 1e-12
    pts = sample_surface(m.positions, m.faces, 5000, seed=7)[0]
    assert chamfer(pts, m, samples=5000)["accuracy"] < 1e-12  # points on the mesh
    # two independent draws of points keep the sampling floor (point sets are points)
    assert chamfer(pts, sample_surface(m.positions, m.faces, 5000, seed=8)[0])["mean"] > 1e-3


def test_chamfer_rejects_bad_input():
    with pytest.raises(ValueError, match="a must be"):
        chamfer(np.zeros((3, 2)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="pass one explicitly"):
        chamfer(np.zeros((2, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="cap_mode"):
        chamfer(np.zeros((1, 3)), np.zeros((1, 3)), cap=1.0, cap_mode="x")


# -- PSNR ---------------------------------------------------------------------------------


def test_psnr_constant_offset():
    rng = np.random.default_rng(0)
    ref = rng.random((16, 12, 3)) * 0.8
    assert psnr(ref + 0.1, ref) == pytest.approx(20.0)  # MSE 0.01
    assert psnr(ref, ref) == math.inf
    assert psnr(ref + 0.1, ref, data_range=2.0) == pytest.approx(20.0 + 20 * math.log10(2))


def test_psnr_masked_counts_only_selected_pixels():
    ref = np.zeros((10, 10))
    img = ref.copy()
    img[:, :5] = 0.2  # MSE 0.04 on the left half
    mask = np.zeros((10, 10), bool)
    mask[:, :5] = True
    assert psnr(img, ref, mask) == pytest.approx(10 * math.log10(1 / 0.04))
    assert psnr(img, ref, ~mask) == math.inf
    assert psnr(img, ref) == pytest.approx(10 * math.log10(1 / 0.02))
    with pytest.raises(ValueError, match="no pixel"):
        psnr(img, ref, np.zeros((10, 10), bool))


# -- SSIM ---------------------------------------------------------------------------------


def test_gaussian_window():
    w = gaussian_window()
    assert w.shape == (11, 11)
    assert w.sum() == pytest.approx(1.0)
    g = gaussian_kernel1d()
    assert g[5] / g[6] == pytest.approx(math.exp(1 / (2 * 1.5**2)))
    assert np.allclose(w, w.T)


def test_ssim_identical_is_one():
    rng = np.random.default_rng(1)
    img = rng.random((20, 24, 3))
    assert ssim(img, img) == pytest.approx(1.0)
    assert np.allclose(ssim_map(img, img), 1.0)


def test_ssim_of_constant_images_matches_closed_form():
    a, b = 0.3, 0.6
    x, y = np.full((30, 30), a), np.full((30, 30), b)
    c1 = 0.01**2
    expected = (2 * a * b + c1) / (a * a + b * b + c1)  # sigma terms vanish
    s = ssim_map(x, y)
    assert np.allclose(s[5:-5, 5:-5], expected)
    mask = np.zeros((30, 30), bool)
    mask[5:-5, 5:-5] = True
    assert ssim(x, y, mask) == pytest.approx(expected)


def _ssim_direct(x: np.ndarray, y: np.ndarray, i: int, j: int) -> float:
    """SSIM at pixel (i, j) straight from Wang et al.'s formula, zero outside the image."""
    w = gaussian_window()
    xp, yp = np.pad(x, 5), np.pad(y, 5)
    px, py = xp[i : i + 11, j : j + 11], yp[i : i + 11, j : j + 11]
    mx, my = (w * px).sum(), (w * py).sum()
    vx = (w * px * px).sum() - mx * mx
    vy = (w * py * py).sum() - my * my
    cxy = (w * px * py).sum() - mx * my
    c1, c2 = 0.01**2, 0.03**2
    return (2 * mx * my + c1) * (2 * cxy + c2) / ((mx * mx + my * my + c1) * (vx + vy + c2))


@pytest.mark.parametrize("pixel", [(0, 0), (3, 17), (12, 9), (23, 23)])
def test_ssim_map_matches_direct_formula(pixel):
    rng = np.random.default_rng(2)
    x = rng.random((24, 24))
    y = np.clip(x + 0.1 * rng.normal(size=x.shape), 0, 1)
    assert ssim_map(x, y)[pixel] == pytest.approx(_ssim_direct(x, y, *pixel), rel=1e-10)


def test_ssim_interior_matches_scikit_image():
    skm = pytest.importorskip("skimage.metrics")
    rng = np.random.default_rng(3)
    x = rng.random((40, 36))
    y = np.clip(x + 0.2 * rng.normal(size=x.shape), 0, 1)
    _, ref = skm.structural_similarity(
        x,
        y,
        gaussian_weights=True,
        sigma=1.5,
        use_sample_covariance=False,
        data_range=1.0,
        full=True,
    )
    assert np.allclose(ssim_map(x, y)[5:-5, 5:-5], ref[5:-5, 5:-5], atol=1e-10)


def test_ssim_colour_is_mean_of_channels_and_masked_mean():
    rng = np.random.default_rng(4)
    x = rng.random((16, 16, 3))
    y = np.clip(x + 0.1 * rng.normal(size=x.shape), 0, 1)
    per = [ssim(x[..., c], y[..., c]) for c in range(3)]
    assert ssim(x, y) == pytest.approx(np.mean(per))
    mask = np.zeros((16, 16), bool)
    mask[2:9, 4:12] = True
    assert ssim(x, y, mask) == pytest.approx(ssim_map(x, y)[mask].mean())
    assert ssim(x, y) < 1.0


def test_image_metrics_reject_shape_mismatch():
    with pytest.raises(ValueError, match="same shape"):
        ssim(np.zeros((4, 4)), np.zeros((4, 5)))
    with pytest.raises(ValueError, match="mask must have shape"):
        psnr(np.zeros((4, 4)), np.zeros((4, 4)), np.ones((3, 3), bool))
