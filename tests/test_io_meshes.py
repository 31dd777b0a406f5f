"""PLY/OBJ reading and writing: round trips, layouts, validation (mitremesh.io.meshes/ply)."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from conftest import shared_file
from hypothesis import given
from hypothesis import strategies as st

from mitremesh.errors import FormatError, InputError
from mitremesh.io.meshes import load_mesh, read_mesh, save_mesh
from mitremesh.io.ply import PlyList, read_ply, write_ply
from mitremesh.mesh import Mesh, MeshError


def tetra(**attrs) -> Mesh:
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return Mesh(pos, faces, attrs)


def octa_grid(n: int, rng) -> Mesh:
    """A closed mesh with n*n*... vertices: a subdivided, randomly perturbed octahedron."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=n)
    return Mesh(m.vertices + rng.normal(0, 1e-3, m.vertices.shape), m.faces)


def reference_ply(path) -> dict:
    """Slow, obvious per-row PLY reader (binary only) to check the vectorized one."""
    data = path.read_bytes()
    head, body = data.split(b"end_header\n", 1)
    lines = head.decode().splitlines()
    endian = "<" if "binary_little_endian" in lines[1] else ">"
    types = {"uchar": "B", "int": "i", "float": "f", "uint": "I", "ushort": "H", "double": "d"}
    elements, off, out = [], 0, {}
    for line in lines:
        t = line.split()
        if t[0] == "element":
            elements.append((t[1], int(t[2]), []))
        elif t[0] == "property":
            elements[-1][2].append(t[1:])
    for name, n, props in elements:
        rows = []
        for _ in range(n):
            row = []
            for p in props:
                if p[0] == "list":
                    (c,) = struct.unpack_from(endian + types[p[1]], body, off)
                    off += struct.calcsize(types[p[1]])
                    fmt = endian + types[p[2]] * c
                    row.append(list(struct.unpack_from(fmt, body, off)))
                    off += struct.calcsize(fmt)
                else:
                    (v,) = struct.unpack_from(endian + types[p[0]], body, off)
                    off += struct.calcsize(types[p[0]])
                    row.append(v)
            rows.append(row)
        out[name] = rows
    return out


# -- round trips ----------------------------------------------------------------------
@pytest.mark.parametrize("binary", [True, False])
def test_round_trip_colours_and_attributes(tmp_path, binary):
    rng = np.random.default_rng(0)
    m = tetra(
        color=rng.uniform(0, 1, (4, 3)),
        base_color=rng.uniform(0, 1, (4, 3)),
        roughness=rng.uniform(0, 1, (4, 1)),
        m2=rng.uniform(0, 5, (4, 1)),
        alpha=rng.uniform(0, 1, (4, 1)),
    )
    p = tmp_path / "m.ply"
    save_mesh(p, m, binary=binary)
    header = p.read_bytes().split(b"end_header")[0].decode()
    for line in ("property uchar red", "property uchar blue", "property float base_color_2"):
        assert line in header
    assert "property float roughness\n" in header and "property float alpha_0" in header
    back = load_mesh(p, repair=False)
    np.testing.assert_allclose(back.positions, m.positions, atol=1e-7)
    np.testing.assert_array_equal(back.faces, m.faces)
    assert set(back.attrs) == set(m.attrs)
    np.testing.assert_allclose(back.attrs["color"], m.attrs["color"], atol=0.5 / 255 + 1e-9)
    for k in ("base_color", "roughness", "m2", "alpha"):
        assert back.attrs[k].shape == m.attrs[k].shape
        np.testing.assert_allclose(back.attrs[k], m.attrs[k], rtol=1e-6)


names = st.text("abcdefgh", min_size=1, max_size=6).filter(
    lambda s: s not in ("a", "b", "g", "r", "s", "t", "u", "v")
)


