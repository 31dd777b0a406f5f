"""R3DG cloud reading/writing (activations, missing fields) and bound-Gaussian materials."""

from __future__ import annotations

import numpy as np
import pytest

from mitremesh.bench.materials import analytic_materials, bumpy_sphere, synthetic_cloud
from mitremesh.errors import FormatError
from mitremesh.io.ply import write_ply
from mitremesh.relight.r3dg import (
    MaterialCloud,
    load_material_gaussians,
    load_r3dg,
    save_r3dg,
)


def _write(path, **cols):
    write_ply(path, {"vertex": {k: np.asarray(v, dtype=np.float32) for k, v in cols.items()}})


def test_activations_by_hand(tmp_path):
    # logit 0 -> sigmoid 0.5: base colour 0.5*0.77+0.03 = 0.415, roughness 0.5*0.9+0.09 = 0.54
    # logit ln(3) -> sigmoid 0.75: base colour 0.6075, roughness 0.765
    x = np.array([0.0, np.log(3.0)])
    p = tmp_path / "r3dg.ply"
    _write(
        p, x=x, y=x, z=x, nx=[0, 0], ny=[0, 0], nz=[2, -1],
        base_color_0=x, base_color_1=x, base_color_2=x, roughness=x,
    )  # fmt: skip
    c = load_r3dg(p)
    np.testing.assert_allclose(c.base_color[:, 0], [0.415, 0.6075], atol=1e-6)
    np.testing.assert_allclose(c.roughness[:, 0], [0.54, 0.765], atol=1e-6)
    np.testing.assert_array_equal(c.metallic, np.zeros((2, 1)))
    np.testing.assert_allclose(c.normals, [[0, 0, 1], [0, 0, -1]], atol=1e-7)


def test_metallic_is_sigmoid(tmp_path):
    p = tmp_path / "m.ply"
    z = np.zeros(1)
    _write(p, x=z, y=z, z=z, base_color_0=z, base_color_1=z, base_color_2=z,
           roughness=z, metallic=[np.log(4.0)])  # fmt: skip
    c = load_r3dg(p)
    np.testing.assert_allclose(c.metallic, [[0.8]], atol=1e-6)
    assert c.normals is None  # no normals in the file


def test_missing_field_names_it(tmp_path):
    p = tmp_path / "bad.ply"
    z = np.zeros(3)
    _write(p, x=z, y=z, z=z, base_color_0=z, base_color_1=z, base_color_2=z)
    with pytest.raises(FormatError, match=r"bad\.ply.*missing \['roughness'\]"):
        load_r3dg(p)


def test_round_trip_through_r3dg_layout(tmp_path):
    rng = np.random.default_rng(0)
    n = 50
    cloud = MaterialCloud(
        positions=rng.normal(size=(n, 3)),
        normals=np.tile([0.0, 1.0, 0.0], (n, 1)),
        base_color=rng.uniform(0.05, 0.78, (n, 3)),
        roughness=rng.uniform(0.1, 0.98, (n, 1)),
        metallic=rng.uniform(0.1, 0.9, (n, 1)),
    )
    p = tmp_path / "cloud.ply"
    save_r3dg(p, cloud)
    back = load_r3dg(p)
    np.testing.assert_allclose(back.positions, cloud.positions, atol=1e-6)
    np.testing.assert_allclose(back.base_color, cloud.base_color, atol=1e-5)
    np.testing.assert_allclose(back.roughness, cloud.roughness, atol=1e-5)
    np.testing.assert_allclose(back.metallic, cloud.metallic, atol=1e-5)
    # values outside R3DG's representable range are clipped into it
    cloud.base_color[:] = 0.95
    save_r3dg(p, cloud)
    assert load_r3dg(p).base_color.max() <= 0.80 + 1e-6


def test_bound_gaussians_plain_values(tmp_path):
    p = tmp_path / "g.ply"
    n = 4
    z = np.zeros(n)
    # rotation of 90 degrees about z: first axis (the binding's normal) -> +y
    s = np.sqrt(0.5)
    _write(p, x=z, y=z, z=z, nx=z, ny=z, nz=z, rot_0=np.full(n, s), rot_1=z, rot_2=z,
           rot_3=np.full(n, s), base_color_0=z + 0.2, base_color_1=z + 0.4,
           base_color_2=z + 0.6, roughness=z + 0.7)  # fmt: skip
    c = load_material_gaussians(p)
    np.testing.assert_allclose(c.base_color[0], [0.2, 0.4, 0.6], atol=1e-6)
    np.testing.assert_allclose(c.normals, np.tile([0, 1, 0], (n, 1)), atol=1e-6)
    _write(p, x=z, y=z, z=z, base_color_0=z - 2, base_color_1=z, base_color_2=z, roughness=z)
    with pytest.raises(FormatError, match="--materials"):
        load_material_gaussians(p)


def test_synthetic_cloud_statistics():
    mesh = bumpy_sphere(2)
    for k, v in analytic_materials(mesh.positions).items():
        mesh.set_attr(k, v)
    exact = synthetic_cloud(mesh, count=4000, color_noise=0, roughness_noise=0, jitter=0)
    noisy = synthetic_cloud(mesh, count=4000, seed=0)
    assert len(exact) == 4000 and exact.normals.shape == (4000, 3)
    # noise-free values are interpolations of the GT (inside the GT range)
    assert exact.base_color.min() >= 0.1 - 1e-9 and exact.base_color.max() <= 0.8 + 1e-9
    diff = noisy.base_color - exact.base_color
    assert 0.01 < np.abs(diff).mean() < 0.1  # the documented logit noise is there
