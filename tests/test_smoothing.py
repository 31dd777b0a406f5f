"""(I + λL)⁻¹ step smoothing and the scale invariance of a refinement run."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.linalg as sla
import trimesh

from mitremesh.optimize.smoothing import LaplacianSmoother


def _sphere(sub: int = 3):
    s = trimesh.creation.icosphere(subdivisions=sub)
    return np.asarray(s.vertices), np.asarray(s.faces, np.int64)


@pytest.mark.parametrize("lam", [0.0, 1.0, 30.0])
def test_smoother_solves_the_system_and_keeps_constant_fields(lam):
    v, f = _sphere()
    sm = LaplacianSmoother(len(v), f, lam, tol=1e-8, maxiter=500, dtype=np.float64)
    b = np.random.default_rng(0).normal(size=(len(v), 3))
    x = sm.solve(b)
    ref = np.stack([sla.spsolve(sm.matrix.tocsc(), b[:, k]) for k in range(3)], axis=1)
    np.testing.assert_allclose(x, ref, atol=1e-6 * np.abs(ref).max())
    const = np.tile([1.0, -2.0, 0.5], (len(v), 1))
    np.testing.assert_allclose(sm.solve(const), const, rtol=1e-9)
    if lam > 0:  # high frequencies are damped
        assert np.linalg.norm(x) < 0.5 * np.linalg.norm(b)


def test_default_float32_solve_is_close_to_the_exact_one():
    v, f = _sphere(4)
    b = np.random.default_rng(1).normal(size=(len(v), 3)) + np.sin(3 * v)
    sm = LaplacianSmoother(len(v), f, 10.0)
    x = sm.solve(b)
    assert x.dtype == np.float64 and x.shape == b.shape
    ref = np.stack([sla.spsolve(sm.matrix.tocsc(), b[:, k]) for k in range(3)], axis=1)
    assert np.linalg.norm(x - ref) < 0.05 * np.linalg.norm(ref)
    assert 0 < sm.iterations < sm.maxiter


def test_with_diagonal_equals_the_sparse_sum_with_sorted_rows():
    """The sort-free assembly the smoother and the Laplacian use: same matrix as scipy's
    diags + pattern, rows sorted; the smoother's system is I + lam (D - W)."""
    import scipy.sparse as sp

    from mitremesh.geometry import adjacency, csr_rows, vertex_normals, with_diagonal

    s = trimesh.creation.icosphere(subdivisions=2)
    v, f = np.asarray(s.vertices), np.asarray(s.faces)
    adj = adjacency(len(v), f)
    rng = np.random.default_rng(0)
    vals, diag = rng.normal(size=adj.nnz), rng.normal(size=len(v))
    m = with_diagonal(adj, vals, diag)
    ref = (sp.diags(diag) + sp.csr_matrix((vals, adj.indices, adj.indptr))).tocsr()
    assert abs(m - ref).max() == 0
    srt = m.sorted_indices()
    assert np.array_equal(srt.indices, m.indices) and m.has_sorted_indices
    sm = LaplacianSmoother(len(v), f, 3.0, normals=vertex_normals(v, f))
    w = (
        np.clip(
            np.einsum("ij,ij->i", *(vertex_normals(v, f)[i] for i in (csr_rows(adj), adj.indices))),
            0,
            1,
        )
        ** 4
    )
    lw = sp.diags(np.bincount(csr_rows(adj), weights=w)) - sp.csr_matrix(
        (w, adj.indices, adj.indptr)
    )
    assert abs(sm.matrix - (sp.identity(len(v)) + 3.0 * lw)).max() < 1e-12


def test_smoother_rejects_negative_lambda():
    v, f = _sphere(1)
    with pytest.raises(ValueError, match="lam"):
        LaplacianSmoother(len(v), f, -1.0)


def _scaled(cap, mesh, s: float):
    """The same capture and mesh in world units × s."""
    from mitremesh.io.capture import Capture, View
    from mitremesh.mesh import Mesh

    views = [View(v.name, v.camera.in_units(s), v.image, v.mask) for v in cap.views]
    out = Capture(views, list(cap.train_ids), list(cap.test_ids), cap.root, dict(cap.meta))
    return out, Mesh(mesh.positions * s, mesh.faces.copy(), dict(mesh.attrs))