@given(
    seed=st.integers(0, 2**31),
    attrs=st.dictionaries(names, st.integers(1, 4), max_size=3),
    color=st.booleans(),
    binary=st.booleans(),
    double=st.booleans(),
)
def test_round_trip_property(tmp_path_factory, seed, attrs, color, binary, double):
    rng = np.random.default_rng(seed)
    m = octa_grid(1, rng)
    for name, k in attrs.items():
        m.set_attr(name, rng.normal(size=(m.V, k)))
    if color:
        m.set_attr("color", rng.uniform(0, 1, (m.V, 3)))
    p = tmp_path_factory.mktemp("rt") / "m.ply"
    save_mesh(p, m, binary=binary, double=double)
    back = load_mesh(p, repair=False)
    tol = 1e-12 if double else 1e-6
    np.testing.assert_allclose(back.positions, m.positions, rtol=tol, atol=tol)
    np.testing.assert_array_equal(back.faces, m.faces)
    assert set(back.attrs) == set(m.attrs)
    for name, col in m.attrs.items():
        atol = 0.5 / 255 + 1e-9 if name == "color" else tol * (1 + np.abs(col).max())
        np.testing.assert_allclose(back.attrs[name], col, atol=atol)


def test_bunny_attribute_color_round_trip(tmp_path):
    src = shared_file("meshes/bunny_attribute_color.ply")
    m, report = read_mesh(src)
    assert m.V == 6056 and m.F == 12000
    assert m.attrs["color"].shape == (6056, 3) and "normal" in m.attrs
    assert any("face properties color_0" in r for r in report)
    raw = reference_ply(src)["vertex"]
    np.testing.assert_array_equal(m.attrs["color"], np.array(raw, dtype=np.float32)[:, 6:9])
    save_mesh(tmp_path / "b.ply", m)
    back = load_mesh(tmp_path / "b.ply")
    np.testing.assert_array_equal(back.positions, m.positions)  # float32 source: exact
    np.testing.assert_array_equal(back.faces, m.faces)
    np.testing.assert_allclose(back.attrs["color"], m.attrs["color"], atol=0.5 / 255 + 1e-7)
    np.testing.assert_array_equal(back.attrs["normal"], m.attrs["normal"])


@pytest.mark.parametrize("name", ["bunny", "suzanne", "teapot"])
def test_shared_meshes_match_reference_reader(name):
    src = shared_file(f"meshes/{name}.ply")
    elements, _ = read_ply(src)
    if b"format ascii" in src.read_bytes()[:100]:
        rows = [line.split() for line in src.read_text().split("end_header\n")[1].splitlines()]
        nv = len(elements["vertex"]["x"])
        ref_v = np.array([r[:3] for r in rows[:nv]], dtype=np.float64)
        ref_f = np.array([r[1:] for r in rows[nv:] if r], dtype=np.int64)
    else:
        ref = reference_ply(src)
        ref_v = np.array([r[:3] for r in ref["vertex"]], dtype=np.float32)
        ref_f = np.array([r[0] for r in ref["face"]])
    got_v = np.stack([elements["vertex"][k] for k in "xyz"], axis=1)
    np.testing.assert_allclose(got_v, ref_v, rtol=1e-6)
    np.testing.assert_array_equal(elements["face"]["vertex_indices"].uniform(), ref_f)


# -- layouts ------------------------------------------------------------------------------
def _poly_ply(path, endian: str, counts: list[int], ushort_color: bool = False) -> None:
    """A hand-made binary PLY with polygons of the given sizes over 8 vertices."""
    rng = np.random.default_rng(1)
    pos = rng.normal(size=(8, 3)).astype(endian + "f4")
    col = rng.integers(0, 65535, (8, 3)) if ushort_color else rng.integers(0, 255, (8, 3))
    ctype = "ushort" if ushort_color else "uchar"
    fmt = "binary_little_endian" if endian == "<" else "binary_big_endian"
    head = (
        f"ply\nformat {fmt} 1.0\nelement vertex 8\nproperty float x\nproperty float y\n"
        f"property float z\nproperty {ctype} red\nproperty {ctype} green\nproperty {ctype} blue\n"
        f"element face {len(counts)}\nproperty list uchar int vertex_indices\n"
        "property float quality\nend_header\n"
    )
    body = b""
    for i in range(8):
        c = "H" if ushort_color else "B"
        body += struct.pack(endian + "fff" + c * 3, *pos[i].astype(float), *col[i])
    for k, c in enumerate(counts):
        body += struct.pack(endian + "B" + "i" * c + "f", c, *[(k + j) % 8 for j in range(c)], 0.5)
    path.write_bytes(head.encode() + body)
    return pos.astype(np.float64), col / (65535.0 if ushort_color else 255.0)


