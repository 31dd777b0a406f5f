"""MeshRenderer API: channels, camera conventions, visibility helpers, sizes, errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from _render_scenes import camera, sphere, weights

from mitremesh.config import RenderConfig
from mitremesh.io.camera import Camera
from mitremesh.render.raycast import MeshRaycaster
from mitremesh.render.renderer import MeshRenderer
from mitremesh.render.scene import (
    NO_FACE,
    SINK_DISTANCE,
    bucket_capacity,
    choose_capacity,
    pad_mesh,
    silhouette_edge_table,
)

RES = 32


def _front_camera(res=RES, z=-3.0) -> Camera:
    """OpenCV camera at (0, 0, z) looking down +z."""
    c2w = np.eye(4)
    c2w[2, 3] = z
    f = 0.5 * res / np.tan(np.radians(20))
    return Camera(f, f, res / 2 + 0.3, res / 2 - 0.2, res, res, c2w, 0.1, 10.0)


def _close(a, b, atol):
    a = np.asarray(a)
    np.testing.assert_allclose(a, np.broadcast_to(b, a.shape), atol=atol)


def _quad(z=0.0, s=0.4, shift=(0.05, -0.03)):
    v = np.array([[-s, -s, z], [s, -s, z], [s, s, z], [-s, s, z]], float)
    v[:, :2] += shift
    return v, np.array([[0, 1, 2], [0, 2, 3]]), np.tile([0.2, 0.5, 0.9], (4, 1))


@pytest.fixture(scope="module")
def quad_renderer():
    r = MeshRenderer([_front_camera()], RenderConfig(spp=64, background=(1.0, 0.0, 0.5)))
    r.set_mesh(*_quad())
    return r


def test_channels_shapes_and_values(quad_renderer):
    out = quad_renderer.render(0)
    assert set(out) == {"rgb", "depth", "normal", "alpha"}
    assert out["rgb"].shape == (RES, RES, 3) and out["normal"].shape == (RES, RES, 3)
    assert out["depth"].shape == (RES, RES) and out["alpha"].shape == (RES, RES)
    assert all(a.dtype == np.float32 for a in out.values())
    full = out["alpha"] == 1.0
    empty = out["alpha"] == 0.0
    assert full.sum() > 50 and empty.sum() > 50
    _close(out["rgb"][full], [0.2, 0.5, 0.9], 1e-6)
    _close(out["rgb"][empty], [1.0, 0.0, 0.5], 1e-6)
    np.testing.assert_allclose(out["depth"][full], 3.0, rtol=1e-5)  # camera-space z
    assert (out["depth"][empty] == 0).all() and (out["normal"][empty] == 0).all()
    # the quad's winding gives +z normals; two-sided: the camera sees its back
    np.testing.assert_allclose(np.abs(out["normal"][full][:, 2]), 1.0, atol=1e-5)
    sub = quad_renderer.render(0, channels=("alpha",))
    assert set(sub) == {"alpha"}
    with pytest.raises(ValueError, match="unknown channel"):
        quad_renderer.render(0, channels=("colour",))


def test_coverage_matches_camera_projection(quad_renderer):
    """Pixel coverage equals the exact area of the projected quad in each pixel."""
    cam = quad_renderer.cameras[0]
    uv, _ = cam.project(_quad()[0])
    (u0, v0), (u1, v1) = uv.min(0), uv.max(0)
    x = np.arange(RES)
    cov_x = np.clip(np.minimum(x + 1, u1) - np.maximum(x, u0), 0, 1)
    cov_y = np.clip(np.minimum(x + 1, v1) - np.maximum(x, v0), 0, 1)
    exact = cov_y[:, None] * cov_x[None, :]
    alpha = quad_renderer.render(0, channels=("alpha",), spp=1024)["alpha"]
    assert np.abs(alpha - exact).max() < 0.1
    assert abs(alpha.sum() - exact.sum()) < 0.01 * exact.sum()


def test_triangle_ids_and_barycentrics_reproduce_pixel_centres(quad_renderer):
    cam = quad_renderer.cameras[0]
    v, f, _ = _quad()
    ids, bary = quad_renderer.triangle_ids(0)
    assert ids.shape == (RES, RES) and bary.shape == (RES, RES, 2)
    hit = ids >= 0
    assert set(np.unique(ids[hit])) == {0, 1} and (ids[~hit] == -1).all()
    b = np.concatenate([1 - bary[hit].sum(-1, keepdims=True), bary[hit]], -1)  # (N, 3)
    p = np.einsum("nk,nkc->nc", b, v[f[ids[hit]]])
    uv, _ = cam.project(p)
    jj, ii = np.nonzero(hit)
    np.testing.assert_allclose(uv, np.stack([ii + 0.5, jj + 0.5], -1), atol=2e-3)


def _visibility_reference(v, f, cam, eps=1e-3):
    """Brute force: Moeller-Trumbore of every camera->vertex segment against every face."""
    o = cam.center
    d = v - o  # (V, 3)
    dist = np.linalg.norm(d, axis=1)
    d = d / dist[:, None]
    tri = v[f]  # (F, 3, 3)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    pv = np.cross(d[:, None], e2[None])  # (V, F, 3)
    det = (e1[None] * pv).sum(-1)
    det = np.where(np.abs(det) < 1e-12, 1e-12, det)
    tv = o - tri[:, 0]  # (F, 3)
    u = (tv[None] * pv).sum(-1) / det
    qv = np.cross(tv, e1)  # (F, 3)
    w = (qv[None] * d[:, None]).sum(-1) / det
    t = (e2 * qv).sum(-1)[None] / det
    hit = (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 0) & (t < dist[:, None] * (1 - eps))
    uv, z = cam.project(v)
    inside = (z > cam.near) & (uv >= 0).all(1) & (uv[:, 0] < cam.width) & (uv[:, 1] < cam.height)
    return inside & ~hit.any(1)


def test_visibility_matches_brute_force_reference():
    v, f, c = sphere(3)
    cam = camera(RES)
    r = MeshRenderer([cam], RenderConfig(spp=1))
    r.set_mesh(v, f, c)
    vis = r.visibility(0)
    assert vis.shape == (len(v),) and vis.dtype == bool
    ref = _visibility_reference(v, f, cam)
    assert 0.3 * len(v) < ref.sum() < 0.7 * len(v)
    assert (vis != ref).sum() <= 2  # float32 BVH vs float64 reference at grazing vertices
    # a camera that looks away sees nothing
    away = dataclasses.replace(cam, c2w=cam.c2w @ np.diag([-1.0, 1, -1, 1]))
    r2 = MeshRenderer([away], RenderConfig(spp=1))
    r2.set_mesh(v, f, c)
    assert not r2.visibility(0).any()


def test_size_changes_in_place_match_a_fresh_renderer():
    cam = camera(RES)
    r = MeshRenderer([cam], RenderConfig(spp=4))
    big = sphere(4)
    small = sphere(2)
    r.set_mesh(*big)
    cap_big = (r.scene.vertex_capacity, r.scene.face_capacity)
    r.render(0)
    r.set_mesh(*small)
    assert (r.scene.vertex_capacity, r.scene.face_capacity) != cap_big
    fresh = MeshRenderer([cam], RenderConfig(spp=4))
    fresh.set_mesh(*small)
    a, b = r.render(0, seed=3), fresh.render(0, seed=3)
    for k in a:
        np.testing.assert_allclose(a[k], b[k], atol=1e-5)
    assert r.triangle_ids(0)[0].max() < len(small[1])


def test_capacity_buckets():
    assert choose_capacity(1000, None, 1.25) == 1024
    k = choose_capacity(5000, None, 1.25)
    assert k >= 5000 and k % 256 == 0
    assert choose_capacity(4900, k, 1.25) == k  # hysteresis: stays in the bucket
    big = choose_capacity(5000, None, 1.25)
    assert choose_capacity(100, big, 1.25) == bucket_capacity(0, 1.25)
    assert choose_capacity(4900, k, 1.0) == 4900  # growth 1: no padding
    pos, fac, col = pad_mesh(np.ones((3, 3)), np.array([[0, 1, 2]]), np.ones((3, 3)), 8, 4)
    assert pos.shape == (24,) and fac.reshape(-1, 3)[1:].tolist() == [[7, 7, 7]] * 3
    with pytest.raises(ValueError, match="too small"):
        pad_mesh(np.ones((3, 3)), np.array([[0, 1, 2]]), np.ones((3, 3)), 3, 1)
    with pytest.raises(ValueError, match="too small"):  # no padding face for the sink
        pad_mesh(np.ones((3, 3)), np.array([[0, 1, 2]]), np.ones((3, 3)), 4, 1)


def test_sink_vertex_lies_far_outside_and_padding_keeps_the_hits():
    v, f, c = sphere(3)
    pos, fac, _ = pad_mesh(v, f, c, len(v) + 5, len(f) + 7)
    pos, fac = pos.reshape(-1, 3), fac.reshape(-1, 3)
    diag = np.linalg.norm(v.max(0) - v.min(0))
    assert np.all(pos[-1] - v.max(0) >= 0.99 * SINK_DISTANCE * diag)
    np.testing.assert_array_equal(
        pos[len(v) : -1], np.broadcast_to(v[0].astype(np.float32), (4, 3))
    )
    assert (fac[len(f) :] == len(pos) - 1).all()
    # the renderer's padded BVH (sink included) gives the hits of an unpadded Embree scene
    cam = camera(48)
    r = MeshRenderer([cam], RenderConfig(spp=1))
    r.set_mesh(v, f, c)
    prim, bary = r.triangle_ids(0)
    prim_ref, bary_ref, _ = MeshRaycaster(v, f).pixel_hits(cam)
    assert (prim >= 0).sum() > 0.1 * prim.size
    assert (prim != prim_ref).mean() < 0.002  # ties on shared edges only
    same = prim == prim_ref
    np.testing.assert_allclose(bary[same], bary_ref[same], atol=1e-4)  # float32 rays


def test_sink_halves_the_bvh_rebuild():
    """Embree's spatial-split searches are what the sink removes (scene.py docstring); if a
    Mitsuba/Embree update stops honouring that, this fails and the docstring is stale."""
    import time

    import drjit as dr

    from mitremesh import backend
    from mitremesh.render.scene import to_drjit

    mi = backend.ensure()
    v, f, c = sphere(5)  # 20k faces
    fac = np.vstack([f, [[len(v)] * 3]]).astype(np.uint32)

    def rebuild_seconds(sink) -> float:
        mesh = mi.Mesh("m", len(v) + 1, len(fac), has_vertex_normals=True)
        params = mi.traverse(mesh)
        params["faces"] = to_drjit(mi.UInt32, fac, np.uint32)
        pos = np.vstack([v, sink]).astype(np.float32)
        params["vertex_positions"] = to_drjit(mi.Float, pos, np.float32)
        params.update()
        sp = mi.traverse(mi.load_dict({"type": "scene", "m": mesh}))
        times = []
        for i in range(5):
            x = to_drjit(mi.Float, pos * (1.0 + 1e-6 * i), np.float32)
            dr.eval(x)
            dr.sync_thread()
            t = time.perf_counter()
            sp["m.vertex_positions"] = x
            sp.update()
            times.append(time.perf_counter() - t)
        return float(np.median(times))

    diag = np.linalg.norm(v.max(0) - v.min(0))
    near = rebuild_seconds(v[0])
    far = rebuild_seconds(v.max(0) + SINK_DISTANCE * diag)
    assert far < 0.75 * near, (far, near)


def test_silhouette_edge_table():
    v, f, _ = _quad()
    t = silhouette_edge_table(f).astype(np.int64)
    assert t.shape == (5, 5)
    assert (t[3] == NO_FACE).sum() == 4  # the diagonal is the only interior edge
    for v0, v1, o0, o1, dedge in t.T:
        face, corner = divmod(int(dedge), 3)
        assert tuple(np.roll(f[face], -corner)) == (v0, v1, o0)
        if o1 != NO_FACE:
            rot = [tuple(np.roll(x, k)) for x in f for k in range(3)]
            assert (v1, v0, o1) in rot


def test_no_kernel_recompiles_after_warm_up():
    """Size changes inside the visited capacity buckets compile nothing (kernel history)."""
    import drjit as dr

    cams = [camera(RES), camera(RES, eye=(2.0, 0.5, 2.0))]
    r = MeshRenderer(cams, RenderConfig(spp=2, spp_silhouette=2))
    w = weights(RES)
    rng = np.random.default_rng(0)
    v0, f0, c0 = sphere(3)

    def mesh():
        keep = rng.random(len(f0)) > rng.uniform(0, 0.08)
        f = f0[keep]
        used = np.unique(f)
        remap = np.full(len(v0), -1)
        remap[used] = np.arange(len(used))
        return v0[used] * rng.uniform(0.95, 1.05), remap[f], c0[used]

    def step(m, it):
        r.set_mesh(*m)
        for view in range(2):
            r.render(view, seed=it)
            r.backward(view, w, seed=it)
        r.gradients()
        r.visibility(it % 2)
        r.triangle_ids(it % 2)

    for it in range(6):
        step(mesh(), it)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()
        sizes = set()
        for it in range(8):
            m = mesh()
            sizes.add(len(m[1]))
            step(m, 10 + it)
        hist = dr.kernel_history()
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    jit = [k for k in hist if k["type"] == dr.KernelType.JIT]
    assert len(sizes) > 4 and len(jit) > 50
    new = [k for k in jit if not k["cache_hit"] or k["cache_disk"]]
    assert not new, f"{len(new)} kernels compiled after warm-up"


def test_consecutive_updates_recompute_the_normals():
    """Each update renders the normals of its own positions (the mesh renders with a
    detached normals leaf, which must not stop Mitsuba from recomputing them)."""
    v, f, c = sphere(3)
    sheared = v + np.stack([v[:, 1], 0 * v[:, 1], 0 * v[:, 1]], axis=1)
    r = MeshRenderer([camera(RES)], RenderConfig(spp=4))
    fresh = MeshRenderer([camera(RES)], RenderConfig(spp=4))
    for grad in (True, False, True):
        r.set_mesh(v, f, c, requires_grad=grad)
        r.set_mesh(sheared, f, c, requires_grad=grad)
        fresh.set_mesh(sheared, f, c, requires_grad=grad)
        a, b = r.render(0, ("normal",), seed=1), fresh.render(0, ("normal",), seed=1)
        np.testing.assert_allclose(a["normal"], b["normal"], atol=1e-6)


def test_several_views_per_update_accumulate_like_separate_updates():
    """The graph from positions to vertex normals survives one view's backward pass."""
    v, f, c = sphere(2)
    cams = [camera(RES), camera(RES, eye=(2.0, 0.5, 2.0))]
    r = MeshRenderer(cams, RenderConfig(spp=4, spp_silhouette=4))
    w = weights(RES)
    r.set_mesh(v, f, c)
    for view in (0, 1):
        r.render(view, seed=view)
        r.backward(view, w, seed=view)
    g_v, g_c = r.gradients()
    s_v, s_c = 0.0, 0.0
    for view in (0, 1):
        r.set_mesh(v, f, c)
        r.render(view, seed=view)
        r.backward(view, w, seed=view)
        a, b = r.gradients()
        s_v, s_c = s_v + a, s_c + b
    assert np.abs(s_v).max() > 1.0
    np.testing.assert_allclose(g_v, s_v, atol=1e-4 * np.abs(s_v).max())
    np.testing.assert_allclose(g_c, s_c, atol=1e-4 * np.abs(s_c).max())
    r.render(0)
    r.backward(0, {"normal": w["normal"]})
    assert np.abs(r.gradients(reset=False)[0]).max() > 0
    assert np.abs(r.gradients()[0]).max() > 0  # reset=False kept them
    assert np.abs(r.gradients()[0]).max() == 0


