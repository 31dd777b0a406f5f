"""Image/mask files: bit depths, alpha masks, EXR, downscale, row resampling."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shared_file

from mitremesh.errors import FormatError, InputError
from mitremesh.io import images
from mitremesh.io.images import (
    downscale_image,
    exr_backend,
    image_size,
    read_image,
    read_mask,
    read_raw,
    resample_rows,
    write_image,
    write_mask,
)


def _rgb(h=6, w=10, seed=0):
    return np.random.default_rng(seed).uniform(0, 1, (h, w, 3)).astype(np.float32)


@pytest.mark.parametrize("bits", [8, 16])
def test_png_round_trip_bit_depths(tmp_path, bits):
    img = _rgb()
    write_image(tmp_path / "a.png", img, bits=bits)
    back, mask = read_image(tmp_path / "a.png")
    assert back.dtype == np.float32 and back.shape == img.shape and mask is None
    np.testing.assert_allclose(back, img, atol=0.5 / (2**bits - 1) + 1e-7)
    assert image_size(tmp_path / "a.png") == (10, 6)


def test_rgba_alpha_becomes_mask_and_grey_becomes_rgb(tmp_path):
    img = _rgb()
    alpha = np.zeros((6, 10), np.float32)
    alpha[2:5, 3:8] = 1.0
    write_image(tmp_path / "a.png", np.dstack([img, alpha]))
    back, mask = read_image(tmp_path / "a.png")
    assert back.shape == (6, 10, 3)
    np.testing.assert_array_equal(mask, alpha > 0.5)
    write_image(tmp_path / "g.png", img[..., 0], bits=16)
    grey, _ = read_image(tmp_path / "g.png")
    np.testing.assert_allclose(grey, np.repeat(img[..., :1], 3, axis=2), atol=1e-4)


def test_jpeg_is_close(tmp_path):
    img = np.full((16, 16, 3), 0.25, np.float32)
    img[..., 0] = 0.75
    write_image(tmp_path / "a.jpg", img)
    back, _ = read_image(tmp_path / "a.jpg")
    np.testing.assert_allclose(back, img, atol=0.02)
    with pytest.raises(InputError, match="8 bits"):
        write_image(tmp_path / "b.jpg", img, bits=16)


def test_mask_files(tmp_path):
    m = np.zeros((5, 7), bool)
    m[1:4, 2:6] = True
    write_mask(tmp_path / "m.png", m)
    np.testing.assert_array_equal(read_mask(tmp_path / "m.png"), m)
    write_image(tmp_path / "rgb.png", np.dstack([m, m, m]).astype(np.float32))
    np.testing.assert_array_equal(read_mask(tmp_path / "rgb.png"), m)


@pytest.mark.skipif(exr_backend() is None, reason="no EXR backend (pip install openexr)")
def test_exr_float_round_trip(tmp_path):
    img = (_rgb() * 7.5 - 1.0).astype(np.float32)  # HDR, negative values kept
    write_image(tmp_path / "a.exr", img)
    back, mask = read_image(tmp_path / "a.exr")
    np.testing.assert_array_equal(back, img)
    rgba = np.dstack([img, np.linspace(0, 1, 60, dtype=np.float32).reshape(6, 10)])
    write_image(tmp_path / "b.exr", rgba)
    back, mask = read_image(tmp_path / "b.exr")
    np.testing.assert_array_equal(back, img)
    np.testing.assert_array_equal(mask, rgba[..., 3] > 0.5)


@pytest.mark.skipif(exr_backend() is None, reason="no EXR backend (pip install openexr)")
def test_shared_half_float_exr():
    env, mask = read_image(shared_file("envmaps/museum.exr"))
    assert env.shape == (256, 512, 3) and env.dtype == np.float32 and mask is None
    assert np.isfinite(env).all() and env.max() > 1.0  # HDR values as stored
    assert image_size(shared_file("envmaps/museum.exr")) == (512, 256)


def test_exr_without_backend_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(images, "_openexr", lambda: None)
    (tmp_path / "a.exr").write_bytes(b"\x76\x2f\x31\x01")
    with pytest.raises(InputError, match=r"a\.exr: EXR needs the 'openexr' package"):
        read_image(tmp_path / "a.exr")
    with pytest.raises(InputError, match="pip install openexr"):
        write_image(tmp_path / "b.exr", _rgb())


def test_downscale_is_an_area_average():
    img = _rgb(8, 12)
    small = downscale_image(img, 2)
    ref = img.reshape(4, 2, 6, 2, 3).mean(axis=(1, 3))
    np.testing.assert_allclose(small, ref, atol=1e-6)
    with pytest.raises(InputError, match=">= 1"):
        downscale_image(img, 0.5)


def test_read_image_downscale_keeps_mask(tmp_path):
    img = np.dstack([_rgb(8, 12), np.ones((8, 12), np.float32)])
    img[:4, :, 3] = 0
    write_image(tmp_path / "a.png", img)
    small, mask = read_image(tmp_path / "a.png", downscale=2)
    assert small.shape == (4, 6, 3) and mask.shape == (4, 6)
    assert not mask[:2].any() and mask[2:].all()


def test_resample_rows_maps_rows_about_the_centre():
    h, w = 40, 3
    ramp = (np.arange(h, dtype=np.float32) + 0.5)[:, None].repeat(w, axis=1)  # value = v
    scale, centre = 0.97, 17.3
    out = resample_rows(ramp, scale, centre)
    want = centre + scale * (np.arange(h) + 0.5 - centre)  # v sampled for output row v'
    np.testing.assert_allclose(out[:, 0], want, atol=1e-4)
    np.testing.assert_allclose(resample_rows(ramp, 1.0, centre), ramp, atol=1e-6)


def test_bad_files(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_image(tmp_path / "none.png")
    (tmp_path / "bad.png").write_bytes(b"not a png at all")
    with pytest.raises(FormatError, match=r"bad\.png: not a readable image"):
        read_image(tmp_path / "bad.png")
    with pytest.raises(FormatError, match=r"bad\.png"):
        image_size(tmp_path / "bad.png")
    with pytest.raises(InputError, match="unsupported image suffix"):
        write_image(tmp_path / "a.gif", _rgb())


@pytest.mark.parametrize("suffix", [".jpg", ".png", ".tif", ".exr"])
def test_photo_cut_short_is_refused(tmp_path, suffix):
    """Issue #30: a photo cut to half its bytes is refused (OpenCV decoded a cut JPEG as
    grey with only a printed warning); the message names the file and says so."""
    from PIL import Image

    rgb = (np.random.default_rng(0).random((48, 48, 3)) * 255).astype(np.uint8)
    path = tmp_path / f"photo{suffix}"
    if suffix == ".tif":  # Pillow writes the directory first, so the cut removes pixels
        Image.fromarray(rgb).save(path)
    else:
        write_image(path, rgb.astype(np.float32) / 255)
    assert read_raw(path).shape[:2] == (48, 48)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(FormatError, match=rf"photo\{suffix}: .*truncated"):
        read_raw(path)