@pytest.mark.parametrize("endian", ["<", ">"])
@pytest.mark.parametrize("counts", [[3, 3, 3, 3], [3, 4, 3, 5, 4, 4, 3], [4, 4, 4]])
def test_binary_layouts_match_reference(tmp_path, endian, counts):
    p = tmp_path / "poly.ply"
    pos, col = _poly_ply(p, endian, counts, ushort_color=endian == ">")
    elements, _ = read_ply(p)
    ref = reference_ply(p)
    faces = elements["face"]["vertex_indices"]
    assert isinstance(faces, PlyList)
    assert faces.counts.tolist() == [len(r[0]) for r in ref["face"]]
    assert faces.values.tolist() == [i for r in ref["face"] for i in r[0]]
    np.testing.assert_array_equal(elements["face"]["quality"], [r[1] for r in ref["face"]])
    np.testing.assert_allclose(np.stack([elements["vertex"][k] for k in "xyz"], 1), pos)


@pytest.mark.parametrize("window", [1, 7, 64, 1 << 20])
def test_row_search_in_small_windows_matches_reference(tmp_path, monkeypatch, window):
    """Mixed polygons (the pointer-jumping path), searched window by window; > 4096 rows so
    that the jump tables are used; a truncated file still raises."""
    from mitremesh.io import ply

    rng = np.random.default_rng(3)
    counts = rng.integers(3, 7, 5000).tolist()
    p = tmp_path / "poly.ply"
    _poly_ply(p, "<", counts)
    ref = reference_ply(p)
    monkeypatch.setattr(ply, "ROW_SEARCH_WINDOW", window)
    faces = read_ply(p)[0]["face"]["vertex_indices"]
    assert faces.counts.tolist() == counts
    assert faces.values.tolist() == [i for r in ref["face"] for i in r[0]]
    p.write_bytes(p.read_bytes()[:-3])
    with pytest.raises(FormatError, match="truncated"):
        read_ply(p)


def test_polygons_are_triangulated_and_reported(tmp_path):
    p = tmp_path / "poly.ply"
    _, col = _poly_ply(p, "<", [4, 3, 5])
    elements, _ = read_ply(p)
    # The tiny test polygons overlap, so read without validation of manifoldness:
    from mitremesh.io.meshes import triangulate

    report: list[str] = []
    tri = triangulate(elements["face"]["vertex_indices"], "x", report)
    assert tri.tolist() == [[0, 1, 2], [0, 2, 3], [1, 2, 3], [2, 3, 4], [2, 4, 5], [2, 5, 6]]
    assert report == ["triangulated 2 polygons into 6 faces"]


def test_ascii_and_binary_agree_and_ushort_colours(tmp_path):
    p = tmp_path / "poly.ply"
    _, col = _poly_ply(p, ">", [3, 3], ushort_color=True)
    from mitremesh.io.meshes import _mesh_from_ply

    m = _mesh_from_ply(p, [])
    np.testing.assert_allclose(m.attrs["color"], col)
    elements, _ = read_ply(p)
    write_ply(tmp_path / "a.ply", {"vertex": elements["vertex"]}, binary=False)
    again, _ = read_ply(tmp_path / "a.ply")
    for k, v in elements["vertex"].items():
        np.testing.assert_array_equal(again["vertex"][k], v)
        assert again["vertex"][k].dtype == v.dtype