def test_normal_space_camera_is_opencv():
    cam = _front_camera()
    r = MeshRenderer([cam], RenderConfig(spp=4, normal_space="camera"))
    v, f, c = _quad()
    r.set_mesh(v, f[:, ::-1].copy(), c)  # winding towards the camera: world normal -z
    n = r.render(0, channels=("normal", "alpha"))
    full = n["alpha"] == 1
    _close(n["normal"][full], [0, 0, -1], 1e-5)  # faces the camera
    r2 = MeshRenderer([cam], RenderConfig(spp=4))
    r2.set_mesh(v, f[:, ::-1].copy(), c)
    _close(r2.render(0)["normal"][full], [0, 0, -1], 1e-5)


def test_bad_inputs_raise_value_errors():
    r = MeshRenderer([camera(RES)], RenderConfig(spp=1))
    v, f, c = sphere(1)
    with pytest.raises(RuntimeError, match="set_mesh"):
        r.render(0)
    with pytest.raises(ValueError, match="positions"):
        r.set_mesh(v[:, :2], f, c)
    with pytest.raises(ValueError, match="faces"):
        r.set_mesh(v, f + len(v), c)
    with pytest.raises(ValueError, match="faces"):
        r.set_mesh(v, f.astype(float), c)
    with pytest.raises(ValueError, match="colors"):
        r.set_mesh(v, f, c[:-1])
    with pytest.raises(ValueError, match="NaN"):
        r.set_mesh(np.where(np.arange(len(v))[:, None] == 0, np.nan, v), f, c)
    r.set_mesh(v, f, c)
    with pytest.raises(ValueError, match="view"):
        r.render(1)
    r.render(0)
    with pytest.raises(ValueError, match="expected shape"):
        r.backward(0, {"rgb": np.zeros((RES, RES))})
    with pytest.raises(ValueError, match="camera"):
        MeshRenderer([], RenderConfig())
    with pytest.raises(ValueError, match="normal_space"):
        MeshRenderer([camera(RES)], RenderConfig(normal_space="screen"))


