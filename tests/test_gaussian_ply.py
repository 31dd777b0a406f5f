"""The standard 3DGS PLY reader/writer: layout, activations, round trips, 2DGS, errors."""

from __future__ import annotations

import numpy as np
import pytest

from mitremesh.errors import FormatError
from mitremesh.io.gaussian_ply import (
    FLAT_RATIO,
    SH_C0,
    Gaussians,
    load_gaussians,
    matrix_to_quat,
    quat_to_matrix,
    save_gaussians,
)

REFERENCE_FIELDS = (
    ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    + [f"f_rest_{i}" for i in range(45)]
    + ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
)


def random_gaussians(n: int = 50, degree: int = 3, seed: int = 0, **kw) -> Gaussians:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return Gaussians(
        means=rng.normal(size=(n, 3)),
        scales=np.exp(rng.uniform(-6, 1, size=(n, 3))),
        quats=q,
        opacities=rng.uniform(0.01, 0.99, size=n),
        sh=rng.normal(size=(n, (degree + 1) ** 2, 3)),
        **kw,
    )


def header_of(path) -> list[str]:
    data = path.read_bytes()
    head = data[: data.index(b"end_header")].decode()
    return head.splitlines()


def write_raw(path, names, table, fmt="binary_little_endian", types=None):
    types = types or ["float"] * len(names)
    lines = ["ply", f"format {fmt} 1.0", f"element vertex {len(table)}"]
    lines += [f"property {t} {n}" for t, n in zip(types, names)]
    lines.append("end_header")
    head = ("\n".join(lines) + "\n").encode()
    if fmt == "ascii":
        body = "".join(" ".join(repr(float(v)) for v in row) + "\n" for row in table).encode()
    else:
        endian = "<" if fmt == "binary_little_endian" else ">"
        dtype = np.dtype(
            [(n, endian + {"float": "f4", "double": "f8"}[t]) for n, t in zip(names, types)]
        )
        rec = np.zeros(len(table), dtype)
        for i, n in enumerate(names):
            rec[n] = table[:, i]
        body = rec.tobytes()
    path.write_bytes(head + body)


def test_header_is_the_reference_layout(tmp_path):
    p = tmp_path / "g.ply"
    save_gaussians(p, random_gaussians())
    lines = header_of(p)
    assert lines[:3] == ["ply", "format binary_little_endian 1.0", "element vertex 50"]
    assert [ln.split()[2] for ln in lines[3:]] == REFERENCE_FIELDS
    assert all(ln.split()[1] == "float" for ln in lines[3:])
    size = p.stat().st_size - len(b"\n".join(x.encode() for x in lines)) - len(b"\nend_header\n")
    assert size == 50 * 62 * 4


def test_stored_activations_and_channel_major_f_rest(tmp_path):
    g = random_gaussians(n=7)
    p = tmp_path / "g.ply"
    save_gaussians(p, g)
    raw = np.frombuffer(p.read_bytes().split(b"end_header\n", 1)[1], "<f4").reshape(7, 62)
    col = {n: raw[:, i].astype(np.float64) for i, n in enumerate(REFERENCE_FIELDS)}
    np.testing.assert_allclose(1 / (1 + np.exp(-col["opacity"])), g.opacities, rtol=1e-6)
    np.testing.assert_allclose(np.exp(col["scale_1"]), g.scales[:, 1], rtol=1e-6)
    np.testing.assert_allclose(col["rot_0"], g.quats[:, 0], atol=1e-7)  # w first
    # f_rest_{c*(K-1) + j-1} = coefficient j of channel c
    np.testing.assert_allclose(col["f_rest_0"], g.sh[:, 1, 0], rtol=1e-6)
    np.testing.assert_allclose(col["f_rest_14"], g.sh[:, 15, 0], rtol=1e-6)
    np.testing.assert_allclose(col["f_rest_15"], g.sh[:, 1, 1], rtol=1e-6)
    np.testing.assert_allclose(col["f_rest_44"], g.sh[:, 15, 2], rtol=1e-6)


def test_round_trip_is_exact(tmp_path):
    g = random_gaussians(extra={"base_color": np.random.default_rng(1).random((50, 3)),
                                "roughness": np.linspace(0, 1, 50)})  # fmt: skip
    a, b = tmp_path / "a.ply", tmp_path / "b.ply"
    save_gaussians(a, g)
    h = load_gaussians(a)
    for name in ("means", "scales", "quats", "opacities", "sh"):
        np.testing.assert_allclose(getattr(h, name), getattr(g, name), rtol=2e-6, atol=1e-7)
    assert list(h.extra) == ["base_color", "roughness"]
    assert h.extra["base_color"].shape == (50, 3) and h.extra["roughness"].shape == (50, 1)
    save_gaussians(b, h)
    assert a.read_bytes() == b.read_bytes()
    assert [ln.split()[2] for ln in header_of(a)[3:]][-4:] == [
        "base_color_0", "base_color_1", "base_color_2", "roughness"]  # fmt: skip


