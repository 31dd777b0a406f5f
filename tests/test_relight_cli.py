"""``mitremesh relight`` end to end on tiny inputs, and its one-line input errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mitremesh.bench.materials import analytic_materials, bumpy_sphere, synthetic_cloud
from mitremesh.cli import main
from mitremesh.io.meshes import load_mesh, save_mesh
from mitremesh.relight.r3dg import save_r3dg


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("relight_cli")
    mesh = bumpy_sphere(2)
    for k, v in analytic_materials(mesh.positions).items():
        mesh.set_attr(k, v)
    save_r3dg(d / "r3dg.ply", synthetic_cloud(mesh, count=2 * mesh.V))
    save_mesh(d / "mesh.ply", mesh.with_attrs([]))
    return d, mesh


def test_relight_with_r3dg_cloud(inputs, mi, capsys):
    from mitremesh.procedural.sky import sky_envmap

    d, gt = inputs
    out = d / "out"
    mi.Bitmap(np.ascontiguousarray(0.5 * sky_envmap(32), dtype=np.float32)).write(
        str(d / "dim.exr")
    )
    code = main(["relight", "--mesh", str(d / "mesh.ply"), "--materials", str(d / "r3dg.ply"),
                 "--envmap", "sky", "--envmap", str(d / "dim.exr"), "--out", str(out),
                 "--views", "2", "--res", "24", "--spp", "4", "--rotation", "45"])  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    assert "not fitted (fit_iterations: 0)" in printed and "--capture DIR" in printed
    assert "up axis y (default without --capture); env-map orientation mitsuba" in printed
    summary = json.loads((out / "relight.json").read_text())
    assert summary["transfer"]["method"] == "knn" and summary["views"] == 2
    assert summary["fit_iterations"] == 0 and summary["up"] == "y"
    # every --envmap is in the exported scene: the first by default, the others by -D
    folder = out / "scene"
    assert {"envmap.exr", "envmap_dim.exr"} <= {p.name for p in folder.iterdir()}
    text = (folder / "scene.xml").read_text()
    assert "mitsuba -D envmap=envmap_dim.exr" in text
    sky = np.asarray(mi.render(mi.load_file(str(folder / "scene.xml"), spp=4), seed=1))
    dim = mi.load_file(str(folder / "scene.xml"), spp=4, envmap="envmap_dim.exr")
    ratio = np.asarray(mi.render(dim, seed=1)).sum() / sky.sum()
    assert ratio == pytest.approx(0.5, rel=0.05)  # same light at half the radiance
    m = load_mesh(out / "materials.ply")
    assert m.attrs["base_color"].shape == (gt.V, 3) and m.attrs["roughness"].shape == (gt.V, 1)
    assert np.abs(m.attrs["base_color"] - gt.attrs["base_color"]).mean() < 0.1
    assert sorted(p.name for p in (out / "relit" / "sky").iterdir()) == [
        "view_000.exr", "view_000.png", "view_001.exr", "view_001.png"
    ]  # fmt: skip
    assert sky.shape == (24, 24, 3) and sky.mean() > 0.01
    assert "render the exported scene with: mitsuba" in printed


def test_up_axis_comes_from_the_capture_cameras():
    from mitremesh.bench.materials import z_up_orbit
    from mitremesh.cli.relight import capture_up_axis
    from mitremesh.errors import InputError
    from mitremesh.io.camera import orbit_cameras

    assert capture_up_axis(orbit_cameras(6, 3.0, 16, 16)) == "y"
    assert capture_up_axis(z_up_orbit(6, 16)) == "z"
    flipped = [c.with_c2w(c.c2w @ np.diag([-1.0, -1, 1, 1])) for c in orbit_cameras(4, 3.0, 8, 8)]
    with pytest.raises(InputError, match="upright about -y"):
        capture_up_axis(flipped)


def test_missing_material_source_is_a_one_line_error(inputs, capsys):
    d, _ = inputs
    code = main(["relight", "--mesh", str(d / "mesh.ply"), "--envmap", "sky",
                 "--out", str(d / "o2")])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert "--materials" in err and len(err.splitlines()) == 1


def test_bad_cloud_names_the_missing_field(inputs, capsys):
    d, _ = inputs
    save_mesh(d / "not_a_cloud.ply", bumpy_sphere(1))
    code = main(["relight", "--mesh", str(d / "mesh.ply"), "--materials",
                 str(d / "not_a_cloud.ply"), "--envmap", "sky", "--out", str(d / "o3")])  # fmt: skip
    assert code == 2
    assert "base_color_0" in capsys.readouterr().err


def test_missing_envmap_file(inputs, capsys):
    d, _ = inputs
    code = main(["relight", "--mesh", str(d / "mesh.ply"), "--materials", str(d / "r3dg.ply"),
                 "--envmap", str(d / "nope.exr"), "--out", str(d / "o4")])  # fmt: skip
    assert code == 2
    assert "nope.exr" in capsys.readouterr().err


@pytest.mark.slow
def test_relight_estimates_from_a_generated_capture(tmp_path, mi):
    """No cloud: materials estimated from the photos of ``make-scene lit`` (tiny)."""
    assert main(["make-scene", "lit", str(tmp_path / "lit"), "--views", "4", "--res", "24",
                 "--lit-spp", "4", "--gt-faces", "3000"]) == 0  # fmt: skip
    out = tmp_path / "out"
    code = main(["relight", "--mesh", str(tmp_path / "lit" / "gt.ply"), "--capture",
                 str(tmp_path / "lit"), "--estimate-iterations", "3", "--envmap", "sky",
                 "--out", str(out), "--spp", "4", "--no-export"])  # fmt: skip
    assert code == 0
    summary = json.loads((out / "relight.json").read_text())
    assert summary["material_source"] == "estimated from photos"
    assert summary["fit_iterations"] == 3 and summary["views"] >= 1
    assert not (out / "scene").exists()


def test_relight_from_bound_gaussians_uses_the_binding(inputs, mi):
    """Gaussians bound one per vertex (DESIGN §9) carry materials back one-to-one."""
    from mitremesh.gaussians.binding import bind_gaussians
    from mitremesh.io.gaussian_ply import save_gaussians

    d, gt = inputs
    save_gaussians(d / "bound.ply", bind_gaussians(gt))
    out = d / "out_g"
    code = main(["relight", "--mesh", str(d / "mesh.ply"), "--gaussians", str(d / "bound.ply"),
                 "--envmap", "sky", "--out", str(out), "--views", "1", "--res", "16",
                 "--spp", "2", "--no-export"])  # fmt: skip
    assert code == 0
    assert json.loads((out / "relight.json").read_text())["transfer"]["method"] == "binding"
    m = load_mesh(out / "materials.ply")
    np.testing.assert_allclose(m.attrs["base_color"], gt.attrs["base_color"], atol=1e-6)
    np.testing.assert_allclose(m.attrs["roughness"], gt.attrs["roughness"], atol=1e-6)


def test_relight_r3dg_trained_from_our_gaussians_transfers_by_index(inputs, mi):
    """Same count and order as the bound Gaussians, positions moved: one-to-one by index."""
    from mitremesh.relight import load_materials
    from mitremesh.relight.r3dg import MaterialCloud

    d, gt = inputs
    rng = np.random.default_rng(0)
    moved = gt.positions + rng.normal(0, 0.01, gt.positions.shape)
    mats = {k: gt.attrs[k] for k in ("base_color", "roughness")}
    cloud = MaterialCloud(
        moved, None, mats["base_color"], mats["roughness"], np.zeros((gt.V, 1)), "x"
    )
    save_r3dg(d / "trained.ply", cloud)
    out = d / "out_idx"
    code = main(["relight", "--mesh", str(d / "mesh.ply"), "--materials", str(d / "trained.ply"),
                 "--envmap", "sky", "--out", str(out), "--views", "1", "--res", "16",
                 "--spp", "2", "--no-export"])  # fmt: skip
    assert code == 0
    assert json.loads((out / "relight.json").read_text())["transfer"]["method"] == "index"
    stored = load_materials(d / "trained.ply", "r3dg")
    m = load_mesh(out / "materials.ply")
    np.testing.assert_allclose(m.attrs["base_color"], stored.base_color, atol=1e-5)
