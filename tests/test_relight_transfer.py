"""Material transfer: one-to-one binding, k-NN with inverse distances and the normal test."""

from __future__ import annotations

import numpy as np
import pytest

from mitremesh.bench.materials import analytic_materials, bumpy_sphere, synthetic_cloud
from mitremesh.geometry import vertex_normals
from mitremesh.relight.r3dg import MaterialCloud
from mitremesh.relight.transfer import transfer_materials


@pytest.fixture(scope="module")
def sphere():
    mesh = bumpy_sphere(2)
    for k, v in analytic_materials(mesh.positions).items():
        mesh.set_attr(k, v)
    return mesh


def _cloud(pos, normals, bc, rough, metallic=None):
    n = len(pos)
    return MaterialCloud(
        pos, normals, bc, rough, np.zeros((n, 1)) if metallic is None else metallic, "test"
    )


def test_binding_copies_one_to_one_even_reordered(sphere):
    rng = np.random.default_rng(1)
    perm = rng.permutation(sphere.V)
    bc = rng.random((sphere.V, 3))
    rough = rng.random((sphere.V, 1))
    cloud = _cloud(sphere.positions[perm], None, bc[perm], rough[perm])
    out, rep = transfer_materials(sphere.with_attrs([]), cloud)
    assert rep.method == "binding"
    np.testing.assert_allclose(out.attrs["base_color"], bc)
    np.testing.assert_allclose(out.attrs["roughness"], rough)


def test_knn_matches_a_slow_reference(sphere):
    cloud = synthetic_cloud(sphere, count=3 * sphere.V, seed=3)
    out, rep = transfer_materials(sphere.with_attrs([]), cloud, k=6, normal_cos=0.5)
    assert rep.method == "knn"
    vn = vertex_normals(sphere.positions, sphere.faces)
    values = np.concatenate([cloud.base_color, cloud.roughness], axis=1)
    diag = np.linalg.norm(sphere.positions.max(0) - sphere.positions.min(0))
    for v in range(0, sphere.V, 37):  # obvious per-vertex loop
        d = np.linalg.norm(cloud.positions - sphere.positions[v], axis=1)
        nearest = np.argsort(d)[:6]
        num, den = np.zeros(4), 0.0
        for j in nearest:
            if cloud.normals[j] @ vn[v] >= 0.5:
                w = 1.0 / (d[j] + 1e-6 * diag)
                num += w * values[j]
                den += w
        expect = num / den
        got = np.concatenate([out.attrs["base_color"][v], out.attrs["roughness"][v]])
        np.testing.assert_allclose(got, expect, atol=1e-9)


def test_knn_recovers_smooth_field(sphere):
    cloud = synthetic_cloud(sphere, count=4 * sphere.V, color_noise=0, roughness_noise=0, jitter=0)
    out, rep = transfer_materials(sphere.with_attrs([]), cloud)
    err = np.abs(out.attrs["base_color"] - sphere.attrs["base_color"])
    assert err.mean() < 0.02 and err.max() < 0.1
    assert rep.fallback_fraction == 0.0


def test_normal_test_rejects_the_other_side_of_a_thin_wall(sphere):
    """Points with opposite normals (the far side of a thin wall) must not leak in."""
    n = sphere.V
    vn = vertex_normals(sphere.positions, sphere.faces)
    pos = np.concatenate([sphere.positions + 1e-4 * vn, sphere.positions - 1e-4 * vn])
    normals = np.concatenate([vn, -vn])
    bc = np.concatenate([np.full((n, 3), 0.2), np.full((n, 3), 0.9)])
    rough = np.concatenate([np.full((n, 1), 0.3), np.full((n, 1), 0.8)])
    cloud = _cloud(pos, normals, bc, rough)
    out, rep = transfer_materials(sphere.with_attrs([]), cloud, k=4, normal_cos=0.5)
    np.testing.assert_allclose(out.attrs["base_color"], 0.2)
    assert 0.4 < rep.rejected_fraction < 0.6  # about half the neighbours face away
    mixed, _ = transfer_materials(sphere.with_attrs([]), cloud, k=4, normal_cos=-2.0)
    assert mixed.attrs["base_color"].mean() > 0.4  # without the test both sides mix


def test_all_neighbours_disagree_falls_back(sphere):
    vn = vertex_normals(sphere.positions, sphere.faces)
    cloud = _cloud(sphere.positions + 1e-3, -vn, np.full((sphere.V, 3), 0.5),
                   np.full((sphere.V, 1), 0.5))  # fmt: skip
    # same count and order would transfer by index: force the k-NN path under test
    out, rep = transfer_materials(sphere.with_attrs([]), cloud, k=3, mode="knn")
    assert rep.fallback_fraction == 1.0
    np.testing.assert_allclose(out.attrs["base_color"], 0.5)


def test_bad_input(sphere):
    with pytest.raises(ValueError, match="empty"):
        transfer_materials(sphere, _cloud(np.zeros((0, 3)), None, np.zeros((0, 3)),
                                          np.zeros((0, 1))))  # fmt: skip
    with pytest.raises(ValueError, match="k must be"):
        transfer_materials(sphere, synthetic_cloud(sphere, count=10), k=0)


def test_moved_gaussians_in_vertex_order_transfer_by_index(sphere):
    """An R3DG model trained from our bound Gaussians keeps count and order but moves them."""
    rng = np.random.default_rng(4)
    diag = np.linalg.norm(np.ptp(sphere.positions, axis=0))
    moved = sphere.positions + rng.normal(0, 0.01 * diag, sphere.positions.shape)
    bc, rough = rng.random((sphere.V, 3)), rng.random((sphere.V, 1))
    out, rep = transfer_materials(sphere.with_attrs([]), _cloud(moved, None, bc, rough))
    assert rep.method == "index" and 0.005 < rep.mean_distance < 0.05
    np.testing.assert_allclose(out.attrs["base_color"], bc)
    np.testing.assert_allclose(out.attrs["roughness"], rough)
    # the same points in another order are not a binding: k-NN
    perm = rng.permutation(sphere.V)
    shuffled = _cloud(moved[perm], None, bc[perm], rough[perm])
    assert transfer_materials(sphere.with_attrs([]), shuffled)[1].method == "knn"
    # forced modes
    assert transfer_materials(sphere.with_attrs([]), shuffled, mode="index")[1].method == "index"
    knn = transfer_materials(sphere.with_attrs([]), _cloud(moved, None, bc, rough), mode="knn")
    assert knn[1].method == "knn"
    with pytest.raises(ValueError, match="mode 'index' needs one point per vertex"):
        transfer_materials(
            sphere.with_attrs([]), _cloud(moved[:-1], None, bc[:-1], rough[:-1]), mode="index"
        )