def test_set_colors_updates_colours_without_geometry_change():
    v, f, c = sphere(2)
    r = MeshRenderer([camera(RES)], RenderConfig(spp=4))
    r.set_mesh(v, f, c)
    a = r.render(0, seed=1)
    r.set_colors(1.0 - c)
    b = r.render(0, seed=1)
    full = a["alpha"] == 1
    np.testing.assert_allclose(b["rgb"][full], 1.0 - a["rgb"][full], atol=1e-5)
    np.testing.assert_array_equal(a["alpha"], b["alpha"])
    r.backward(0, {"rgb": np.ones((RES, RES, 3), np.float32)}, seed=1)
    assert r.gradients()[1].sum() > 0
    with pytest.raises(ValueError, match="colors"):
        r.set_colors(c[:-1])


def test_own_vertex_normals_match_mitsubas():
    """``mesh_vertex_normals`` (the graph ``_flush_normals`` differentiates) gives the
    normals Mitsuba computed in the update, padding included, on a bumpy mesh."""
    import drjit as dr

    from mitremesh.render.scene import mesh_vertex_normals

    v, f, c = sphere(3)
    v = v * (1 + 0.1 * np.sin(7 * v[:, :1]) * np.cos(5 * v[:, 1:2]))
    r = MeshRenderer([camera(RES)], RenderConfig(spp=1))
    r.set_mesh(v, f, c, requires_grad=False)
    sc = r.scene
    theirs = sc.params[sc._k_normals].numpy().reshape(-1, 3)[: len(v)]
    with dr.suspend_grad():
        ours = mesh_vertex_normals(
            sc.mi, sc.positions_var, sc.params[sc._k_faces], sc.vertex_capacity
        )
    ours = ours.numpy().reshape(-1, 3)[: len(v)]
    np.testing.assert_allclose(ours, theirs, atol=2e-6)
