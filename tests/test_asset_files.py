"""Textured GLB / OBJ files (mitremesh.io.textured) and the export-asset command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mitremesh.io import textured
from mitremesh.io.textured import TexturedMesh, load_textured, save_textured


def _asset(color_space: str = "srgb") -> TexturedMesh:
    """A unit cube cut into 6 square charts in a 3×2 grid, a 48×32 texture of 6 colours."""
    import trimesh

    box = trimesh.creation.box()
    pos, faces, uv = [], [], []
    for k, n in enumerate(np.eye(3).tolist() + (-np.eye(3)).tolist()):
        tri = np.flatnonzero(np.isclose(box.face_normals @ n, 1))
        corners = np.unique(box.faces[tri])
        p = box.vertices[corners]
        axes = [a for a in range(3) if abs(n[a]) < 0.5]
        local = (p[:, axes] + 0.5) * 0.8 + 0.1  # inside the chart's cell, 10% margin
        cell = np.array([k % 3, k // 3], float)
        idx = {c: len(pos) + i for i, c in enumerate(corners)}
        pos.extend(p)
        uv.extend((cell + local) / np.array([3.0, 2.0]))
        faces.extend([[idx[c] for c in box.faces[t]] for t in tri])
    tex = np.zeros((32, 48, 3), np.float32)
    colours = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1]])
    for k, c in enumerate(colours):
        r0 = (1 - k // 3) * 16  # v up: the second row of cells is the top of the image
        tex[r0 : r0 + 16, (k % 3) * 16 : (k % 3) * 16 + 16] = c * 0.8 + 0.1
    return TexturedMesh(np.array(pos), np.array(faces), np.array(uv), tex, None, color_space)


@pytest.mark.parametrize("suffix", [".glb", ".obj"])
def test_round_trip_through_trimesh(tmp_path, suffix):
    import trimesh

    a = _asset()
    files = save_textured(tmp_path / f"a{suffix}", a)
    assert all(f.is_file() for f in files)
    b = load_textured(files[0])
    np.testing.assert_allclose(b.positions, a.positions, atol=1e-6)
    np.testing.assert_array_equal(b.faces, a.faces)
    np.testing.assert_allclose(b.uv, a.uv, atol=1e-6)
    np.testing.assert_allclose(b.texture, a.texture, atol=0.5 / 255)
    # trimesh's own texture lookup (its uv convention) finds each face's colour
    tm = trimesh.load(files[0], force="mesh", process=False)
    face_rgb = tm.visual.to_color().vertex_colors[tm.faces[:, 0], :3] / 255.0
    centre = a.uv[a.faces].mean(axis=1)  # (F, 2) chart cell of each face
    cell = np.floor(centre * [3, 2]).astype(int)
    k = cell[:, 0] + 3 * cell[:, 1]
    colours = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1]])
    np.testing.assert_allclose(face_rgb, colours[k] * 0.8 + 0.1, atol=2 / 255)


def test_linear_textures_are_srgb_encoded_in_files(tmp_path):
    a = _asset("linear")
    save_textured(tmp_path / "a.glb", a)
    b = load_textured(tmp_path / "a.glb", color_space="linear")
    np.testing.assert_allclose(b.texture, a.texture, atol=0.01)
    raw = load_textured(tmp_path / "a.glb")  # as stored: sRGB, brighter than linear 0.1
    assert raw.texture.min() > 0.3


def test_glb_material_is_an_srgb_base_colour_texture_on_a_non_metal(tmp_path):
    import struct

    save_textured(tmp_path / "a.glb", _asset())
    data = (tmp_path / "a.glb").read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    gltf = json.loads(data[20 : 20 + length])
    pbr = gltf["materials"][0]["pbrMetallicRoughness"]
    assert pbr["baseColorTexture"]["index"] == 0
    assert pbr.get("metallicFactor") == 0.0 and pbr.get("roughnessFactor") == 1.0
    assert gltf["images"][0]["mimeType"] == "image/png"


def test_unknown_suffix_is_refused(tmp_path):
    from mitremesh.errors import InputError

    with pytest.raises(InputError, match=r"\.glb, \.obj"):
        save_textured(tmp_path / "a.fbx", _asset())


def validate_glb(path: Path) -> dict:
    """The Khronos glTF validator's ``issues`` for ``path`` (skips when it cannot run)."""
    issues = textured.validate_glb(path)
    if isinstance(issues, str):
        pytest.skip(f"glTF validator test skipped: {issues} (scripts/test.sh installs it)")
    return issues