def test_lower_degree_and_padding(tmp_path):
    g = random_gaussians(degree=1)
    p = tmp_path / "g.ply"
    save_gaussians(p, g)
    assert sum(ln.split()[2].startswith("f_rest") for ln in header_of(p)[3:]) == 9
    assert load_gaussians(p).sh_degree == 1
    save_gaussians(p, g, sh_degree=3)
    h = load_gaussians(p)
    assert h.sh.shape == (50, 16, 3)
    np.testing.assert_allclose(h.sh[:, :4], g.sh, rtol=2e-6, atol=1e-7)
    assert not h.sh[:, 4:].any()
    g0 = Gaussians(g.means, g.scales, g.quats, g.opacities, g.sh[:, 0])  # (N, 3) = degree 0
    save_gaussians(p, g0)
    assert load_gaussians(p).sh.shape == (50, 1, 3)


def test_2dgs_two_scales(tmp_path):
    rng = np.random.default_rng(3)
    n = 20
    names = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
             "scale_0", "scale_1", "rot_0", "rot_1", "rot_2", "rot_3"]  # fmt: skip
    table = rng.normal(size=(n, len(names)))
    table[:, 12:16] /= np.linalg.norm(table[:, 12:16], axis=1, keepdims=True)
    p = tmp_path / "2dgs.ply"
    write_raw(p, names, table)
    g = load_gaussians(p)
    s = np.exp(table[:, 10:12])
    np.testing.assert_allclose(g.scales[:, :2], s, rtol=1e-6)
    np.testing.assert_allclose(g.scales[:, 2], FLAT_RATIO * s.min(axis=1), rtol=1e-6)
    np.testing.assert_allclose(g.colors, SH_C0 * table[:, 6:9] + 0.5, rtol=1e-5)


def test_ascii_big_endian_double_and_unnormalized_quats(tmp_path):
    rng = np.random.default_rng(4)
    names = REFERENCE_FIELDS[:9] + REFERENCE_FIELDS[-8:]  # degree 0
    table = rng.normal(size=(5, len(names)))
    table[:, -4:] *= 3.0  # unnormalized, as 3DGS training leaves them
    loaded = []
    for fmt, t in (("ascii", "float"), ("binary_big_endian", "double")):
        p = tmp_path / f"{fmt}.ply"
        write_raw(p, names, table, fmt=fmt, types=[t] * len(names))
        loaded.append(load_gaussians(p))
    for g in loaded:
        q = table[:, -4:] / np.linalg.norm(table[:, -4:], axis=1, keepdims=True)
        np.testing.assert_allclose(g.quats, q, rtol=1e-6)
        np.testing.assert_allclose(g.means, table[:, :3], rtol=1e-6)


@pytest.mark.parametrize(
    "drop, message",
    [("opacity", "opacity"), ("rot_2", "rot_2"), ("f_dc_1", "f_dc_1"), ("scale_0", "scale_")],
)
def test_missing_fields_are_named(tmp_path, drop, message):
    names = [n for n in REFERENCE_FIELDS if n != drop]
    p = tmp_path / "bad.ply"
    write_raw(p, names, np.ones((3, len(names))))
    with pytest.raises(FormatError, match=message) as e:
        load_gaussians(p)
    assert str(p) in str(e.value)


def test_bad_files(tmp_path):
    p = tmp_path / "bad.ply"
    names = REFERENCE_FIELDS[:9] + ["f_rest_0", "f_rest_1"] + REFERENCE_FIELDS[-8:]
    write_raw(p, names, np.ones((3, len(names))))
    with pytest.raises(FormatError, match="f_rest"):
        load_gaussians(p)
    table = np.ones((3, len(REFERENCE_FIELDS)))
    table[1, 0] = np.nan
    write_raw(p, REFERENCE_FIELDS, table)
    with pytest.raises(FormatError, match="x/y/z.*Gaussian 1"):
        load_gaussians(p)
    table = np.ones((3, len(REFERENCE_FIELDS)))
    table[2, -4:] = 0
    write_raw(p, REFERENCE_FIELDS, table)
    with pytest.raises(FormatError, match="zero quaternion at Gaussian 2"):
        load_gaussians(p)
    p.write_bytes(b"not a ply\n")
    with pytest.raises(FormatError, match="not a PLY"):
        load_gaussians(p)
    write_raw(p, REFERENCE_FIELDS, np.ones((3, len(REFERENCE_FIELDS))))
    p.write_bytes(p.read_bytes()[:-10])
    with pytest.raises(FormatError, match="truncated"):
        load_gaussians(p)
    with pytest.raises(FileNotFoundError):
        load_gaussians(tmp_path / "missing.ply")


