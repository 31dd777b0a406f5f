"""Capture loading: format detection, image/camera matching, masks, splits, square pixels."""

from __future__ import annotations

import numpy as np
import pytest

from mitremesh.errors import InputError
from mitremesh.io.camera import Camera, look_at, orbit_cameras
from mitremesh.io.cameras import load_nerf, save_nerf
from mitremesh.io.capture import default_split, detect_format, downscale_view, index_capture
from mitremesh.io.colmap import save_colmap
from mitremesh.io.images import write_image, write_mask
from mitremesh.pipeline import load_capture


def _nerf_capture(root, n=10, held_out=None, size=(32, 24)):
    cams = orbit_cameras(n, 2.0, *size)
    rng = np.random.default_rng(0)
    files = []
    for c in cams:
        rgba = np.dstack([rng.uniform(0, 1, (size[1], size[0], 3)), np.zeros(size[::-1])])
        rgba[4:20, 6:30, 3] = 1.0
        write_image(root / "images" / f"{c.name}.png", rgba)
        files.append(f"images/{c.name}.png")
    save_nerf(root / "transforms.json", cams, files, held_out=held_out)
    return cams


def test_nerf_capture_with_alpha_masks_and_held_out(tmp_path):
    cams = _nerf_capture(tmp_path, held_out=[2, 5])
    assert detect_format(tmp_path) == "nerf"
    cap = load_capture(tmp_path)
    assert len(cap.views) == 10 and cap.test_ids == [2, 5]
    assert cap.train_ids == [0, 1, 3, 4, 6, 7, 8, 9]
    v = cap.views[3]
    assert v.name == "view_003" and v.image.shape == (24, 32, 3) and v.image.dtype == np.float32
    assert v.mask.sum() == 16 * 24 and v.mask[4, 6] and not v.mask[3, 6]
    np.testing.assert_allclose(v.camera.c2w, cams[3].c2w, atol=1e-12)
    assert cap.meta["format"] == "nerf" and cap.root == tmp_path


def test_default_split_every_eighth_view(tmp_path):
    _nerf_capture(tmp_path, n=17)
    cap = load_capture(tmp_path / "transforms.json")
    assert cap.test_ids == [0, 8, 16] and len(cap.train_ids) == 14
    assert default_split(1) == ([0], [])


def test_downscale_scales_images_masks_and_cameras(tmp_path):
    cams = _nerf_capture(tmp_path, n=2)
    cap = load_capture(tmp_path, downscale=2)
    v = cap.views[0]
    assert v.image.shape == (12, 16, 3) and v.mask.shape == (12, 16)
    assert (v.camera.width, v.camera.height) == (16, 12)
    assert v.camera.fx == pytest.approx(cams[0].fx / 2) and v.camera.cx == pytest.approx(8)
    with pytest.raises(InputError, match="downscale"):
        load_capture(tmp_path, downscale=0.5)


def test_downscale_view_equals_loading_downscaled(tmp_path):
    """The refinement's coarse phase divides loaded views: the same as ``--downscale``."""
    _nerf_capture(tmp_path, n=2)
    full, half = load_capture(tmp_path), load_capture(tmp_path, downscale=2)
    for f, h in zip(full.views, half.views):
        d = downscale_view(f, 2)
        dc, hc = d.camera, h.camera
        assert (dc.fx, dc.fy, dc.cx, dc.cy, dc.width, dc.height, d.name) == (
            hc.fx,
            hc.fy,
            hc.cx,
            hc.cy,
            hc.width,
            hc.height,
            h.name,
        )
        np.testing.assert_array_equal(dc.c2w, hc.c2w)
        np.testing.assert_allclose(d.image, h.image, atol=1e-6)
        np.testing.assert_allclose(d.alpha, h.alpha, atol=1e-6)
        np.testing.assert_array_equal(d.mask, h.mask)
    assert downscale_view(full.views[0], 1) is full.views[0]
    with pytest.raises(InputError, match="downscale"):
        downscale_view(full.views[0], 0.5)


def test_image_count_and_size_mismatches(tmp_path):
    _nerf_capture(tmp_path, n=4)
    (tmp_path / "images" / "view_002.png").unlink()
    with pytest.raises(InputError, match=r"transforms\.json: 1 of 4 cameras have no image file"):
        load_capture(tmp_path)
    cap = load_capture(tmp_path, skip_missing=True)
    assert [v.name for v in cap.views] == ["view_000", "view_001", "view_003"]
    write_image(tmp_path / "images" / "view_002.png", np.zeros((10, 10, 3)))
    with pytest.raises(
        InputError, match=r"view_002\.png: image is 10x10 but its camera says 32x24"
    ):
        load_capture(tmp_path)


def test_colmap_capture_with_masks(tmp_path):
    cams = orbit_cameras(3, 2.0, 20, 16)
    names = [f"{c.name}.jpg" for c in cams]
    save_colmap(tmp_path / "sparse" / "0", cams, names)
    for n in names:
        write_image(tmp_path / "images" / n, np.full((16, 20, 3), 0.5))
    m = np.zeros((16, 20), bool)
    m[5:9] = True
    write_mask(tmp_path / "masks" / f"{names[1]}.png", m)  # COLMAP style: NAME.png
    assert detect_format(tmp_path) == "colmap"
    cap = load_capture(tmp_path)
    assert [v.name for v in cap.views] == ["view_000", "view_001", "view_002"]
    assert cap.views[0].mask is None
    np.testing.assert_array_equal(cap.views[1].mask, m)
    np.testing.assert_allclose(cap.views[2].image, 0.5, atol=0.01)


