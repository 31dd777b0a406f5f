"""The renderer's lagging BVH (``MeshScene.bvh_slack``): a same-topology update that moves
no vertex farther than the slack from the last build keeps the BVH; the renders and
gradients must then be those of the moved mesh."""

from __future__ import annotations

import numpy as np
import pytest
from _render_scenes import camera, sphere, weights

from mitremesh.render.renderer import MeshRenderer

RES = 48
#: world size of a pixel at the sphere (camera at distance ~3, see _render_scenes.camera)
PIXEL = 3.0 / (0.5 * RES / np.tan(np.radians(20.0)))


def _pair(slack: float, moved: np.ndarray, v, f, c, requires_grad=True):
    r = MeshRenderer([camera(RES)])
    r.scene.bvh_slack = slack
    r.set_mesh(v, f, c)
    r.set_mesh(moved, f, c, requires_grad=requires_grad)
    return r


def test_lagging_bvh_renders_and_differentiates_the_moved_mesh():
    v, f, c = sphere(3)
    moved = v * 1.004 + np.array([0.001, -0.0005, 0.0])  # ~0.05 px
    fresh, lag = _pair(0.0, moved, v, f, c), _pair(0.25 * PIXEL, moved, v, f, c)
    assert (fresh.scene.bvh_builds, fresh.scene.bvh_kept) == (2, 0)
    assert (lag.scene.bvh_builds, lag.scene.bvh_kept) == (1, 1)
    assert 0 < lag.scene.bvh_offset <= 0.25 * PIXEL
    a, b = fresh.render(0, seed=3), lag.render(0, seed=3)
    inside = (a["alpha"] == 1) & (b["alpha"] == 1)
    assert inside.sum() > 0.5 * (a["alpha"] > 0).sum()
    for k, tol in (("rgb", 1e-4), ("depth", 5e-5), ("normal", 1e-4)):
        d = np.abs(a[k] - b[k]).reshape(RES, RES, -1).max(-1)
        assert d[inside].max() < tol, (k, d[inside].max())
    # the silhouette moved by a twentieth of a pixel: coverage within that along it
    assert np.abs(a["alpha"] - b["alpha"]).sum() < 0.2 * (a["alpha"] > 0).sum() ** 0.5 * 4
    w = weights(RES)
    grads = []
    for r in (fresh, lag):
        r.render(0, seed=3)
        r.backward(0, w, seed=3)
        grads.append(r.gradients()[0])
    g0, g1 = grads
    cos = float((g0 * g1).sum() / np.linalg.norm(g0) / np.linalg.norm(g1))
    assert cos > 0.99, cos
    assert abs(np.linalg.norm(g1) / np.linalg.norm(g0) - 1) < 0.03


def test_own_ray_casts_refuse_a_lagging_bvh():
    v, f, c = sphere(2)
    r = _pair(PIXEL, v * 1.001, v, f, c)
    with pytest.raises(RuntimeError, match="lags"):
        r.visibility(0)
    r.set_mesh(v * 1.001, f, c, requires_grad=False)  # rebuilds
    assert r.visibility(0).any()


def test_moving_past_the_slack_rebuilds_the_bvh():
    v, f, c = sphere(2)
    r = _pair(0.1 * PIXEL, v + np.array([0.05 * PIXEL, 0, 0]), v, f, c)
    assert (r.scene.bvh_builds, r.scene.bvh_kept) == (1, 1)
    r.set_mesh(v + np.array([0.2 * PIXEL, 0, 0]), f, c)  # 0.2 px from the build
    assert (r.scene.bvh_builds, r.scene.bvh_kept, r.scene.bvh_offset) == (2, 1, 0.0)
    assert len(r.scene.edge_source()) == 3  # no lagging positions for the silhouettes


def test_a_few_vertices_may_pass_the_slack():
    """Up to BVH_OUTLIER_SHARE of the vertices may move past the slack (and none past
    BVH_OUTLIER_FACTOR times it) before the BVH is built again."""
    from mitremesh.render.scene import BVH_OUTLIER_FACTOR, BVH_OUTLIER_SHARE

    v, f, c = sphere(4)
    slack = 0.1 * PIXEL
    few = max(int(BVH_OUTLIER_SHARE * len(v)), 1)

    def moved(count, by):
        out = v.copy()
        out[:count, 0] += by * slack
        return out

    r = _pair(slack, moved(few, 0.9 * BVH_OUTLIER_FACTOR), v, f, c)
    assert (r.scene.bvh_builds, r.scene.bvh_kept) == (1, 1)
    far = moved(few, 1.1 * BVH_OUTLIER_FACTOR)  # past the factor: a build there
    r.set_mesh(far, f, c)
    assert (r.scene.bvh_builds, r.scene.bvh_kept) == (2, 1)
    many = far.copy()
    many[: few + 1, 1] += 1.5 * slack  # one vertex more past the slack than allowed
    r.set_mesh(many, f, c)
    assert (r.scene.bvh_builds, r.scene.bvh_kept) == (3, 1)


@pytest.mark.parametrize("change", ["no gradients", "new topology", "no slack", "few faces"])
def test_updates_that_rebuild_the_bvh(change):
    v, f, c = sphere(2)
    moved = v + np.array([0.01 * PIXEL, 0, 0])
    r = MeshRenderer([camera(RES)])
    r.scene.bvh_slack = 0.0 if change == "no slack" else PIXEL
    r.scene.bvh_min_faces = len(f) + 1 if change == "few faces" else 0
    r.set_mesh(v, f, c)
    if change == "new topology":
        f = f[:, [1, 2, 0]]  # same triangles, other corner order
    r.set_mesh(moved, f, c, requires_grad=change != "no gradients")
    assert (r.scene.bvh_builds, r.scene.bvh_kept) == (2, 0)