def test_glb_passes_the_khronos_validator(tmp_path):
    """No errors, warnings or hints (bufferView targets set, see _write_glb); the one info
    is this fixture's 48×32 texture (not a power of two)."""
    save_textured(tmp_path / "a.glb", _asset())
    issues = validate_glb(tmp_path / "a.glb")
    counts = [issues[k] for k in ("numErrors", "numWarnings", "numHints")]
    assert counts == [0, 0, 0], issues["messages"]
    assert {m["code"] for m in issues["messages"]} <= {"IMAGE_NPOT_DIMENSIONS"}


def test_export_asset_command(tmp_path, mi):
    """The CLI on a vertex-coloured sphere (no capture): GLB + JSON, validator clean; OBJ."""
    pytest.importorskip("xatlas", reason="the 'asset' extra (xatlas) is not installed")
    pytest.importorskip("pymeshlab", reason="the 'asset' extra (pymeshlab) is not installed")
    import trimesh

    from mitremesh.cli import main
    from mitremesh.io.meshes import save_mesh
    from mitremesh.mesh import Mesh

    s = trimesh.creation.icosphere(4)
    save_mesh(tmp_path / "m.ply", Mesh(s.vertices, s.faces, {"color": 0.5 + 0.4 * s.vertices}))
    args = ["export-asset", "--mesh", str(tmp_path / "m.ply"), "--faces", "600"]
    assert main([*args, "--texture", "128", "--out", str(tmp_path / "g")]) == 0
    rep = json.loads((tmp_path / "g" / "asset.json").read_text())
    assert rep["light"]["faces"] <= 600 and rep["source"] == "vertex colours"
    assert validate_glb(tmp_path / "g" / "asset.glb")["numErrors"] == 0
    assert main([*args, "--texture", "64", "--format", "obj", "--out", str(tmp_path / "o")]) == 0
    assert {p.name for p in (tmp_path / "o").iterdir()} >= {"asset.obj", "asset.mtl", "asset.png"}
    b = load_textured(tmp_path / "o" / "asset.obj")
    assert b.texture.shape == (64, 64, 3) and len(b.faces) == rep["light"]["faces"]


def test_export_asset_refuses_bad_options(tmp_path, capsys):
    from mitremesh.cli import main

    mesh = tmp_path / "m.ply"
    mesh.write_text("ply\n")
    base = ["export-asset", "--mesh", str(mesh), "--out", str(tmp_path / "o")]
    assert main([*base, "--finetune", "5"]) == 2
    assert "--finetune needs --capture" in capsys.readouterr().err
    assert main([*base, "--texture", "8"]) == 2
    assert "--texture 8" in capsys.readouterr().err
    assert main([*base, "--faces", "2"]) == 2
    assert not (tmp_path / "o").exists()


def test_cli_does_not_load_the_asset_pipeline():
    """Building the parser (every command does) imports the asset settings only: not the
    pipeline, pymeshlab, xatlas or mitsuba, so a missing 'asset' extra breaks nothing else."""
    import subprocess
    import sys

    code = (
        "import sys; from mitremesh.cli import build_parser; build_parser(); "
        "print(sorted(m for m in ('mitremesh.asset.export', 'pymeshlab', 'xatlas', 'mitsuba') "
        "if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


@pytest.mark.parametrize("module", ["pymeshlab", "xatlas"])
def test_export_asset_without_its_extra(tmp_path, monkeypatch, capsys, module):
    """One line with the pip command, before anything is read or written; the other
    commands still parse."""
    import sys

    from mitremesh.cli import build_parser, main

    monkeypatch.setitem(sys.modules, module, None)  # as if not installed
    build_parser().parse_args(["init", "--capture", "c", "--out", "o.ply"])
    out = tmp_path / "o"
    argv = ["export-asset", "--mesh", str(tmp_path / "none.ply"), "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"export-asset needs the optional package {module!r}" in err, err
    assert "pip install 'mitremesh[asset]'" in err
    assert not out.exists()