def _dtu_capture(root, cams, scale, images, masks=None):
    mats = {}
    for i, cam in enumerate(cams):
        k = cam.K.copy()
        k[:2, 2] -= 0.5  # OpenCV pixel-centre origin
        world = np.eye(4)
        world[:3] = k @ cam.w2c[:3] @ np.linalg.inv(scale)
        mats[f"world_mat_{i}"], mats[f"scale_mat_{i}"] = world, scale
    np.savez(root / "cameras_sphere.npz", **mats)
    for name, img in images.items():
        write_image(root / "image" / name, img, bits=16)
    for name, m in (masks or {}).items():
        write_mask(root / "mask" / name, m)


def _blob(cam: Camera, point, sigma=2.0):
    uv, _ = cam.project(np.asarray(point)[None])
    u, v = uv[0]
    j, i = np.mgrid[0 : cam.height, 0 : cam.width] + 0.5
    g = np.exp(-((i - u) ** 2 + (j - v) ** 2) / (2 * sigma**2))
    return np.repeat(g[..., None], 3, axis=2)


def _centroid(img):
    w = img[..., 0].astype(np.float64)
    j, i = np.mgrid[0 : img.shape[0], 0 : img.shape[1]] + 0.5
    return np.array([(w * i).sum() / w.sum(), (w * j).sum() / w.sum()])


def test_dtu_square_pixels_keep_image_and_camera_consistent(tmp_path):
    """fx != fy by 2 %: the loader resamples rows; the image content must still project
    where the new (square) camera says, which fails by ~1 px without the resampling."""
    scale = np.diag([1.5, 1.5, 1.5, 1.0])
    cams = [
        Camera(200.0, 204.0, 80.3, 61.7, 160, 120, look_at(e, [0, 0, 0]))
        for e in ([0.2, 0.4, 3.0], [2.5, -0.3, 1.5])
    ]
    point = np.array([0.1, 0.35, 0.2])  # normalized space
    imgs = {f"{i:06d}.png": _blob(c, point) for i, c in enumerate(cams)}
    masks = {f"{i:03d}.png": np.ones((120, 160), bool) for i in range(2)}
    _dtu_capture(tmp_path, cams, scale, imgs, masks)
    assert detect_format(tmp_path) == "dtu"
    cap = load_capture(tmp_path)
    assert cap.meta["format"] == "dtu" and len(cap.views) == 2
    np.testing.assert_array_equal(cap.meta["scale_mats"][0], scale)
    for v, raw in zip(cap.views, cams):
        assert v.camera.fx == v.camera.fy == pytest.approx(raw.fx)
        assert cap.meta["row_scale"][v.name] == pytest.approx(raw.fy / raw.fx)
        want = v.camera.project(point[None])[0][0]
        assert np.abs(_centroid(v.image) - want).max() < 0.05
        before = raw.project(point[None])[0][0]
        assert np.abs(before - want).max() > 0.3  # 6x the tolerance: the test can tell
        assert v.mask.all()
    keep = load_capture(tmp_path, square=False)
    assert keep.views[0].camera.fy == pytest.approx(204.0)


def test_dtu_count_mismatch_and_subset_by_number(tmp_path):
    cams = orbit_cameras(5, 2.0, 16, 12)
    imgs = {"000001.png": np.zeros((12, 16, 3)), "000003.png": np.zeros((12, 16, 3))}
    _dtu_capture(tmp_path, cams, np.eye(4), imgs)
    with pytest.raises(InputError, match=r"cameras_sphere\.npz: 5 cameras but 2 images"):
        load_capture(tmp_path)
    cap = load_capture(tmp_path, skip_missing=True)
    assert [v.name for v in cap.views] == ["000001", "000003"]
    np.testing.assert_allclose(cap.views[1].camera.c2w, cams[3].c2w, atol=1e-9)


def test_detect_format_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        detect_format(tmp_path / "missing")
    with pytest.raises(InputError, match="no capture found: expected transforms.json"):
        detect_format(tmp_path)
    (tmp_path / "x.txt").write_text("")
    with pytest.raises(InputError, match="not a capture file"):
        detect_format(tmp_path / "x.txt")


def test_shared_lego_and_dtu(shared_data):
    lego = shared_data / "formats" / "nerf_lego"
    with pytest.raises(InputError, match="97 of 100 cameras have no image file"):
        index_capture(lego)
    cap = load_capture(lego, downscale=4, skip_missing=True)
    assert len(cap.views) == 3 and cap.views[0].image.shape == (200, 200, 3)
    assert all(v.mask is not None and 0.1 < v.mask.mean() < 0.5 for v in cap.views)
    dtu = load_capture(shared_data / "formats" / "dtu_scan65", downscale=8, skip_missing=True)
    assert [v.name for v in dtu.views] == ["000000", "000001"]
    assert dtu.views[0].image.shape == (150, 200, 3) and dtu.views[1].mask.mean() > 0.2
    assert dtu.views[0].camera.fx == dtu.views[0].camera.fy


def test_nerf_clip_range_follows_the_scene_units(tmp_path):
    cams = orbit_cameras(4, 2.0, 16, 12)
    for s in (1.0, 10.0):
        scaled = []
        for c in cams:
            m = c.c2w.copy()
            m[:3, 3] *= s
            scaled.append(c.with_c2w(m))
        save_nerf(tmp_path / f"t{s:g}.json", scaled, [f"{c.name}.png" for c in cams])
    a, b = load_nerf(tmp_path / "t1.json").cameras, load_nerf(tmp_path / "t10.json").cameras
    assert b[0].near == pytest.approx(10 * a[0].near) and b[0].far == pytest.approx(10 * a[0].far)
    assert a[0].near == pytest.approx(2e-3) and a[0].far == pytest.approx(2e3)
