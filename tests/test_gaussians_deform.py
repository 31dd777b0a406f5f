"""Deformations and mesh-driven motion of bound Gaussians."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import trimesh

from mitremesh.errors import FormatError, InputError
from mitremesh.gaussians import (
    bend,
    bind_gaussians,
    deform,
    displace,
    load_displacement,
    scale,
    twist,
    vertex_frames,
)
from mitremesh.io.gaussian_ply import Gaussians, quat_to_matrix
from mitremesh.mesh import Mesh

ROOT = Path(__file__).resolve().parents[1]


def sphere(subdivisions: int = 3, bumps: float = 0.0) -> Mesh:
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    p = np.asarray(s.vertices)
    p = p * (1 + bumps * np.random.default_rng(1).standard_normal((len(p), 1)))
    return Mesh(p, np.asarray(s.faces), {"color": 0.5 + 0.4 * np.sin(3 * p)})


def rod() -> Mesh:
    s = trimesh.creation.cylinder(radius=0.1, height=2.0, sections=16)
    s = s.subdivide().subdivide()
    p = np.asarray(s.vertices)
    return Mesh(p, np.asarray(s.faces), {"color": 0.5 + 0.4 * np.cos(2 * p)})


def bar() -> Mesh:
    """A 0.8 x 0.8 x 2 box, finely triangulated, with stripes across x."""
    s = trimesh.creation.box(extents=(0.8, 0.8, 2.0))
    for _ in range(4):
        s = s.subdivide()
    p = np.asarray(s.vertices)
    c = 0.5 + 0.4 * np.stack([np.sin(8 * p[:, 0]), np.cos(6 * p[:, 1]), np.sin(3 * p[:, 2])], 1)
    return Mesh(p, np.asarray(s.faces), {"color": c})


def rotation(axis, deg) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = np.radians(deg)
    return np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k


@pytest.mark.parametrize("bumps", [0.0, 0.05])  # 0: a regular icosphere, full of length ties
def test_rigid_motion_moves_gaussians_rigidly(bumps):
    mesh = sphere(bumps=bumps)
    g = bind_gaussians(mesh)
    g.sh[:, 1:4] = np.random.default_rng(2).normal(size=(mesh.V, 3, 3))  # a degree-1 band
    Q, t = rotation([1, 2, 3], 70), np.array([0.3, -1.0, 2.0])
    moved_mesh, h = deform(mesh, g, lambda p: p @ Q.T + t)
    assert h.N == moved_mesh.V == mesh.V
    np.testing.assert_allclose(moved_mesh.positions, mesh.positions @ Q.T + t, atol=1e-12)
    np.testing.assert_allclose(h.means, g.means @ Q.T + t, atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(h.quats), Q @ quat_to_matrix(g.quats), atol=1e-9)
    np.testing.assert_allclose(h.scales, g.scales, rtol=1e-9)
    np.testing.assert_array_equal(h.opacities, g.opacities)
    np.testing.assert_allclose(h.normals, g.normals @ Q.T, atol=1e-9)
    # view-dependent colour follows: band-1 value along Q d equals the old one along d
    d = np.random.default_rng(3).normal(size=(mesh.V, 3))
    band = lambda sh, d: -d[:, 1:2] * sh[:, 1] + d[:, 2:3] * sh[:, 2] - d[:, 0:1] * sh[:, 3]  # noqa: E731
    np.testing.assert_allclose(band(h.sh, d @ Q.T), band(g.sh, d), atol=1e-9)


def test_deform_equals_rebinding_where_anchors_agree():
    mesh = sphere(bumps=0.05)
    g = bind_gaussians(mesh)
    bent, h = deform(mesh, g, lambda p: twist(p, 20, "z"))
    rebound = bind_gaussians(bent)
    same = (
        vertex_frames(bent.positions, bent.faces).anchors
        == vertex_frames(mesh.positions, mesh.faces).anchors
    )
    assert same.mean() > 0.5
    np.testing.assert_allclose(h.means, rebound.means, atol=1e-12)
    np.testing.assert_allclose(h.scales[same], rebound.scales[same], rtol=1e-9)
    r1, r2 = quat_to_matrix(h.quats[same]), quat_to_matrix(rebound.quats[same])
    np.testing.assert_allclose(r1, r2, atol=1e-7)
    np.testing.assert_allclose(h.colors, g.colors)


def test_uniform_scale_scales_gaussians():
    mesh = sphere(bumps=0.05)
    g = bind_gaussians(mesh)
    _, h = deform(mesh, g, lambda p: scale(p, 2.0, center=(0, 0, 0)))
    np.testing.assert_allclose(h.means, 2 * g.means, atol=1e-12)
    np.testing.assert_allclose(h.scales, 2 * g.scales, rtol=1e-9)
    np.testing.assert_allclose(quat_to_matrix(h.quats), quat_to_matrix(g.quats), atol=1e-9)


def test_binding_stays_one_to_one():
    mesh = sphere(subdivisions=2)
    g = bind_gaussians(mesh)
    with pytest.raises(InputError, match="one-to-one"):
        deform(
            mesh,
            Gaussians(g.means[:-1], g.scales[:-1], g.quats[:-1], g.opacities[:-1], g.sh[:-1]),
            lambda p: p,
        )
    with pytest.raises(ValueError, match="shape"):
        deform(mesh, g, np.zeros((3, 3)))
    m2, none = deform(mesh, None, mesh.positions + 1.0)
    assert none is None and m2.F == mesh.F
    np.testing.assert_array_equal(m2.faces, mesh.faces)


def test_twist():
    mesh = rod()
    p = mesh.positions
    q = twist(p, 60, "z")
    np.testing.assert_allclose(q[:, 2], p[:, 2])
    np.testing.assert_allclose(
        np.linalg.norm(q[:, :2], axis=1), np.linalg.norm(p[:, :2], axis=1), atol=1e-12
    )
    top, bottom = p[:, 2] == p[:, 2].max(), p[:, 2] == p[:, 2].min()
    np.testing.assert_allclose(q[bottom], p[bottom], atol=1e-12)
    np.testing.assert_allclose(
        q[top, :2], p[top, :2] @ rotation([0, 0, 1], 60)[:2, :2].T, atol=1e-12
    )
    np.testing.assert_allclose(twist(p, 0, "x"), p)
    with pytest.raises(ValueError, match="axis"):
        twist(p, 10, "w")


def test_bend():
    mesh = rod()
    p = mesh.positions
    q = bend(p, 90, axis="z", toward="x", center=(0, 0, 0))
    bottom = p[:, 2] == p[:, 2].min()
    np.testing.assert_allclose(q[bottom], p[bottom], atol=1e-12)
    # the neutral line (the axis) keeps its length: the top centre lands at R(1, 0, sin 90°)
    L = p[:, 2].max() - p[:, 2].min()
    R = L / (np.pi / 2)
    axis_pts = np.array([[0.0, 0.0, p[:, 2].min() + s * L] for s in np.linspace(0, 1, 11)])
    bent_axis = bend(np.vstack([p, axis_pts]), 90, "z", "x", center=(0, 0, 0))[-11:]
    np.testing.assert_allclose(bent_axis[-1], [R, 0.0, p[:, 2].min() + R], atol=1e-12)
    seg = np.linalg.norm(np.diff(bent_axis, axis=0), axis=1).sum()
    assert seg == pytest.approx(L, rel=1e-2)
    np.testing.assert_allclose(bend(p, 0, "z"), p)
    with pytest.raises(ValueError, match="differ"):
        bend(p, 10, "z", "z")


def test_scale_and_displace_and_files(tmp_path):
    p = sphere(subdivisions=1).positions
    np.testing.assert_allclose(scale(p, [1, 2, 3], center=(0, 0, 0)), p * [1, 2, 3])
    with pytest.raises(ValueError):
        scale(p, 0)
    d = np.random.default_rng(0).normal(size=p.shape)
    np.testing.assert_allclose(displace(p, d), p + d)
    np.save(tmp_path / "d.npy", d)
    np.savetxt(tmp_path / "d.txt", d)
    np.savetxt(tmp_path / "d.csv", d, delimiter=",")
    for name in ("d.npy", "d.txt", "d.csv"):
        np.testing.assert_allclose(load_displacement(tmp_path / name, len(p)), d, rtol=1e-15)
    with pytest.raises(FormatError, match=r"d.npy.*\(43, 3\)"):
        load_displacement(tmp_path / "d.npy", 43)
    (tmp_path / "bad.txt").write_text("1 2\n3 4\n")
    with pytest.raises(FormatError, match="bad.txt"):
        load_displacement(tmp_path / "bad.txt", len(p))
    with pytest.raises(FileNotFoundError):
        load_displacement(tmp_path / "none.npy", len(p))


def _check_module():
    spec = importlib.util.spec_from_file_location(
        "check_binding", ROOT / "scripts" / "check_binding.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_before_after_renders(mi):
    """After a 60° twist the moved Gaussians still render like the twisted mesh."""
    from mitremesh.io.camera import Camera, look_at
    from mitremesh.render.gaussians import GaussianRenderer

    cb = _check_module()
    mesh = bar()
    g = bind_gaussians(mesh)
    twisted, h = deform(mesh, g, lambda p: twist(p, 60, "z"))
    cams = [
        Camera(70, 70, 32, 32, 64, 64, look_at(eye, (0.0, 0.0, 0.0)), name=f"side{i}")
        for i, eye in enumerate([(4.0, 1.0, 0.5), (-3.0, 2.0, 2.0)])
    ]
    before_mesh, _ = cb.mesh_renders(mesh, cams, 4)
    after_mesh, _ = cb.mesh_renders(twisted, cams, 4)
    before = [GaussianRenderer(g).render(c, channels=("rgb", "alpha")) for c in cams]
    after = [GaussianRenderer(h).render(c, channels=("rgb", "alpha")) for c in cams]
    for bm, am, bg, ag in zip(before_mesh, after_mesh, before, after):
        assert cb.psnr(am["rgb"], bm["rgb"]) < 30  # the twist changed the image
        m_before, m_after = cb.compare(bm, bg), cb.compare(am, ag)
        assert m_after["coverage"] >= 0.98, m_after
        # the binding's fidelity survives the deformation (this coarse box: ~23 dB) ...
        assert m_after["psnr"] >= max(20.0, m_before["psnr"] - 1.5), (m_before, m_after)
        # ... and the Gaussians did move: left behind they would match much worse
        assert cb.compare(am, bg)["psnr"] < m_after["psnr"] - 3


def test_cli_bind_and_deform(mi, tmp_path, capsys):
    from mitremesh.cli import main
    from mitremesh.io.gaussian_ply import load_gaussians
    from mitremesh.io.meshes import load_mesh, save_mesh

    mesh = bar()
    (tmp_path / "run").mkdir()
    save_mesh(tmp_path / "bar.ply", mesh)
    save_mesh(tmp_path / "run" / "bar.ply", mesh)
    assert (
        main(["bind", "--mesh", str(tmp_path / "bar.ply"), "--out", str(tmp_path / "g.ply")]) == 0
    )
    g = load_gaussians(tmp_path / "g.ply")
    assert g.N == mesh.V
    d = np.random.default_rng(0).normal(scale=0.01, size=(mesh.V, 3))
    np.savetxt(tmp_path / "d.txt", d)
    args = ["deform", "--mesh", str(tmp_path / "bar.ply"), "--gaussians", str(tmp_path / "g.ply"),
            "--displacement", str(tmp_path / "d.txt"), "--twist", "60", "--axis", "z",
            "--renders", str(tmp_path / "renders"), "--views", "1", "--res", "32"]  # fmt: skip
    assert main(args + ["--out", str(tmp_path / "moved")]) == 0
    assert f"writing into {tmp_path / 'moved'}/" in capsys.readouterr().out
    out_mesh = load_mesh(tmp_path / "moved" / "bar.ply")
    out_g = load_gaussians(tmp_path / "moved" / "g.ply")
    loaded = load_mesh(tmp_path / "bar.ply")
    _, expect = deform(loaded, g, lambda p: twist(p + d, 60, "z"))
    np.testing.assert_allclose(out_mesh.positions, twist(loaded.positions + d, 60, "z"), atol=1e-6)
    np.testing.assert_allclose(out_g.means, expect.means, atol=1e-6)
    np.testing.assert_allclose(out_g.scales, expect.scales, rtol=1e-5)
    assert sorted(p.name for p in (tmp_path / "renders").iterdir()) == [
        "after_00.png",
        "before_00.png",
    ]
    # default: a new folder beside the mesh's folder; the inputs' folder gets nothing
    before = sorted(p.name for p in (tmp_path / "run").iterdir())
    assert main(["deform", "--mesh", str(tmp_path / "run" / "bar.ply"), "--scale", "2"]) == 0
    assert f"writing into {tmp_path / 'run_deformed'}/" in capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == before
    moved = load_mesh(tmp_path / "run_deformed" / "bar.ply")
    np.testing.assert_allclose(np.ptp(moved.positions, 0), 2 * np.ptp(loaded.positions, 0), 1e-5)
    # clear errors, exit code 2
    assert main(["deform", "--mesh", str(tmp_path / "bar.ply")]) == 2
    assert "nothing to do" in capsys.readouterr().err
    small = tmp_path / "small.txt"
    np.savetxt(small, d[:5])
    assert main(["deform", "--mesh", str(tmp_path / "bar.ply"), "--displacement", str(small)]) == 2
    assert "small.txt" in capsys.readouterr().err
    other = bind_gaussians(sphere(subdivisions=1))
    from mitremesh.io.gaussian_ply import save_gaussians

    save_gaussians(tmp_path / "other.ply", other)
    bad = [
        "deform",
        "--mesh",
        str(tmp_path / "bar.ply"),
        "--gaussians",
        str(tmp_path / "other.ply"),
        "--twist",
        "5",
    ]
    assert main(bad) == 2
    assert "one-to-one" in capsys.readouterr().err
