"""Env-map orientation (R3DG convention, rotation), material scenes and attribute maps."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import binary_dilation

from mitremesh.bench.materials import analytic_materials, bumpy_sphere, z_up_orbit
from mitremesh.relight.scene import (
    Envmap,
    MaterialScene,
    attribute_maps,
    envmap_to_world,
    sky_envmap,
)


def test_r3dg_convention_matrix_and_up_axis():
    m = envmap_to_world("r3dg")
    np.testing.assert_array_equal(m[:3, :3], [[0, 0, 1], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_array_equal(m[:3, 1], [0, 0, 1])  # the map's up (+y) goes to world +z
    for deg in (0.0, 37.0, 90.0, 360.0):
        r = envmap_to_world("r3dg", deg)
        np.testing.assert_allclose(r[:3, 1], [0, 0, 1], atol=1e-12)  # up stays up
        np.testing.assert_allclose(r[:3, :3] @ r[:3, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(envmap_to_world("r3dg", 360.0), m, atol=1e-12)
    # +90 degrees turns counter-clockwise seen from above (+z): x -> y
    r = envmap_to_world("r3dg", 90.0)
    np.testing.assert_allclose(r[:3, :3] @ m[:3, :3].T @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    with pytest.raises(ValueError, match="convention"):
        envmap_to_world("opengl")


def _eval(mi, emitter, d):
    si = mi.SurfaceInteraction3f()
    si.wi = mi.Vector3f(*[-float(x) for x in d])
    return np.asarray(emitter.eval(si)).ravel()


def test_envmap_orientation_in_mitsuba(mi):
    """Top rows of the lat-long image light world +z under the R3DG convention."""
    img = np.zeros((16, 32, 3), np.float32)
    img[:8] = [1.0, 0.0, 0.0]  # upper hemisphere red
    img[8:] = [0.0, 0.0, 1.0]  # lower blue
    img[:8, :16, 1] = 1.0  # first half of the azimuths of the upper half also green
    env = Envmap(data=img, to_world=envmap_to_world("r3dg"))
    e = mi.load_dict(env.emitter_dict())
    assert _eval(mi, e, [0, 0, 1])[0] > 0.9 and _eval(mi, e, [0, 0, 1])[2] < 0.1
    assert _eval(mi, e, [0, 0, -1])[2] > 0.9 and _eval(mi, e, [0, 0, -1])[0] < 0.1
    # rotating the map by theta and the query direction by theta gives the same radiance
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(20, 3))
    dirs[:, 2] = np.abs(dirs[:, 2]) * 0.5 + 0.1  # upper hemisphere, where green varies
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    rot = Envmap(data=img, to_world=envmap_to_world("r3dg", 70.0))
    er = mi.load_dict(rot.emitter_dict())
    a = np.radians(70.0)
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    same = [np.allclose(_eval(mi, e, d), _eval(mi, er, rz @ d), atol=1e-3) for d in dirs]
    assert np.mean(same) > 0.9  # (texels on the green edge may differ by filtering)
    greens = [_eval(mi, e, d)[1] for d in dirs]
    assert 0 < np.mean(np.array(greens) > 0.5) < 1  # the test pattern does vary


def test_sky_and_file_envmaps(mi, tmp_path):
    sky = sky_envmap(64)
    assert sky.shape == (32, 64, 3) and sky.dtype == np.float32 and sky.max() > 10  # sun
    env = Envmap.load("sky")
    env.write(tmp_path / "sky.exr")
    back = Envmap.load(tmp_path / "sky.exr")
    assert back.name == "sky" and back.path is not None
    with pytest.raises(FileNotFoundError):
        Envmap.load(tmp_path / "missing.exr")


@pytest.fixture(scope="module")
def lit_mesh():
    mesh = bumpy_sphere(2)
    for k, v in analytic_materials(mesh.positions).items():
        mesh.set_attr(k, v)
    return mesh


def test_attribute_maps_interpolate_at_the_hit_point(mi, lit_mesh):
    cam = z_up_orbit(1, 40)[0]
    m = lit_mesh.copy()
    m.set_attr("pos", m.positions)
    mask, maps, depth = attribute_maps(m, cam, ("pos", "roughness"))
    assert 0.2 < mask.mean() < 0.9
    uv, z = cam.project(maps["pos"][mask])
    j, i = np.nonzero(mask)
    np.testing.assert_allclose(uv, np.stack([i + 0.5, j + 0.5], axis=1), atol=1e-3)
    np.testing.assert_allclose(z, depth[mask], atol=1e-4)
    assert np.all(maps["roughness"][~mask] == 0)


def test_material_scene_renders_and_updates(mi, lit_mesh):
    cam = z_up_orbit(1, 32)[0]
    scene = MaterialScene(lit_mesh, Envmap.load("sky"))
    img = scene.render(cam, spp=16)
    mask, _, _ = attribute_maps(lit_mesh, cam, ())
    assert img.shape == (32, 32, 3)
    far = ~binary_dilation(mask, iterations=2)  # away from partially covered pixels
    assert far.any() and np.all(img[far] < 1e-6)  # env map hidden
    assert img[mask].mean() > 0.05
    scene.set_materials(base_color=np.zeros((lit_mesh.V, 3)), roughness=np.ones(lit_mesh.V))
    dark = scene.render(cam, spp=16)
    assert dark[mask].mean() < 0.5 * img[mask].mean()  # only the specular part is left