def test_the_first_steps_are_scale_equivariant(tmp_path):
    """Two deterministic steps in world units × 0.1 and × 10 move every vertex as the × 1
    run does, scaled: mean difference < 1 % of the mean motion (measured 0.3 % and 0.1 %,
    ray offsets and float rounding; a Laplacian weight growing with size², the old
    behaviour, gives 2 % and 100 %). Later steps part like runs with different seeds."""
    from mitremesh import config
    from mitremesh.io.meshes import load_mesh
    from mitremesh.optimize.refine import refine
    from mitremesh.pipeline import load_capture
    from mitremesh.scenegen import SceneConfig, make_scene

    meta = make_scene("band", tmp_path, SceneConfig(views=16, resolution=48, spp=2))
    cap0 = load_capture(tmp_path)
    init0 = load_mesh(tmp_path / meta["init_mesh"])
    moved = {}
    for s in (1.0, 0.1, 10.0):
        cap, init = _scaled(cap0, init0, s)
        cfg = config.preset("fast")
        cfg.iterations, cfg.deterministic = 2, True
        res = refine(cap, init, cfg, progress=False)
        assert res.mesh.V == init0.V  # no remesh within two steps
        moved[s] = res.mesh.positions / s - init0.positions
    motion = np.linalg.norm(moved[1.0], axis=1).mean()
    assert motion > 1e-4 * np.linalg.norm(np.ptp(init0.positions, axis=0))
    for s in (0.1, 10.0):
        diff = np.linalg.norm(moved[s] - moved[1.0], axis=1).mean()
        assert diff < 0.01 * motion, (s, diff / motion)


@pytest.mark.slow
def test_refine_is_scale_invariant(mi, tmp_path):
    """World units × 0.1 and × 10: the same relative Chamfer distance and masked PSNR."""
    from mitremesh import config
    from mitremesh.io.meshes import load_mesh
    from mitremesh.metrics import chamfer
    from mitremesh.optimize.refine import refine
    from mitremesh.optimize.report import render_metrics
    from mitremesh.pipeline import load_capture
    from mitremesh.render.renderer import MeshRenderer
    from mitremesh.scenegen import SceneConfig, make_scene

    meta = make_scene("band", tmp_path, SceneConfig(views=16, resolution=48, spp=2))
    cap0 = load_capture(tmp_path)
    init0 = load_mesh(tmp_path / meta["init_mesh"])
    gt0 = load_mesh(tmp_path / meta["gt_mesh"])
    rows = {}
    for s in (0.1, 1.0, 10.0):
        cap, init = _scaled(cap0, init0, s)
        _, gt = _scaled(cap0, gt0, s)
        renderer = MeshRenderer([v.camera for v in cap.views])
        cds, psnrs = [], []
        for seed in (0, 1, 2):  # three runs per scale: remeshing makes single runs chaotic
            cfg = config.preset("fast")
            cfg.iterations, cfg.deterministic, cfg.seed = 60, True, seed
            res = refine(cap, init, cfg, progress=False, renderer=renderer)
            m, _ = render_metrics(renderer, cap, res.mesh.with_attrs(["color"]), cap.test_ids)
            cds.append(chamfer(res.mesh, gt)["mean"] / s)
            psnrs.append(m["psnr_masked"])
        rows[s] = (float(np.mean(cds)), float(np.mean(psnrs)), [round(c, 6) for c in cds])
    cd1, p1, _ = rows[1.0]
    assert cd1 < 0.8 * chamfer(init0, gt0)["mean"], "the runs improve the mesh"
    for s in (0.1, 10.0):
        assert abs(rows[s][0] / cd1 - 1) < 0.05, rows
        assert abs(rows[s][1] - p1) < 0.3, rows


def _far_side_motion(floor: float) -> tuple[float, float]:
    """Mean motion of the deep unseen cap (z < -0.9) relative to the seen part, and the
    seen part's mean motion, after 10 steps with a gradient only where z > -0.6."""
    from mitremesh.config import OptimConfig
    from mitremesh.geometry import uniform_laplacian
    from mitremesh.mesh import Mesh
    from mitremesh.optimize.optimizer import AdaptiveOptimizer, init_state

    v, f = _sphere(4)
    mesh = Mesh(v.copy(), f, {"color": np.full((len(v), 3), 0.5)})
    init_state(mesh, ref_len=0.05)
    opt = AdaptiveOptimizer(OptimConfig(smooth_gradient=True, step_floor=floor, lr_ramp=1))
    sm = LaplacianSmoother(len(v), f, 10.0)
    lap = uniform_laplacian(len(v), f)
    seen, deep = v[:, 2] > -0.6, v[:, 2] < -0.9
    grad = np.where(seen[:, None], -v, 0.0)  # pushes the seen part outward
    for _ in range(10):
        opt.advance()
        opt.step_positions(mesh, grad, lap, sm)
    moved = np.linalg.norm(mesh.positions - v, axis=1)
    return moved[deep].mean() / moved[seen].mean(), moved[seen].mean()