def test_saved_ply_loads_in_mitsuba_with_three_channel_colour(tmp_path, mi):
    m = tetra(color=np.full((4, 3), 0.5), alpha=np.ones((4, 1)), base_color=np.zeros((4, 3)))
    save_mesh(tmp_path / "m.ply", m, suffix_scalars=True)
    shape = mi.load_dict({"type": "ply", "filename": str(tmp_path / "m.ply")})
    params = mi.traverse(shape)
    col = np.array(params["vertex_color"])
    assert col.size == 12 and np.allclose(col, 128)  # uchar kept as 0..255 by Mitsuba
    assert np.array(params["vertex_base_color"]).size == 12


# -- OBJ ----------------------------------------------------------------------------------
def test_obj_round_trip_with_colours(tmp_path):
    rng = np.random.default_rng(3)
    m = octa_grid(1, rng)
    m.set_attr("color", rng.uniform(0, 1, (m.V, 3)))
    save_mesh(tmp_path / "m.obj", m)
    back = load_mesh(tmp_path / "m.obj", repair=False)
    np.testing.assert_allclose(back.positions, m.positions, rtol=1e-8)
    np.testing.assert_allclose(back.attrs["color"], m.attrs["color"], rtol=1e-8)
    np.testing.assert_array_equal(back.faces, m.faces)


def test_obj_polygons_slashes_and_negative_indices(tmp_path):
    text = (
        "# quad + triangle\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\n"
        "f 1/1/1 2/1/1 3/1/1 4/1/1\nv 0.5 0.5 1\nf -1//1 -4 -3\n"
    )
    (tmp_path / "q.obj").write_text(text)
    m, report = read_mesh(tmp_path / "q.obj")
    assert m.faces.tolist() == [[0, 1, 2], [0, 2, 3], [4, 1, 2]]
    assert report == ["triangulated 1 polygons into 3 faces"]


def test_obj_errors(tmp_path):
    (tmp_path / "a.obj").write_text("v 0 0 0 1 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(FormatError, match="all or none"):
        load_mesh(tmp_path / "a.obj")
    (tmp_path / "b.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n")
    with pytest.raises(FormatError, match="start at 1"):
        load_mesh(tmp_path / "b.obj")


# -- validation ---------------------------------------------------------------------------
def _write(path, mesh: Mesh):
    faces = mesh.faces.astype(np.int32)
    cols = {k: mesh.positions[:, i].astype(np.float32) for i, k in enumerate("xyz")}
    write_ply(path, {"vertex": cols, "face": {"vertex_indices": faces}})


def test_invalid_meshes_raise_with_the_file_name(tmp_path):
    p = tmp_path / "bad.ply"
    m = tetra()
    m.positions[2, 1] = np.nan
    _write(p, m)
    with pytest.raises(MeshError, match=r"bad\.ply.*NaN"):
        load_mesh(p)
    m = tetra()
    m.faces[1, 2] = 7
    _write(p, m)
    with pytest.raises(MeshError, match=r"bad\.ply: face indices must lie in \[0, 3\]"):
        load_mesh(p)
    m.faces[1, 2] = -1
    _write(p, m)
    with pytest.raises(MeshError, match="found range"):
        load_mesh(p)
    _write(p, Mesh(np.zeros((0, 3)), np.zeros((0, 3))))
    with pytest.raises(MeshError, match="empty mesh"):
        load_mesh(p)


def test_degenerate_and_duplicate_faces_are_removed_or_rejected(tmp_path):
    m = tetra()
    faces = np.vstack([m.faces, [[0, 0, 1]], [m.faces[2][[1, 2, 0]]]])
    p = tmp_path / "d.ply"
    _write(p, Mesh(m.positions, faces))
    with pytest.raises(MeshError, match="1 degenerate and 1 duplicate"):
        load_mesh(p, repair=False)
    fixed, report = read_mesh(p, repair=True)
    assert fixed.F == 4 and report == ["removed 1 degenerate and 1 duplicate faces"]


def test_non_manifold_edges_raise(tmp_path):
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], dtype=float)
    faces = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])  # edge 0-1 in three faces
    p = tmp_path / "nm.ply"
    _write(p, Mesh(pos, faces))
    with pytest.raises(MeshError, match="non-manifold"):
        load_mesh(p)


