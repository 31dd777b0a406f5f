"""Procedural objects, their initial meshes and the rendered scene folders (small sizes)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mitremesh.geometry import bbox_diagonal, euler_characteristic, unique_edges
from mitremesh.metrics import chamfer
from mitremesh.procedural import CD_RANGE, OBJECTS, build_object, shapes
from mitremesh.procedural.meshing import sdf_mesh

GT_FACES = 6000
GENUS = {"band": 0, "bumpy": 0, "cup": 1, "lit": 0}


@pytest.fixture(scope="module")
def objects():
    cache: dict = {}

    def get(name: str, seed: int = 0):
        if (name, seed) not in cache:
            cache[name, seed] = build_object(name, gt_faces=GT_FACES, seed=seed)
        return cache[name, seed]

    return get


def _closed_manifold(faces: np.ndarray) -> bool:
    _, face_edges = unique_edges(faces)
    return bool((np.bincount(face_edges.ravel()) == 2).all())


@pytest.mark.parametrize("name", ["band", "bumpy", "cup", "lit"])
def test_object_meshes(objects, name):
    obj = objects(name)
    gt, init = obj.gt, obj.init
    assert 0.8 * GT_FACES < gt.F < 1.2 * GT_FACES
    for mesh in (gt, init):
        assert _closed_manifold(mesh.faces)
        assert euler_characteristic(mesh.V, mesh.faces) == 2 - 2 * GENUS[name]
        assert mesh.colors.shape == (mesh.V, 3)
        assert mesh.colors.min() >= 0 and mesh.colors.max() <= 1
    # GT vertices lie on the SDF's zero set; the initial mesh does not
    assert np.abs(obj.spec.sdf(gt.positions)).max() < 1e-4
    assert np.abs(obj.spec.sdf(init.positions)).mean() > 1e-3
    frac = obj.init_info["cd_fraction"]
    assert CD_RANGE[0] <= frac <= CD_RANGE[1]
    # an independent estimate (other samples) agrees with the stored one
    cd = chamfer(init, gt, samples=60_000, seed=17)
    assert cd["mean"] / bbox_diagonal(gt.positions) == pytest.approx(frac, rel=0.05)


def test_objects_are_deterministic_and_seeded(objects):
    a = objects("band")
    b = build_object("band", gt_faces=GT_FACES, seed=0)
    assert np.array_equal(a.gt.positions, b.gt.positions)
    assert np.array_equal(a.init.positions, b.init.positions)
    assert np.array_equal(a.init.colors, b.init.colors)
    c = objects("band", seed=1)
    assert np.array_equal(a.gt.positions, c.gt.positions)  # the GT does not depend on it
    assert a.init.V != c.init.V or not np.allclose(a.init.positions, c.init.positions)
    assert CD_RANGE[0] <= c.init_info["cd_fraction"] <= CD_RANGE[1]


def test_band_has_sharp_colour_boundary_and_blurred_init(objects):
    n = shapes.BAND_NORMAL
    t = shapes.BAND_OFFSET + shapes.BAND_HALF_WIDTH
    # two points 2 mm apart across the band's edge, on the surface side of the body
    pts = np.stack([n * (t - 1e-3), n * (t + 1e-3)])
    c = shapes.color_band(pts)
    assert np.abs(c[0] - c[1]).max() > 0.5
    obj = objects("band")

    def max_jump(mesh):
        e, _ = unique_edges(mesh.faces)
        return np.abs(mesh.colors[e[:, 0]] - mesh.colors[e[:, 1]]).max()

    assert max_jump(obj.gt) > 0.5
    assert max_jump(obj.init) < 0.5 * max_jump(obj.gt)


def test_lit_object_has_materials(objects):
    gt = objects("lit").gt
    assert gt.attrs["base_color"].shape == (gt.V, 3)
    assert gt.attrs["roughness"].shape == (gt.V, 1)
    assert gt.attrs["metallic"].shape == (gt.V, 1)
    assert len(np.unique(gt.attrs["roughness"])) >= 2
    assert np.allclose(gt.attrs["base_color"], gt.colors)


def test_sdf_mesh_sphere_and_errors():
    sphere = lambda p: np.linalg.norm(p, axis=1) - 0.5  # noqa: E731
    pos, faces = sdf_mesh(sphere, np.full(3, -0.5), np.full(3, 0.5), 0.05)
    assert np.allclose(np.linalg.norm(pos, axis=1), 0.5, atol=2e-3)
    v0, v1, v2 = (pos[faces[:, i]] for i in range(3))
    assert np.einsum("ij,ij->i", v0, np.cross(v1 - v0, v2 - v0)).min() > 0  # outward
    with pytest.raises(ValueError, match="box border"):
        sdf_mesh(sphere, np.full(3, -0.3), np.full(3, 0.3), 0.05)


def test_unknown_scene_names_known_ones():
    from mitremesh.errors import InputError

    with pytest.raises(InputError, match="band"):
        build_object("nope")
    assert set(OBJECTS) >= {"band", "bumpy", "cup", "lit"}


# -- rendering (Mitsuba) -------------------------------------------------------------------


def test_reference_render_matches_numpy_ray_casting(mi):
    """Coverage and colour of a linearly coloured sphere vs. analytic rays of Camera."""
    from mitremesh.io.camera import Camera, look_at
    from mitremesh.mesh import Mesh
    from mitremesh.scenegen import mitsuba_mesh, reference_render

    r = 0.5
    pos, faces = sdf_mesh(
        lambda p: np.linalg.norm(p, axis=1) - r, -np.full(3, r), np.full(3, r), 0.02
    )
    lin = lambda p: np.clip(0.5 + 0.8 * p * [1, -1, 0.5], 0, 1)  # noqa: E731
    mesh = Mesh(pos, faces, {"color": lin(pos)})
    scene = mi.load_dict({"type": "scene", "mesh": mitsuba_mesh(mesh)})
    c2w = look_at(np.array([0.4, 0.9, 2.0]), np.zeros(3))
    cam = Camera(70, 70, 30, 26, 64, 48, c2w)  # off-centre principal point, non-square image
    images, alpha = reference_render(scene, cam, {"vertex_color": 3}, spp=1)
    o, d = cam.pixel_rays()
    b = (o * d).sum(1)
    disc = b**2 - (o * o).sum(1) + r * r
    hit = disc > 0
    expected = hit.reshape(cam.height, cam.width)
    got = alpha > 0.5
    assert 150 < expected.sum() < expected.size - 100
    # only pixels whose centre ray grazes the (faceted) silhouette may disagree
    edge = np.zeros_like(expected)
    for axis in (0, 1):
        for shift in (1, -1):
            edge |= expected != np.roll(expected, shift, axis)
    assert not (got != expected)[~edge].any()
    assert (got != expected).sum() <= 0.2 * edge.sum()
    t = -b - np.sqrt(np.maximum(disc, 0))
    point = o + t[:, None] * d
    both = (got & expected).ravel()
    err = np.abs(images["vertex_color"].reshape(-1, 3)[both] - lin(point[both]))
    assert np.median(err) < 3e-3 and err.max() < 0.05


@pytest.fixture(scope="module")
def scene_dirs(tmp_path_factory, mi):
    from mitremesh.scenegen import SceneConfig, make_scene

    root = tmp_path_factory.mktemp("scenes")
    out = {}
    for name in ("band", "lit"):
        cfg = SceneConfig(views=9, resolution=40, gt_faces=4000, spp=16, lit_spp=4)
        out[name] = (root / name, make_scene(name, root / name, cfg))
    return out


@pytest.mark.parametrize("name", ["band", "lit"])
def test_scene_folder_loads_as_nerf(scene_dirs, name):
    from mitremesh.io.images import read_raw
    from mitremesh.io.meshes import load_mesh
    from mitremesh.pipeline import load_capture

    path, meta = scene_dirs[name]
    tj = json.loads((path / "transforms.json").read_text())
    assert {"w", "h", "fl_x", "fl_y", "cx", "cy", "camera_angle_x", "frames"} <= set(tj)
    assert tj["held_out"] == [0, 8]
    assert tj["frames"][3]["file_path"] == "images/view_003.png"
    cap = load_capture(path)
    assert len(cap.views) == 9 and cap.test_ids == [0, 8]
    assert cap.train_ids == [1, 2, 3, 4, 5, 6, 7]
    view = cap.views[4]
    assert view.image.shape == (40, 40, 3) and view.mask is not None
    assert 0.1 < view.mask.mean() < 0.9
    raw = read_raw(path / "images" / "view_004.png")  # (H, W, 4) uint8 RGBA
    assert raw.shape == (40, 40, 4)
    empty = raw[..., 3] == 0
    assert empty.any() and (raw[empty][:, :3] == 0).all()  # black background
    if name == "band":  # straight alpha: the loader composites onto black, alpha x colour
        a = raw[..., 3:].astype(np.float32) / 255
        expect = raw[..., :3].astype(np.float32) / 255 * a
        np.testing.assert_allclose(view.image, expect, atol=1e-6)
        np.testing.assert_allclose(view.alpha, a[..., 0], atol=1e-6)
        partial = (a[..., 0] > 0.05) & (a[..., 0] < 0.95)
        assert (raw[partial][:, :3].max(axis=1) > raw[partial][:, 3] + 2).any()
    gt = load_mesh(path / meta["gt_mesh"])
    init = load_mesh(path / meta["init_mesh"])
    assert gt.F == meta["gt_faces"] and init.F == meta["init_faces"]
    stored = json.loads((path / "scene.json").read_text())
    assert stored["cd_init"] == pytest.approx(meta["cd_init"])
    assert CD_RANGE[0] <= stored["cd_init_fraction"] <= CD_RANGE[1]
    assert stored["bbox_diagonal"] == pytest.approx(bbox_diagonal(gt.positions), rel=1e-5)
    # every GT vertex projects into the image, and "up" is up
    uv, z = view.camera.project(gt.positions)
    assert (z > 0).all() and (uv > 0).all() and (uv < 40).all()
    top, bottom = (
        gt.positions[gt.positions[:, 1].argmax()],
        gt.positions[gt.positions[:, 1].argmin()],
    )
    assert view.camera.project(top[None])[0][0, 1] < view.camera.project(bottom[None])[0][0, 1]


def test_lit_scene_has_light_and_materials(scene_dirs):
    from mitremesh.io.images import read_image
    from mitremesh.io.meshes import load_mesh

    path, meta = scene_dirs["lit"]
    assert (path / meta["envmap"]).is_file()
    gt = load_mesh(path / "gt.ply")
    assert {"base_color", "roughness", "metallic"} <= set(gt.attrs)
    albedo, mask = read_image(path / "materials" / "view_002_albedo.png")
    rough, _ = read_image(path / "materials" / "view_002_roughness.png")
    assert mask is not None and mask.mean() > 0.1
    r = rough[mask][:, 0]
    near = np.abs(r[:, None] - np.array([0.15, 0.3, 0.65])[None]).min(axis=1) < 0.02
    assert near.mean() > 0.8  # the GT roughness levels (edge pixels blend them)
    assert 0.6 < np.median(r) < 0.7  # mostly the body's roughness
    img, _ = read_image(path / "images" / "view_002.png")
    assert img[mask].mean() > 0.05  # lit


def test_unlit_images_are_the_vertex_colours(scene_dirs):
    """Interior pixels of an unlit render hold GT colours (unshaded)."""
    from mitremesh.io.meshes import load_mesh
    from mitremesh.pipeline import load_capture

    path, _ = scene_dirs["band"]
    gt = load_mesh(path / "gt.ply")
    cap = load_capture(path)
    img = cap.views[1].image[cap.views[1].mask]
    palette = np.unique(np.round(gt.colors, 2), axis=0)
    # each rendered pixel is near some GT colour (interpolation stays within the palette's hull)
    d = np.linalg.norm(img[:, None, :] - palette[None], axis=2).min(axis=1)
    assert np.median(d) < 0.02


def test_cli_list_and_errors(capsys):
    from mitremesh.cli import main

    assert main(["make-scene", "--list"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in ("band", "bumpy", "cup", "lit"))
    assert main(["make-scene", "nope", "/tmp/never"]) == 2
    assert "unknown scene" in capsys.readouterr().err


def test_unlit_images_match_the_mesh_renderer(scene_dirs):
    """The stored photos equal what MeshRenderer shows of the GT mesh (independent code)."""
    from mitremesh.config import RenderConfig
    from mitremesh.io.meshes import load_mesh
    from mitremesh.metrics import psnr
    from mitremesh.pipeline import load_capture
    from mitremesh.render.renderer import MeshRenderer

    path, _ = scene_dirs["band"]
    cap = load_capture(path)
    gt = load_mesh(path / "gt.ply")
    r = MeshRenderer([v.camera for v in cap.views[:3]], RenderConfig(spp=16))
    r.set_mesh(gt.positions, gt.faces, gt.colors)
    for i in range(3):
        out = r.render(i, channels=("rgb", "alpha"))
        assert psnr(out["rgb"], cap.views[i].image) > 30
        assert psnr(out["rgb"], cap.views[i].image, cap.views[i].mask) > 30


def test_cli_make_scene_with_background(tmp_path, capsys):
    from mitremesh.cli import main
    from mitremesh.io.images import read_raw

    argv = ["make-scene", "band", str(tmp_path), "--views", "2", "--res", "24"]
    argv += ["--gt-faces", "2000", "--spp", "4", "--background", "0.2", "0.4", "0.6"]
    assert main(argv) == 0
    assert "% of the diagonal" in capsys.readouterr().out
    raw = read_raw(tmp_path / "images" / "view_001.png")  # an RGB photo on the background
    assert raw.shape == (24, 24, 3) and tuple(raw[0, 0]) == (51, 102, 153)
    meta = json.loads((tmp_path / "scene.json").read_text())
    assert meta["background"] == [0.2, 0.4, 0.6] and meta["held_out"] == [0]
    mask = read_raw(tmp_path / "masks" / "view_001.png")
    assert mask[0, 0] == 0 and mask.max() == 255


def test_cli_make_scene_noise_background_loads_with_masks(tmp_path):
    from mitremesh.cli import main
    from mitremesh.pipeline import load_capture

    argv = ["make-scene", "band", str(tmp_path), "--views", "2", "--res", "32"]
    assert main(argv + ["--gt-faces", "2000", "--spp", "4", "--background", "noise"]) == 0
    cap = load_capture(tmp_path)
    v0, v1 = cap.views
    assert v0.alpha is None and v0.mask is not None and 0.05 < v0.mask.mean() < 0.9
    outside = ~v0.mask
    assert v0.image[outside].std(axis=0).min() > 0.05  # textured, not constant
    assert np.abs(v0.image[outside].mean(0) - v1.image[~v1.mask].mean(0)).max() > 0.01
    assert json.loads((tmp_path / "scene.json").read_text())["background"] == "noise"
    assert main(argv + ["--background", "purple"]) == 2


def test_reference_render_chunking_is_invisible(mi, monkeypatch):
    from mitremesh import scenegen
    from mitremesh.io.camera import orbit_cameras
    from mitremesh.mesh import Mesh

    pos, faces = sdf_mesh(lambda p: np.linalg.norm(p, axis=1) - 0.5, -np.ones(3), np.ones(3), 0.1)
    mesh = Mesh(pos, faces, {"color": 0.5 + 0.5 * pos})
    scene = mi.load_dict({"type": "scene", "mesh": scenegen.mitsuba_mesh(mesh)})
    cam = orbit_cameras(1, 2.5, 20, 16)[0]
    full = scenegen.reference_render(scene, cam, {"vertex_color": 3}, spp=4)
    monkeypatch.setattr(scenegen, "_MAX_RAYS", 20 * 4 * 3)  # 3 rows per pass
    parts = scenegen.reference_render(scene, cam, {"vertex_color": 3}, spp=4)
    assert np.array_equal(full[1], parts[1]) and full[1].sum() > 10
    assert np.allclose(full[0]["vertex_color"], parts[0]["vertex_color"], atol=1e-6)


def test_envmap_fallback_and_errors(mi, monkeypatch, tmp_path):
    from mitremesh import scenegen

    monkeypatch.setattr(scenegen, "SHARED_ENVMAP", tmp_path / "absent.exr")
    env, source = scenegen.load_envmap(None)
    assert "generated sky" in source and env.shape == (256, 512, 3)
    assert np.isfinite(env).all() and env.min() >= 0
    # brighter above the horizon than below, and a sun far brighter than the sky
    assert env[:128].mean() > env[128:].mean() and env.max() > 10 * np.median(env)
    with pytest.raises(FileNotFoundError):
        scenegen.load_envmap(tmp_path / "missing.exr")