def test_dataclass_validation():
    g = random_gaussians(n=4)
    with pytest.raises(ValueError, match="scales"):
        Gaussians(g.means, g.scales[:3], g.quats, g.opacities, g.sh)
    with pytest.raises(ValueError, match="opacities"):
        Gaussians(g.means, g.scales, g.quats, g.opacities + 2, g.sh)
    with pytest.raises(ValueError, match="K=5"):
        Gaussians(g.means, g.scales, g.quats, g.opacities, g.sh[:, :5])
    with pytest.raises(ValueError, match="collides"):
        save_gaussians("/nonexistent/x.ply", Gaussians(g.means, g.scales, g.quats, g.opacities,
                                                       g.sh, extra={"scale_3": np.ones(4)}))  # fmt: skip


def test_quaternion_matrix_round_trip():
    q = random_gaussians(n=500, seed=7).quats
    q *= np.where(q[:, :1] < 0, -1, 1)
    r = quat_to_matrix(q)
    np.testing.assert_allclose(
        r @ r.transpose(0, 2, 1), np.broadcast_to(np.eye(3), r.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
    np.testing.assert_allclose(matrix_to_quat(r), q, atol=1e-12)
    # rotations by ~180 degrees exercise the non-trace branches
    flips = quat_to_matrix(
        np.array([[0.0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [1e-9, 0.6, 0.8, 0]])
    )
    np.testing.assert_allclose(quat_to_matrix(matrix_to_quat(flips)), flips, atol=1e-9)


def test_mitsuba_reads_our_file(mi, tmp_path):
    """Mitsuba's own ``ellipsoids`` PLY loader sees the same Gaussians (its activations)."""
    g = random_gaussians(n=30, degree=2)
    p = tmp_path / "g.ply"
    save_gaussians(p, g)
    shape = mi.load_dict({"type": "ellipsoids", "filename": str(p)})
    params = mi.traverse(shape)
    data = np.array(params["data"]).reshape(30, 10)
    np.testing.assert_allclose(data[:, :3], g.means, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(data[:, 3:6], np.maximum(g.scales, 1e-6), rtol=1e-5)
    np.testing.assert_allclose(data[:, 6:10], g.quats[:, [1, 2, 3, 0]], atol=1e-6)  # xyzw
    np.testing.assert_allclose(np.array(params["opacities"]), g.opacities, rtol=1e-5)
    sh = np.array(params["sh_coeffs"]).reshape(30, 9, 3)  # coefficient-major in Mitsuba
    np.testing.assert_allclose(sh, g.sh, rtol=1e-5, atol=1e-6)


def test_foreign_file_rewrites_byte_identical(tmp_path):
    """Stored float32 values survive load -> save unchanged, extreme activations included."""
    rng = np.random.default_rng(5)
    n = 2000
    table = rng.normal(size=(n, len(REFERENCE_FIELDS))).astype(np.float32)
    table[:, 54] = rng.uniform(-30, 16, n)  # opacity logit (see the module doc for > 16)
    table[:, 55:58] = rng.uniform(-20, 5, (n, 3))  # log scales
    q = table[:, 58:62].astype(np.float64)
    table[:, 58:62] = q / np.linalg.norm(q, axis=1, keepdims=True)
    table[:, 3:6] = 0  # normals unused, as 3DGS writes them
    a, b = tmp_path / "a.ply", tmp_path / "b.ply"
    write_raw(a, REFERENCE_FIELDS, table.astype(np.float64))
    save_gaussians(b, load_gaussians(a))
    assert a.read_bytes() == b.read_bytes()


def test_empty_set_round_trips(tmp_path):
    g = Gaussians(
        np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0), np.zeros((0, 16, 3))
    )
    save_gaussians(tmp_path / "e.ply", g)
    h = load_gaussians(tmp_path / "e.ply")
    assert h.N == 0 and h.sh.shape == (0, 16, 3)