def test_corrupt_and_truncated_files(tmp_path):
    p = tmp_path / "t.ply"
    save_mesh(p, octa_grid(2, np.random.default_rng(0)))
    data = p.read_bytes()
    p.write_bytes(data[:-7])
    with pytest.raises(FormatError, match=r"t\.ply: element 'face'.*truncated"):
        load_mesh(p)
    p.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty flot x\n")
    with pytest.raises(FormatError, match="end_header"):
        load_mesh(p)
    p.write_bytes(
        b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty flot x\nend_header\n"
    )
    with pytest.raises(FormatError, match="header line 4"):
        load_mesh(p)
    p.write_bytes(b"\x00\x01garbage")
    with pytest.raises(FormatError, match="not a PLY file"):
        load_mesh(p)
    p.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\nzz\n")
    with pytest.raises(FormatError, match="non-numeric"):
        read_ply(p)


def test_unsupported_suffix_and_missing_file(tmp_path):
    with pytest.raises(InputError, match=r"\.stl.*supported: \.ply, \.obj"):
        load_mesh(tmp_path / "x.stl")
    with pytest.raises(FileNotFoundError):
        load_mesh(tmp_path / "x.ply")
    with pytest.raises(InputError, match="supported"):
        save_mesh(tmp_path / "x.stl", tetra())


@pytest.mark.parametrize("fmt", ["ply", "obj", "glb"])
def test_export_formats_read_back(tmp_path, fmt):
    """Every export format reads back with positions, faces and the photo colours."""
    import trimesh

    from mitremesh.io.images import linear_to_srgb

    rng = np.random.default_rng(3)
    mesh = octa_grid(1, rng)
    mesh = Mesh(mesh.positions, mesh.faces, {"color": rng.uniform(0, 1, (mesh.V, 3))})
    path = tmp_path / f"m.{fmt}"
    save_mesh(path, mesh)
    if fmt == "glb":
        tm = trimesh.load(path, force="mesh", process=False)
        np.testing.assert_allclose(tm.vertices, mesh.positions, atol=1e-6)
        np.testing.assert_array_equal(tm.faces, mesh.faces)
        # glTF COLOR_0 is linear: encoded back to sRGB it is the photo colour (8-bit steps)
        back = linear_to_srgb(tm.visual.vertex_colors[:, :3] / 255.0)
        assert np.abs(back - mesh.colors)[mesh.colors > 0.05].max() < 0.03
        assert np.abs(tm.visual.vertex_colors[:, :3] / 255.0 - mesh.colors).max() > 0.1
    else:
        back = load_mesh(path)
        np.testing.assert_allclose(back.positions, mesh.positions, atol=1e-6)
        np.testing.assert_array_equal(back.faces, mesh.faces)
        np.testing.assert_allclose(back.colors, mesh.colors, atol=0.5 / 255 + 1e-6)


def test_deform_cli_format(tmp_path, capsys):
    import trimesh

    from mitremesh.cli import main

    (tmp_path / "run").mkdir()
    save_mesh(tmp_path / "run" / "t.ply", tetra())
    args = ["deform", "--mesh", str(tmp_path / "run" / "t.ply"), "--twist", "30"]
    assert main([*args, "--format", "glb"]) == 0  # default: <mesh folder>_deformed/<stem>.glb
    tm = trimesh.load(tmp_path / "run_deformed" / "t.glb", force="mesh", process=False)
    assert len(tm.vertices) == 4 and len(tm.faces) == 4
    args = [*args, "--format", "obj"]
    assert main([*args, "--out-mesh", str(tmp_path / "x.glb")]) == 2
    assert "does not match --format obj" in capsys.readouterr().err
    assert main([*args, "--out-mesh", str(tmp_path / "x.obj")]) == 0
    assert load_mesh(tmp_path / "x.obj").V == 4
