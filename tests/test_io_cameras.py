"""Camera loaders (NeRF, COLMAP text, DTU/NeuS) against raw matrices and Mitsuba renders.

The Mitsuba check renders a sphere of ~1.5 px radius at a 3D point through
``render.sensors.sensor_dict`` (crop window around the point, depth integrator, 64 spp
stratified) and compares the coverage-weighted centroid of its pixels with the projection
of the point computed from the file's raw matrices: the agreement must be < 0.5 px.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import shared_file

from mitremesh.errors import FormatError, InputError
from mitremesh.geometry import quat_to_matrix as quat_to_rot
from mitremesh.io.camera import Camera, look_at, orbit_cameras
from mitremesh.io.cameras import (
    load_dtu,
    load_nerf,
    save_nerf,
)
from mitremesh.io.capture import square_pixels
from mitremesh.io.colmap import load_colmap, save_colmap


def sphere_centroid(mi, cam: Camera, point: np.ndarray, radius_px=1.5, crop=16, spp=64):
    """Centroid (corner-origin pixels) of a tiny sphere at ``point`` rendered by Mitsuba."""
    from mitremesh.render.sensors import sensor_dict

    uv, z = cam.project(point[None])
    ox, oy = int(np.floor(uv[0, 0])) - crop // 2, int(np.floor(uv[0, 1])) - crop // 2
    film = {"crop_offset_x": ox, "crop_offset_y": oy, "crop_width": crop, "crop_height": crop}
    scene = mi.load_dict(
        {
            "type": "scene",
            "integrator": {"type": "depth"},
            "sensor": sensor_dict(cam, spp=spp, film=film, sampler="stratified"),
            "ball": {
                "type": "sphere",
                "center": point.tolist(),
                "radius": radius_px * z[0] / cam.fx,
            },
        }
    )
    cover = np.array(mi.render(scene, spp=spp))[..., 0]  # coverage x depth
    assert cover.sum() > 0, "the sphere is not in the crop window"
    jj, ii = np.mgrid[0:crop, 0:crop]
    return np.array(
        [
            (cover * (ii + 0.5)).sum() / cover.sum() + ox,
            (cover * (jj + 0.5)).sum() / cover.sum() + oy,
        ]
    )


def gl_project(m_gl: np.ndarray, fx, fy, cx, cy, pts) -> np.ndarray:
    """Project with a raw NeRF OpenGL camera-to-world (x right, y up, looking down -z)."""
    w2c = np.linalg.inv(m_gl)  # the stored rotations are float32, not exactly orthonormal
    pc = pts @ w2c[:3, :3].T + w2c[:3, 3]
    return np.stack([cx + fx * pc[:, 0] / -pc[:, 2], cy - fy * pc[:, 1] / -pc[:, 2]], axis=1)


# -- NeRF -------------------------------------------------------------------------------
def test_nerf_lego_matches_raw_matrices_and_mitsuba(mi):
    path = shared_file("formats/nerf_lego/transforms_train.json")
    data = json.loads(path.read_text())
    cs = load_nerf(path)
    assert len(cs.cameras) == 100 and cs.test_ids is None
    assert cs.image_paths[0].name == "r_0.png" and cs.image_paths[0].is_file()
    f = 400 / math.tan(0.5 * data["camera_angle_x"])
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 1, (3, 3))
    worst = 0.0
    for k in (0, 1, 57):
        cam = cs.cameras[k]
        assert (cam.width, cam.height, cam.cx, cam.cy) == (800, 800, 400.0, 400.0)
        raw = gl_project(np.array(data["frames"][k]["transform_matrix"]), f, f, 400, 400, pts)
        np.testing.assert_allclose(cam.project(pts)[0], raw, atol=1e-6)
        for p, r in zip(pts, raw):
            worst = max(worst, float(np.abs(sphere_centroid(mi, cam, p) - r).max()))
    print(f"lego: max |Mitsuba - raw| = {worst:.4f} px")
    assert worst < 0.5


def test_nerf_round_trip_and_variants(tmp_path):
    cams = orbit_cameras(5, 3.0, 64, 48)
    cams[2] = Camera(70.0, 71.5, 30.2, 25.9, 64, 48, cams[2].c2w, name="view_002")
    files = [f"images/{c.name}.png" for c in cams]
    save_nerf(tmp_path / "transforms.json", cams, files, held_out=[1, 3], extra={"seed": 7})
    cs = load_nerf(tmp_path)
    assert cs.test_ids == [1, 3] and cs.meta["seed"] == 7
    for a, b in zip(cams, cs.cameras):
        for k in ("fx", "fy", "cx", "cy", "width", "height"):
            assert getattr(a, k) == pytest.approx(getattr(b, k), rel=1e-12)
        np.testing.assert_allclose(a.c2w, b.c2w, atol=1e-12)
    assert [p.name for p in cs.image_paths] == [f"view_00{i}.png" for i in range(5)]


def test_nerf_camera_angle_and_fl_conventions(tmp_path):
    m = np.eye(4).tolist()
    doc = {
        "w": 100,
        "h": 50,
        "camera_angle_x": 2 * math.atan(0.5),  # fx = 100
        "frames": [
            {"file_path": "a", "transform_matrix": m},
            {
                "file_path": "b.jpg",
                "transform_matrix": m,
                "fl_x": 80,
                "fl_y": 82,
                "cx": 40.5,
                "cy": 20,
            },
        ],
    }
    (tmp_path / "transforms.json").write_text(json.dumps(doc))
    a, b = load_nerf(tmp_path).cameras
    assert (a.fx, a.fy, a.cx, a.cy) == pytest.approx((100, 100, 50, 25))
    assert (b.fx, b.fy, b.cx, b.cy) == pytest.approx((80, 82, 40.5, 20))
    # OpenGL identity: camera looks down world -z with +y up -> OpenCV y and z flipped.
    np.testing.assert_allclose(a.c2w, np.diag([1.0, -1, -1, 1]))
    np.testing.assert_allclose(a.project(np.array([[0.1, 0.2, -1.0]]))[0], [[60, 5]])


def test_nerf_train_test_files_and_errors(tmp_path):
    cams = orbit_cameras(3, 2.0, 32, 32)
    save_nerf(tmp_path / "transforms_train.json", cams[:2], ["a.png", "b.png"])
    save_nerf(tmp_path / "transforms_test.json", cams[2:], ["c.png"])
    cs = load_nerf(tmp_path)
    assert len(cs.cameras) == 3 and cs.test_ids == [2]
    (tmp_path / "transforms.json").write_text('{"frames": [ {"file_path": "x",, } ]}')
    with pytest.raises(FormatError, match=r"transforms\.json: malformed JSON at line 1 column"):
        load_nerf(tmp_path)
    (tmp_path / "transforms.json").write_text('{"w": 4, "h": 4, "frames": [{"file_path": "x"}]}')
    with pytest.raises(FormatError, match=r"frames\[0\]: needs 'file_path' and 'transform_matrix'"):
        load_nerf(tmp_path)
    doc = {
        "w": 4,
        "h": 4,
        "fl_x": 3,
        "k1": 0.1,
        "frames": [{"file_path": "x", "transform_matrix": np.eye(4).tolist()}],
    }
    (tmp_path / "transforms.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="distortion k1"):
        load_nerf(tmp_path)
    doc.pop("k1")
    doc["frames"][0]["transform_matrix"] = (2 * np.eye(4)).tolist()
    (tmp_path / "transforms.json").write_text(json.dumps(doc))
    with pytest.raises(FormatError, match="not a proper rotation"):
        load_nerf(tmp_path)
    with pytest.raises(FileNotFoundError):
        load_nerf(tmp_path / "nothing")


# -- COLMAP -----------------------------------------------------------------------------
def test_colmap_round_trip_and_projection(tmp_path):
    cams = orbit_cameras(4, 2.5, 80, 60)
    cams[1] = Camera(90, 93, 41.7, 28.2, 80, 60, cams[1].c2w, name="view_001")
    names = [f"{c.name}.jpg" for c in cams]
    save_colmap(tmp_path / "sparse" / "0", cams, names)
    cs = load_colmap(tmp_path)
    assert [p.name for p in cs.image_paths] == names
    assert cs.image_paths[0].parent == (tmp_path / "images").resolve()
    text = (tmp_path / "sparse/0/images.txt").read_text().splitlines()
    pts = np.random.default_rng(1).uniform(-0.5, 0.5, (5, 3))
    for k, (a, b) in enumerate(zip(cams, cs.cameras)):
        np.testing.assert_allclose(a.c2w, b.c2w, atol=1e-12)
        assert (a.fx, a.fy, a.cx, a.cy) == (b.fx, b.fy, b.cx, b.cy)
        # raw COLMAP math: x_cam = R(q) X + t, u = fx x/z + cx (corner origin)
        tok = text[1 + 2 * k].split()
        r, t = quat_to_rot(np.array(tok[1:5], float)), np.array(tok[5:8], float)
        pc = pts @ r.T + t
        raw = np.stack([b.fx * pc[:, 0] / pc[:, 2] + b.cx, b.fy * pc[:, 1] / pc[:, 2] + b.cy], 1)
        np.testing.assert_allclose(b.project(pts)[0], raw, atol=1e-9)


def test_colmap_models_and_distortion(tmp_path):
    d = tmp_path
    (d / "cameras.txt").write_text(
        "# comment\n1 SIMPLE_PINHOLE 40 30 50 20 15\n2 SIMPLE_RADIAL 40 30 55 21 14 0\n"
        "3 OPENCV 40 30 50 52 20 15 0 0 0 0\n"
    )
    q = "1 0 0 0 0 0 1"
    (d / "images.txt").write_text(
        f"# c\n2 {q} 2 b.png\n\n1 {q} 1 a.png\n1.0 2.0 -1\n3 {q} 3 c.png\n"
    )
    cs = load_colmap(d)
    a, b, c = cs.cameras
    assert [x.name for x in cs.cameras] == ["a", "b", "c"]
    assert (a.fx, a.fy, a.cx, a.cy) == (50, 50, 20, 15)
    assert (b.fx, b.cx, c.fy) == (55, 21, 52)
    (d / "cameras.txt").write_text("1 SIMPLE_RADIAL 40 30 50 20 15 0.01\n")
    (d / "images.txt").write_text(f"1 {q} 1 a.png\n\n")
    cs = load_colmap(d)  # distortion is handed to the capture loader, which undistorts
    np.testing.assert_array_equal(cs.meta["distortion"]["a"], [0.01, 0, 0, 0])
    (d / "cameras.txt").write_text("1 FISHEYE 40 30 50 20 15\n")
    with pytest.raises(FormatError, match="MODEL one of"):
        load_colmap(d)
    (d / "cameras.txt").write_text("1 PINHOLE 40 30 50 50 20\n")
    with pytest.raises(FormatError, match="PINHOLE needs 4 parameters"):
        load_colmap(d)


# -- DTU / NeuS -------------------------------------------------------------------------
def _dtu_raw(data, i, pts):
    p = data[f"world_mat_{i}"] @ data[f"scale_mat_{i}"]
    h = np.c_[pts, np.ones(len(pts))] @ p[:3].T
    return h[:, :2] / h[:, 2:] + 0.5  # OpenCV pixel-centre origin -> corner origin


def _unit_ball(n, seed):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True) * rng.uniform(0.1, 1.0, (n, 1))


def test_dtu_matches_raw_matrices():
    path = shared_file("formats/dtu_scan65/cameras_sphere.npz")
    data = np.load(path)
    cs = load_dtu(path, 1600, 1200)
    assert len(cs.cameras) == 49 and cs.meta["skew_px"] < 1e-2
    np.testing.assert_array_equal(cs.meta["scale_mats"][3], data["scale_mat_3"])
    pts = _unit_ball(50, 0)
    worst = max(
        np.abs(cam.project(pts)[0] - _dtu_raw(data, i, pts)).max()
        for i, cam in zip(cs.meta["indices"], cs.cameras)
    )
    assert worst < 1e-3, worst


def test_dtu_through_mitsuba_after_square_pixels(mi):
    """fx != fy by 0.3 % in DTU: Mitsuba's square pixels would be off by ~1.8 px near the
    object, so the capture loader resamples rows (fy -> fx); check that path end to end."""
    path = shared_file("formats/dtu_scan65/cameras_sphere.npz")
    data = np.load(path)
    cs = load_dtu(path, 1600, 1200, indices=[0, 20])
    pts = _unit_ball(3, 1)
    worst = 0.0
    for i, cam in zip([0, 20], cs.cameras):
        assert abs(cam.fx / cam.fy - 1) > 1e-3  # the reason for resampling
        sq, _, _, s = square_pixels(cam, np.zeros((cam.height, cam.width), np.float32), None)
        assert sq.fx == sq.fy == cam.fx and s == pytest.approx(cam.fy / cam.fx)
        raw = _dtu_raw(data, i, pts)
        moved = np.stack([raw[:, 0], cam.cy + (raw[:, 1] - cam.cy) / s], axis=1)  # row map
        np.testing.assert_allclose(sq.project(pts)[0], moved, atol=1e-3)
        for p, r in zip(pts, moved):
            worst = max(worst, float(np.abs(sphere_centroid(mi, sq, p) - r).max()))
    print(f"dtu: max |Mitsuba - raw (resampled rows)| = {worst:.4f} px")
    assert worst < 0.5


def test_dtu_synthetic_decomposition(tmp_path):
    cam = Camera(500.0, 510.0, 160.3, 118.9, 320, 240, look_at([0.3, -2, 2.5], [0, 0, 0]))
    k = cam.K.copy()
    k[:2, 2] -= 0.5  # to OpenCV pixel-centre origin
    scale = np.diag([2.0, 2.0, 2.0, 1.0])
    scale[:3, 3] = [0.1, -0.2, 0.3]
    world = np.eye(4)
    world[:3] = k @ cam.w2c[:3] @ np.linalg.inv(scale)  # world_mat maps world (mm) points
    np.savez(tmp_path / "cameras.npz", world_mat_0=world, scale_mat_0=scale)
    (got,) = load_dtu(tmp_path / "cameras.npz", 320, 240).cameras
    assert (got.fx, got.fy, got.cx, got.cy) == pytest.approx((500, 510, 160.3, 118.9))
    np.testing.assert_allclose(got.c2w, cam.c2w, atol=1e-9)
    np.savez(tmp_path / "bad.npz", foo=np.eye(4))
    with pytest.raises(FormatError, match="world_mat"):
        load_dtu(tmp_path / "bad.npz", 320, 240)


def test_look_at_is_upright():
    """A point above the target projects above the image centre (no 180° roll)."""
    cam = Camera(100.0, 100.0, 50.0, 50.0, 100, 100, look_at([0, 0, 5], [0, 0, 0], [0, 1, 0]))
    uv, z = cam.project(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]))
    assert uv[0, 1] < 50 and z[0] > 0  # above -> smaller row index
    assert uv[1, 0] > 50  # +x (right, seen from +z) -> larger column index
