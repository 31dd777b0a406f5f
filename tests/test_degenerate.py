"""Never NaN: degenerate faces in meshes, renderer gradients, the optimizer and init meshes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from mitremesh.config import OptimConfig
from mitremesh.geometry import unique_edges
from mitremesh.mesh import Mesh
from mitremesh.optimize.optimizer import AdaptiveOptimizer, init_state
from mitremesh.remesh import collapse_degenerate, degenerate_faces


def icosphere(sub: int) -> Mesh:
    s = trimesh.creation.icosphere(subdivisions=sub, radius=0.5)
    v = np.asarray(s.vertices, np.float64)
    return Mesh(v, np.asarray(s.faces, np.int64), {"color": 0.5 + 0.5 * v})


def inject(mesh: Mesh, rng: np.random.Generator, coincident: int, collinear: int) -> Mesh:
    """Zero-area faces: vertices moved onto a neighbour, or onto the midpoint of an edge."""
    v, f = mesh.positions.copy(), mesh.faces
    for fi in rng.choice(len(f), coincident + collinear, replace=False)[:coincident]:
        v[f[fi, 1]] = v[f[fi, 0]]
    for fi in rng.choice(len(f), collinear, replace=False):
        v[f[fi, 2]] = 0.5 * (v[f[fi, 0]] + v[f[fi, 1]])
    return Mesh(v, f.copy(), {k: a.copy() for k, a in mesh.attrs.items()})


@settings(max_examples=25, deadline=None)
@given(
    sub=st.integers(1, 3),
    coincident=st.integers(0, 6),
    collinear=st.integers(0, 4),
    seed=st.integers(0, 2**31 - 1),
)
def test_collapse_degenerate_leaves_a_closed_manifold_without_zero_area_faces(
    sub, coincident, collinear, seed
):
    mesh = inject(icosphere(sub), np.random.default_rng(seed), coincident, collinear)
    out, left = collapse_degenerate(mesh)
    assert left == 0 and not degenerate_faces(out).any()
    edges, fe = unique_edges(out.faces)
    count = np.bincount(fe.ravel(), minlength=len(edges))
    assert (count == 2).all(), "closed and manifold"
    assert out.V - len(edges) + out.F == 2, "Euler characteristic of the sphere kept"
    assert out.attrs["color"].shape == (out.V, 3) and np.isfinite(out.positions).all()


def test_renderer_gradients_are_finite_with_coincident_vertices(mi):
    from _render_scenes import camera, weights

    from mitremesh.config import RenderConfig
    from mitremesh.render.renderer import MeshRenderer

    mesh = inject(icosphere(3), np.random.default_rng(1), coincident=12, collinear=6)
    # The 0/0 rows come from silhouette samples next to the coincident vertices; with
    # independent silhouette samples these seeds meet them (3 of 30 calls did), the
    # stratified default happened to meet none in 30 calls.
    cfg = RenderConfig(spp_silhouette=1, silhouette_sampling="independent")
    r = MeshRenderer([camera(48)], cfg)
    w = weights(48)
    r.set_mesh(mesh.positions, mesh.faces, mesh.attrs["color"])
    for seed in range(3):
        out = r.render(0, seed=seed)
        assert all(np.isfinite(a).all() for a in out.values())
        r.backward(0, w, seed=seed)
    g_pos, g_col = r.gradients()
    assert np.isfinite(g_pos).all() and np.isfinite(g_col).all()
    assert np.abs(g_pos).sum() > 0 and np.abs(g_col).sum() > 0
    assert r.scene.nonfinite_rows[0] > 0, "the 0/0 rows were met and dropped"


def test_optimizer_never_lets_a_nonfinite_gradient_into_its_state(caplog):
    from mitremesh.geometry import uniform_laplacian

    mesh = icosphere(1)
    init_state(mesh, 0.1)
    opt = AdaptiveOptimizer(OptimConfig())
    lap = uniform_laplacian(mesh.V, mesh.faces)
    rng = np.random.default_rng(0)
    for step in range(4):
        g = rng.normal(size=(mesh.V, 3))
        g[step] = np.nan
        g[step + 5, 1] = np.inf
        opt.advance()
        opt.step_positions(mesh, g, lap)
        opt.step_colors(mesh, g)
    for name in ("m1", "m2", "nu", "c_m1", "c_m2", "color"):
        assert np.isfinite(mesh.attrs[name]).all(), name
    assert np.isfinite(mesh.positions).all()
    assert opt.dropped == {"positions": 8, "colors": 8}
    assert sum("not finite" in r.message for r in caplog.records) == 1, "warned once"


@pytest.mark.slow
def test_refine_runs_on_every_kind_of_init_mesh(mi, tmp_path):
    """Visual hull, depth TSDF at two resolutions and Gaussians on a generated scene: the
    init meshes carry no zero-area faces and a few refine steps stay finite."""
    from mitremesh import config
    from mitremesh.config import InitConfig
    from mitremesh.gaussians.binding import bind_gaussians
    from mitremesh.init import initial_mesh
    from mitremesh.io.gaussian_ply import save_gaussians
    from mitremesh.io.meshes import load_mesh
    from mitremesh.optimize.refine import refine
    from mitremesh.pipeline import load_capture
    from mitremesh.render.renderer import MeshRenderer
    from mitremesh.scenegen import SceneConfig, make_scene

    meta = make_scene("bumpy", tmp_path / "s", SceneConfig(views=12, resolution=48, spp=2))
    cap = load_capture(tmp_path / "s")
    gt = load_mesh(tmp_path / "s" / meta["gt_mesh"])
    renderer = MeshRenderer([v.camera for v in cap.views])
    renderer.set_mesh(gt.positions, gt.faces, gt.attrs["color"], requires_grad=False)
    depth = tmp_path / "depth"
    depth.mkdir()
    for i in cap.train_ids:
        np.save(depth / f"{cap.views[i].name}.npy", renderer.render(i, ("depth",))["depth"])
    save_gaussians(tmp_path / "g.ply", bind_gaussians(gt))
    inits = {
        "visual_hull": initial_mesh(cap, "visual_hull", cfg=InitConfig(voxel_size=1 / 48)),
        "depth_32": initial_mesh(cap, "depth", depth_dir=depth, cfg=InitConfig(voxel_size=1 / 32)),
        "depth_64": initial_mesh(cap, "depth", depth_dir=depth, cfg=InitConfig(voxel_size=1 / 64)),
        "gaussians": initial_mesh(
            cap, "gaussians", gaussians_path=tmp_path / "g.ply", cfg=InitConfig(voxel_size=1 / 48)
        ),
    }
    cfg = config.preset("fast")
    cfg.iterations = 4
    cfg.remesh_every = 2
    for name, mesh in inits.items():
        assert not degenerate_faces(mesh).any(), name
        res = refine(cap, mesh, cfg, progress=False, renderer=renderer)
        assert np.isfinite(res.mesh.positions).all(), name
        assert np.isfinite(res.mesh.attrs["color"]).all(), name
        assert res.stats["nonfinite_gradient_rows"]["optimizer_positions"] == 0, name
