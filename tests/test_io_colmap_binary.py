"""COLMAP binary models: round trip, equality with the text model, distortion, units."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mitremesh.errors import FormatError, InputError
from mitremesh.geometry import matrix_to_quat, quat_to_matrix
from mitremesh.io.camera import Camera, orbit_cameras
from mitremesh.io.capture import detect_format
from mitremesh.io.colmap import load_colmap, save_colmap
from mitremesh.io.colmap_binary import (
    read_cameras_bin,
    read_images_bin,
    read_points3d_bin,
    write_model_bin,
)
from mitremesh.io.images import write_image, write_mask
from mitremesh.pipeline import load_capture


def _cams():
    cams = orbit_cameras(5, 2.5, 40, 30)
    cams[2] = Camera(44, 46, 20.7, 14.2, 40, 30, cams[2].c2w, name=cams[2].name)  # fx != fy
    return cams


def test_binary_round_trip_reprojects_and_matches_text(tmp_path):
    cams = _cams()
    names = [f"{c.name}.jpg" for c in cams]
    pts = np.random.default_rng(0).uniform(-0.5, 0.5, (50, 3))
    save_colmap(tmp_path / "bin" / "sparse" / "0", cams, names, binary=True, points=pts)
    save_colmap(tmp_path / "txt" / "sparse" / "0", cams, names, points=pts)
    b, t = load_colmap(tmp_path / "bin"), load_colmap(tmp_path / "txt")
    assert b.meta["model"] == "binary" and t.meta["model"] == "text"
    assert b.meta["names"] == t.meta["names"] == names
    np.testing.assert_allclose(b.meta["points"], pts)
    np.testing.assert_allclose(read_points3d_bin(tmp_path / "bin/sparse/0/points3D.bin"), pts)
    raw = {r[4]: r for r in read_images_bin(tmp_path / "bin/sparse/0/images.bin")}
    intr = read_cameras_bin(tmp_path / "bin/sparse/0/cameras.bin")
    for cb, ct, name in zip(b.cameras, t.cameras, names):
        assert (cb.name, cb.fx, cb.fy, cb.cx, cb.cy) == (ct.name, ct.fx, ct.fy, ct.cx, ct.cy)
        np.testing.assert_allclose(cb.c2w, ct.c2w, atol=1e-12)
        assert (cb.near, cb.far) == (ct.near, ct.far)
        # the raw COLMAP math on the file's own records: x = R(q) X + t, u = f x / z + c
        _, q, tr, cid, _ = raw[name]
        model, _, _, prm = intr[cid]
        assert model == "PINHOLE"
        pc = pts @ quat_to_matrix(q).T + tr
        uv = np.stack(
            [prm[0] * pc[:, 0] / pc[:, 2] + prm[2], prm[1] * pc[:, 1] / pc[:, 2] + prm[3]], 1
        )
        assert np.abs(cb.project(pts)[0] - uv).max() < 0.5
        np.testing.assert_allclose(cb.project(pts)[0], uv, atol=1e-6)


def test_binary_capture_with_stem_masks_and_non_square_pixels(tmp_path):
    cams = _cams()
    names = [f"{c.name}.jpg" for c in cams]
    save_colmap(tmp_path / "sparse" / "0", cams, names, binary=True)
    for n in names:
        write_image(tmp_path / "images" / n, np.full((30, 40, 3), 0.5))
    m = np.zeros((30, 40), bool)
    m[10:20, 5:30] = True
    write_mask(tmp_path / "masks" / "view_001.png", m)  # same stem, .png
    write_mask(tmp_path / "masks" / "view_003.jpg.png", m)  # name.ext.png
    assert detect_format(tmp_path) == "colmap"
    cap = load_capture(tmp_path)
    assert [v.mask is not None for v in cap.views] == [False, True, False, True, False]
    np.testing.assert_array_equal(cap.views[1].mask, m)
    assert cap.meta["row_scale"] == {"view_002": pytest.approx(46 / 44)}
    assert cap.views[2].camera.fy == cap.views[2].camera.fx == 44


def test_distorted_camera_is_undistorted_images_and_masks(tmp_path):
    """A blob drawn where OpenCV's distortion puts a 3-D point ends up at its pinhole projection."""
    w, h, f = 64, 48, 50.0
    cam = orbit_cameras(1, 2.5, w, h)[0]
    coeffs = np.array([-0.25, 0.08, 0.004, -0.003])
    cam = Camera(f, f * 1.01, 31.0, 25.0, w, h, cam.c2w, name="a")
    xy = np.array([[0.45, 0.3], [-0.42, -0.3], [0.3, -0.35], [0.0, 0.0]])  # x/z, y/z
    pc = np.c_[xy * 2.5, np.full(len(xy), 2.5)]
    pts = pc @ cam.c2w[:3, :3].T + cam.c2w[:3, 3]
    k = cam.K.copy()
    k[:2, 2] -= 0.5
    w2c = cam.w2c
    uv_d = cv2.projectPoints(pts, cv2.Rodrigues(w2c[:3, :3])[0], w2c[:3, 3], k, coeffs)[0]
    uv_d = uv_d.reshape(-1, 2) + 0.5  # corner origin
    jj, ii = np.mgrid[0:h, 0:w] + 0.5
    img = np.zeros((h, w, 3))
    mask = np.zeros((h, w), bool)
    for u, v in uv_d:
        img += np.exp(-((ii - u) ** 2 + (jj - v) ** 2) / (2 * 1.2**2))[..., None]
        mask |= (ii - u) ** 2 + (jj - v) ** 2 < 2.5**2
    write_image(tmp_path / "images" / "a.png", np.clip(img, 0, 1))
    write_mask(tmp_path / "masks" / "a.png", mask)
    q, t = matrix_to_quat(w2c[:3, :3]), w2c[:3, 3]
    prm = [cam.fx, cam.fy, cam.cx, cam.cy, *coeffs]
    write_model_bin(tmp_path / "sparse", {1: ("OPENCV", w, h, prm)}, [(1, q, t, 1, "a.png")])
    cap = load_capture(tmp_path, square=False)
    assert cap.meta["undistorted"] == ["a"]
    view = cap.views[0]
    uv = view.camera.project(pts)[0]
    assert np.abs(uv - uv_d).max() > 1.5  # the distortion is large enough to matter
    lum = view.image[..., 0]
    for u, v in uv:
        win = (np.abs(ii - u) < 3.5) & (np.abs(jj - v) < 3.5)
        cw = lum * win
        got = np.array([(cw * ii).sum(), (cw * jj).sum()]) / cw.sum()
        assert np.abs(got - [u, v]).max() < 0.5
        mw = view.mask & win
        assert mw.sum() > 5
        assert np.abs(np.array([ii[mw].mean(), jj[mw].mean()]) - [u, v]).max() < 0.75