def test_step_floor_keeps_the_smoothed_gradients_leak_from_becoming_full_steps():
    """Smoothing the gradient leaks a share of it to the unseen cap; the plain per-vertex
    normalization turns that share into large steps there, the floor keeps them small."""
    plain, seen_plain = _far_side_motion(0.0)
    floored, seen_floored = _far_side_motion(0.05)
    assert plain > 0.4  # without the floor the deep cap moves almost half as far
    assert floored < 0.75 * plain
    assert seen_floored > 0.9 * seen_plain  # where the gradient is, nothing changes much


def test_harmonic_extension_interpolates_the_seen_steps():
    """Free vertices take a smooth interpolation of their seen neighbours' steps: seen rows
    unchanged, a rigid translation carried over exactly, values inside the boundary's range
    (discrete maximum principle), a region with no seen vertex held still."""
    from mitremesh.optimize.smoothing import HarmonicExtension

    v, f = _sphere(3)
    free = v[:, 2] > 0.3  # a cap no view sees
    ext = HarmonicExtension(len(v), f, free)
    rng = np.random.default_rng(0)
    step = rng.normal(size=(len(v), 3))
    out = ext(step)
    np.testing.assert_array_equal(out[~free], step[~free])
    assert not np.allclose(out[free], step[free])
    lo, hi = step[~free].min(axis=0), step[~free].max(axis=0)
    assert np.all(out[free] >= lo - 1e-9) and np.all(out[free] <= hi + 1e-9)
    shift = np.tile([0.1, -0.2, 0.3], (len(v), 1))
    np.testing.assert_allclose(ext(shift), shift, rtol=1e-5)
    # the free vertices' values satisfy the graph Laplace equation
    from mitremesh.geometry import adjacency

    a = adjacency(len(v), f)
    deg = np.asarray(a.sum(axis=1)).ravel()
    residual = deg[free, None] * out[free] - (a @ out)[free]
    assert np.abs(residual).max() < 1e-4 * np.abs(out).max()
    # a second sphere with no seen vertex: its steps are zero
    f2 = np.concatenate([f, f + len(v)])
    free2 = np.concatenate([free, np.ones(len(v), bool)])
    out2 = HarmonicExtension(2 * len(v), f2, free2)(np.concatenate([step, step]))
    np.testing.assert_allclose(out2[: len(v)], out, atol=1e-9)
    assert np.abs(out2[len(v) :]).max() < 1e-4
    with pytest.raises(ValueError, match="free"):
        HarmonicExtension(len(v), f, free[:-1])


@pytest.mark.parametrize("rows", [1, 3])
def test_threaded_row_products_equal_the_plain_products_bit_for_bit(rows):
    """The products of the numpy reference regularizers: above THREADED_NNZ they run in
    row blocks on the thread pool, and every entry is still the same scipy product."""
    import scipy.sparse as sp

    from mitremesh.geometry import THREADED_NNZ, row_products

    rng = np.random.default_rng(0)
    n = THREADED_NNZ // 4
    i, j = rng.integers(0, n, 8 * n), rng.integers(0, n, 8 * n)
    for dtype in (np.float32, np.float64):
        a = sp.csr_matrix((rng.random(8 * n).astype(dtype), (i, j)), shape=(n, n))
        assert a.nnz >= THREADED_NNZ
        x = rng.random((rows, n)).astype(np.float32)
        for m in (a, a.T.tocsr(), a.tocsc()):  # cached blocks per matrix; CSC per row
            ref = np.stack([m @ r for r in x])
            got = row_products(m, x)
            assert got.dtype == ref.dtype and np.array_equal(got, ref)
            assert np.array_equal(row_products(m, x), ref)  # again, from the cached blocks
