"""Colour management: per-format colour space of captures, sRGB curves, sRGB PNG outputs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mitremesh.errors import InputError
from mitremesh.io.camera import orbit_cameras
from mitremesh.io.cameras import save_nerf
from mitremesh.io.colmap import save_colmap
from mitremesh.io.images import linear_to_srgb, read_raw, srgb_to_linear, write_image
from mitremesh.pipeline import load_capture


def _capture(root, suffix=".png", value=0.2):
    cams = orbit_cameras(2, 2.0, 16, 12)
    names = [f"{c.name}{suffix}" for c in cams]
    for n in names:
        write_image(root / "images" / n, np.full((12, 16, 3), value, np.float32))
    return cams, names


def test_srgb_curves_are_inverse_and_standard():
    x = np.linspace(0, 1, 101)
    np.testing.assert_allclose(srgb_to_linear(linear_to_srgb(x)), x, atol=1e-12)
    assert linear_to_srgb(0.18) == pytest.approx(0.4613, abs=1e-4)  # mid grey
    assert srgb_to_linear(0.5) == pytest.approx(0.2140, abs=1e-4)


def test_png_photos_are_srgb_kept_as_stored(tmp_path):
    cams, names = _capture(tmp_path)
    save_nerf(tmp_path / "transforms.json", cams, [f"images/{n}" for n in names])
    cap = load_capture(tmp_path)
    assert cap.meta["color_space"] == "srgb"
    np.testing.assert_allclose(cap.views[0].image, 51 / 255)  # as stored


def test_declared_linear_capture_is_kept_linear(tmp_path):
    cams, names = _capture(tmp_path)
    save_nerf(tmp_path / "transforms.json", cams, [f"images/{n}" for n in names])
    (tmp_path / "scene.json").write_text(json.dumps({"color_space": "linear"}))
    assert load_capture(tmp_path).meta["color_space"] == "linear"
    (tmp_path / "scene.json").write_text(json.dumps({"color_space": "aces"}))
    with pytest.raises(InputError, match="color_space must be 'srgb' or 'linear'"):
        load_capture(tmp_path)


def test_exr_photos_are_srgb_encoded_on_load(tmp_path):
    cams, names = _capture(tmp_path, ".exr", 0.2)
    save_colmap(tmp_path / "sparse" / "0", cams, names, binary=True)
    cap = load_capture(tmp_path)
    assert cap.meta["color_space"] == "srgb"
    np.testing.assert_allclose(cap.views[0].image, linear_to_srgb(0.2), atol=1e-6)


def test_inspect_prints_scale_and_colour(tmp_path, capsys):
    from mitremesh.cli import main

    cams, names = _capture(tmp_path)
    save_colmap(tmp_path / "sparse" / "0", cams, names, binary=True)
    assert main(["inspect", "--capture", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "format       colmap" in out and "scale        2 scene units" in out
    assert "colour       srgb" in out


def test_relit_pngs_are_srgb_encoded(tmp_path, mi):
    from mitremesh.relight.pipeline import save_relit

    cam = orbit_cameras(1, 2.0, 8, 6)[0]
    img = np.full((6, 8, 3), 0.2, np.float32)
    (png,) = save_relit(tmp_path, {"sky": [img]}, [cam])
    assert (read_raw(png) == round(float(linear_to_srgb(0.2)) * 255)).all()
    assert np.allclose(read_raw(png.with_suffix(".exr")), 0.2)