def test_bad_binary_models(tmp_path):
    cams = _cams()[:2]
    save_colmap(tmp_path / "sparse" / "0", cams, ["a.jpg", "b.jpg"], binary=True)
    d = tmp_path / "sparse" / "0"
    data = (d / "images.bin").read_bytes()
    (d / "images.bin").write_bytes(data[:-4])
    with pytest.raises(FormatError, match=r"images\.bin: truncated at byte"):
        load_colmap(tmp_path)
    (d / "images.bin").write_bytes(data)
    q = np.array([1.0, 0, 0, 0])
    write_model_bin(d, {1: ("OPENCV_FISHEYE", 40, 30, [40, 40, 20, 15, 0.1, 0, 0, 0])}, [
        (1, q, np.array([0, 0, 3.0]), 1, "a.jpg")
    ])  # fmt: skip
    with pytest.raises(InputError, match="camera model OPENCV_FISHEYE is not supported"):
        load_colmap(tmp_path)


def test_scene_units_scale_free(tmp_path):
    """The same capture in units ten times smaller: cameras scale, settings do not."""
    cams = _cams()
    names = [f"{c.name}.jpg" for c in cams]
    pts = np.random.default_rng(1).uniform(-0.5, 0.5, (30, 3))
    caps = []
    for s in (1.0, 10.0):
        root = tmp_path / f"x{s:g}"
        scaled = [c.in_units(s) for c in cams]
        save_colmap(root / "sparse" / "0", scaled, names, binary=True, points=pts * s)
        for n in names:
            write_image(root / "images" / n, np.full((30, 40, 3), 0.5))
        caps.append(load_capture(root))
    a, b = caps
    assert b.meta["scene_scale"] == pytest.approx(10 * a.meta["scene_scale"])
    assert a.meta["scene_scale"] == pytest.approx(2.5, rel=0.05)
    for va, vb in zip(a.views, b.views):
        ca, cb = va.camera, vb.camera
        assert (cb.near, cb.far) == (pytest.approx(10 * ca.near), pytest.approx(10 * ca.far))
        na, nb = ca.c2w.copy(), cb.c2w.copy()
        na[:3, 3] /= a.meta["scene_scale"]
        nb[:3, 3] /= b.meta["scene_scale"]
        np.testing.assert_allclose(na, nb, atol=1e-9)
        assert ca.K.tolist() == cb.K.tolist()
