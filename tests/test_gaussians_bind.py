"""Vertex-Gaussian binding (DESIGN §9): frames, scales, appearance, file, render check."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from mitremesh.gaussians import bind_gaussians, vertex_frames
from mitremesh.geometry import vertex_normals
from mitremesh.io.gaussian_ply import SH_C0, load_gaussians, quat_to_matrix, save_gaussians
from mitremesh.mesh import Mesh

ROOT = Path(__file__).resolve().parents[1]


def bumpy_sphere(subdivisions: int = 3, seed: int = 0) -> Mesh:
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    p = np.asarray(s.vertices) * (
        1 + 0.05 * np.random.default_rng(seed).standard_normal((len(s.vertices), 1))
    )
    color = 0.5 + 0.4 * np.sin(3 * p)
    return Mesh(p, np.asarray(s.faces), {"color": color})


def reference_frames(positions, faces):
    """Slow per-vertex loop: the longest projected incident edge and the mean projection."""
    normals = vertex_normals(positions, faces)
    nbrs = [set() for _ in positions]
    for a, b, c in faces:
        for u, v in ((a, b), (b, c), (c, a)):
            nbrs[u].add(v)
            nbrs[v].add(u)
    out = []
    for i, n in enumerate(normals):
        best, lengths = None, []
        for j in sorted(nbrs[i]):
            e = positions[j] - positions[i]
            pr = e - e.dot(n) * n
            lengths.append(np.linalg.norm(pr))
            if best is None or lengths[-1] > np.linalg.norm(best):
                best = pr
        out.append((n, best / np.linalg.norm(best), np.linalg.norm(best), np.mean(lengths)))
    return out


def test_frames_match_slow_reference():
    mesh = bumpy_sphere()
    fr = vertex_frames(mesh.positions, mesh.faces)
    ref = reference_frames(mesh.positions, mesh.faces)
    R = fr.rotations
    np.testing.assert_allclose(
        R.transpose(0, 2, 1) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    for i, (n, t, s2, s3) in enumerate(ref):
        np.testing.assert_allclose(R[i, :, 0], n, atol=1e-12)
        np.testing.assert_allclose(R[i, :, 1], t, atol=1e-12)
        np.testing.assert_allclose(R[i, :, 2], np.cross(n, t), atol=1e-12)
        assert fr.s2[i] == pytest.approx(s2, rel=1e-12) and fr.s3[i] == pytest.approx(s3, rel=1e-12)


def test_bind_gaussians_layout():
    mesh = bumpy_sphere()
    mesh.set_attr("base_color", np.full((mesh.V, 3), 0.3))
    mesh.set_attr("roughness", np.full(mesh.V, 0.7))
    mesh.set_attr("m2", np.ones(mesh.V))  # optimizer state is not exported
    g = bind_gaussians(mesh)
    fr = vertex_frames(mesh.positions, mesh.faces)
    assert g.N == mesh.V
    np.testing.assert_array_equal(g.means, mesh.positions)
    np.testing.assert_allclose(quat_to_matrix(g.quats), fr.rotations, atol=1e-12)
    np.testing.assert_allclose(g.scales, 0.5 * np.stack([0.1 * fr.s3, fr.s2, fr.s3], 1), rtol=1e-12)
    np.testing.assert_allclose(g.opacities, 0.9)
    assert g.sh.shape == (mesh.V, 16, 3) and not g.sh[:, 1:].any()
    np.testing.assert_allclose(g.colors, mesh.colors, atol=1e-12)
    np.testing.assert_allclose(g.sh[:, 0], (mesh.colors - 0.5) / SH_C0)
    assert sorted(g.extra) == ["base_color", "roughness"]
    # DESIGN's literal convention: s1 = (s2 + s3) / 2 on the normal, edge lengths as sigmas
    lit = bind_gaussians(mesh, normal_scale="mean", scale_factor=1.0, sh_degree=0)
    np.testing.assert_allclose(lit.scales, np.stack([(fr.s2 + fr.s3) / 2, fr.s2, fr.s3], 1))
    assert lit.sh.shape == (mesh.V, 1, 3)
    assert (g.scales[:, 1] >= g.scales[:, 2]).all()  # s2 is the longest projection


def test_unreferenced_vertex_and_no_colour():
    mesh = bumpy_sphere(subdivisions=1)
    p = np.vstack([mesh.positions, [[5.0, 5.0, 5.0]]])
    g = bind_gaussians(Mesh(p, mesh.faces))
    assert g.N == len(p)
    assert g.opacities[-1] == 0 and (g.opacities[:-1] == 0.9).all()
    np.testing.assert_allclose(g.colors, 0.5)
    assert np.isfinite(g.scales).all() and (g.scales > 0).all()
    np.testing.assert_allclose(np.linalg.norm(g.quats, axis=1), 1.0)


def test_bad_arguments():
    mesh = bumpy_sphere(subdivisions=1)
    for kw in (
        {"opacity": 1.5},
        {"normal_scale": "thin"},
        {"normal_scale": -1.0},
        {"scale_factor": 0},
        {"sh_degree": -1},
    ):
        with pytest.raises(ValueError):
            bind_gaussians(mesh, **kw)


def test_bound_file_opens_in_mitsuba(mi, tmp_path):
    mesh = bumpy_sphere()
    mesh.set_attr("roughness", np.full(mesh.V, 0.25))
    g = bind_gaussians(mesh)
    p = tmp_path / "g.ply"
    save_gaussians(p, g)
    h = load_gaussians(p)
    np.testing.assert_allclose(h.extra["roughness"], 0.25)
    np.testing.assert_allclose(h.normals, g.normals, atol=1e-7)
    save_gaussians(
        tmp_path / "plain.ply", g.__class__(g.means, g.scales, g.quats, g.opacities, g.sh)
    )
    shape = mi.load_dict({"type": "ellipsoids", "filename": str(tmp_path / "plain.ply")})
    assert shape.primitive_count() == mesh.V


def test_check_binding_script_on_a_sphere(mi):
    """Bound Gaussians render like the mesh: PSNR and coverage of issue 7, and the chosen
    normal-axis convention beats s1-on-the-normal."""
    cmd = [sys.executable, str(ROOT / "scripts" / "check_binding.py"), "--sphere", "--views", "2",
           "--res", "96", "--spp", "4", "--normal-scale", "mean", "0.1"]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(r.stdout)
    mean, thin = (x["mean"] for x in res["results"])
    assert thin["psnr"] >= 25 and thin["psnr_inside"] >= 30
    assert thin["coverage"] >= 0.98 and thin["coverage_05"] == 1.0
    assert thin["psnr"] > mean["psnr"] + 5 and thin["leak"] < mean["leak"]
