"""Exported scene XML: Mitsuba's PLY loader exposes our columns; mi.load_file and the
``mitsuba`` command render it like the in-memory scene."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mitremesh.bench.materials import analytic_materials, bumpy_sphere, z_up_orbit
from mitremesh.io.meshes import load_mesh
from mitremesh.relight.export import export_scene
from mitremesh.relight.scene import Envmap, MaterialScene, envmap_to_world, sky_envmap

SPP = 16


@pytest.fixture(scope="module")
def exported(tmp_path_factory, mi):
    mesh = bumpy_sphere(2)
    for k, v in analytic_materials(mesh.positions).items():
        mesh.set_attr(k, v)
    mesh.set_attr("metallic", np.linspace(0, 0.5, mesh.V))
    env = Envmap(data=sky_envmap(64), to_world=envmap_to_world("r3dg", 30.0), scale=1.5)
    cams = z_up_orbit(2, 24)
    xml = export_scene(tmp_path_factory.mktemp("export") / "scene", mesh, env, cams, spp=SPP)
    return mesh, env, cams, xml


def test_files_and_ply_columns(exported):
    mesh, _, _, xml = exported
    folder = xml.parent
    assert sorted(p.name for p in folder.iterdir()) == ["envmap.exr", "mesh.ply", "scene.xml"]
    header = (folder / "mesh.ply").read_bytes().split(b"end_header")[0].decode()
    for col in ("base_color_0", "base_color_2", "roughness_0", "metallic_0"):
        assert f"property float {col}\n" in header
    back = load_mesh(folder / "mesh.ply")  # the project's reader regroups the columns
    np.testing.assert_allclose(back.attrs["base_color"], mesh.attrs["base_color"], atol=1e-6)
    np.testing.assert_allclose(back.attrs["roughness"], mesh.attrs["roughness"], atol=1e-6)


def test_mitsuba_exposes_the_attributes(exported, mi):
    mesh, _, _, xml = exported
    params = mi.traverse(mi.load_file(str(xml)))
    for attr, name, k in (
        ("vertex_base_color", "base_color", 3),
        ("vertex_roughness", "roughness", 1),
        ("vertex_metallic", "metallic", 1),
    ):
        got = np.asarray(params[f"object.{attr}"]).reshape(-1, k)
        np.testing.assert_allclose(got, mesh.attrs[name], atol=1e-6)


def test_load_file_renders_like_the_in_memory_scene(exported, mi):
    mesh, env, cams, xml = exported
    scene = mi.load_file(str(xml))
    ours = MaterialScene(mesh, env)
    for i, cam in enumerate(cams):
        a = np.asarray(mi.render(scene, sensor=i, seed=3))
        b = ours.render(cam, spp=SPP, seed=3)
        assert a[..., :3].mean() > 0.02
        np.testing.assert_allclose(a[..., :3], b, atol=1e-4)


def test_mitsuba_command_line(exported, mi, tmp_path):
    mesh, env, cams, xml = exported
    exe = Path(sys.executable).parent / "mitsuba"
    if not exe.exists():
        exe = shutil.which("mitsuba")
        if exe is None:
            pytest.skip("the mitsuba command is not installed")
    out = tmp_path / "cli.exr"
    r = subprocess.run(
        [str(exe), "-m", "llvm_ad_rgb", "-s", "1", "-o", str(out), str(xml)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    img = np.asarray(mi.Bitmap(str(out)), dtype=np.float32)[..., :3]
    ref = MaterialScene(mesh, env).render(cams[1], spp=SPP, seed=0)
    # the command writes a half-float EXR: compare at float16 precision
    np.testing.assert_allclose(img, ref, atol=2e-3)
    # and the plain form, from a copy of the folder (self-contained: relative file names)
    copy = shutil.copytree(xml.parent, tmp_path / "moved")
    r = subprocess.run([str(exe), "scene.xml"], cwd=copy, capture_output=True, text=True,
                       timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    assert (Path(copy) / "scene.exr").is_file()


def test_export_needs_a_camera(exported, tmp_path):
    mesh, env, _, _ = exported
    with pytest.raises(ValueError, match="camera"):
        export_scene(tmp_path, mesh, env, [])
