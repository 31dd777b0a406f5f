"""TELC: 3x3-patch DFT density maps, back-projection, and their effect on the remesher."""

from __future__ import annotations

import numpy as np
import pytest
from _remesh_meshes import grid
from numpy.lib.stride_tricks import sliding_window_view

from mitremesh.config import RemeshConfig
from mitremesh.density import (
    box_filter,
    density_map,
    normalize_density,
    sample_bilinear,
    to_gray,
    vertex_density,
)
from mitremesh.errors import InputError
from mitremesh.io.camera import Camera, look_at
from mitremesh.mesh import Mesh
from mitremesh.remesh import build_topology, remesh


def reference_density(gray: np.ndarray) -> np.ndarray:
    """The 9 complex DFT kernels applied patch by patch (edge-replicated borders)."""
    g = np.pad(gray.astype(np.float64), 1, mode="edge")
    k = np.arange(3)
    w = np.exp(-2j * np.pi * np.outer(k, k) / 3)  # (3, 3) 1-D DFT matrix
    total = np.zeros(gray.shape)
    patches = sliding_window_view(g, (3, 3))  # (H, W, 3, 3)
    for u in range(3):
        for v in range(3):
            if u == v == 0:
                continue
            kernel = np.outer(w[u], w[v])  # fixed complex kernel of coefficient (u, v)
            total += np.abs(np.einsum("hwij,ij->hw", patches, kernel))
    return total


def test_density_map_matches_fft_kernels():
    rng = np.random.default_rng(0)
    gray = rng.random((23, 31)).astype(np.float32)
    np.testing.assert_allclose(density_map(gray), reference_density(gray), rtol=1e-5, atol=1e-5)
    via_fft = np.abs(np.fft.fft2(sliding_window_view(np.pad(gray, 1, "edge"), (3, 3))))
    np.testing.assert_allclose(
        density_map(gray), via_fft.sum(axis=(2, 3)) - via_fft[:, :, 0, 0], rtol=1e-5, atol=1e-5
    )


def test_density_is_zero_on_flat_images_and_outside_masks():
    flat = np.full((10, 12), 0.4)
    np.testing.assert_allclose(density_map(flat), 0, atol=1e-6)
    rng = np.random.default_rng(1)
    img = rng.random((20, 20, 3))
    mask = np.zeros((20, 20), dtype=bool)
    mask[5:15, 4:16] = True
    d = density_map(img, mask)
    assert (d[~mask] == 0).all()
    assert (d[5, 4:16] == 0).all()  # a patch touching the mask border is left out
    assert (d[6:14, 5:15] > 0).all()
    np.testing.assert_allclose(density_map(img), density_map(to_gray(img)))
    with pytest.raises(InputError, match="mask"):
        density_map(img, mask[:5])


def test_bilinear_and_box_helpers():
    img = np.arange(12.0).reshape(3, 4)
    uv = np.array([[0.5, 0.5], [1.5, 0.5], [1.0, 0.5], [1.0, 1.0], [-3.0, 10.0]])
    np.testing.assert_allclose(sample_bilinear(img, uv), [0.0, 1.0, 0.5, 2.5, 8.0])
    np.testing.assert_allclose(box_filter(img, 1)[1, 1], img[:3, :3].mean())
    np.testing.assert_allclose(normalize_density(np.array([2.0, 4.0, 3.0])), [0, 1, 0.5])
    np.testing.assert_allclose(
        normalize_density(np.array([2.0, 9.0, 3.0]), np.array([1, 0, 1], bool)), [0, 0, 1]
    )


def _plane_scene(size: int = 24):
    P, F = grid(size, size, seed=0, size=2.0)  # noqa: N806 - [0, 2]^2 in z = 0
    P = P - [1.0, 1.0, 0.0]  # noqa: N806
    W = H = 400  # noqa: N806
    cam = Camera(400.0, 400.0, W / 2, H / 2, W, H, look_at([0, 0, 2.5], [0, 0, 0]), name="top")
    # fine vertical stripes (period 4 px) over the world band |x| < 0.25, flat elsewhere
    u = np.arange(W) + 0.5
    x_world = (u - W / 2) / 400.0 * 2.5
    stripes = np.where((np.arange(W) // 2) % 2 == 0, 0.9, 0.1)
    row = np.where(np.abs(x_world) < 0.25, stripes, 0.5)
    image = np.tile(row, (H, 1))
    return Mesh(P, F), cam, image


def test_vertex_density_back_projects_and_normalizes():
    mesh, cam, image = _plane_scene()
    dmap = density_map(image)
    vis = np.ones(mesh.V, dtype=bool)
    f = vertex_density(mesh.positions, [cam], [dmap], [vis], radius=2)
    assert f.min() == 0.0 and f.max() == 1.0
    inside = np.abs(mesh.positions[:, 0]) < 0.2
    assert f[inside].min() > 0.5 and f[np.abs(mesh.positions[:, 0]) > 0.35].max() == 0.0
    # a vertex seen by no view gets 0, the f ≡ 0 switch gives zeros
    hidden = vis.copy()
    hidden[inside] = False
    assert (vertex_density(mesh.positions, [cam], [dmap], [hidden])[inside] == 0).all()
    assert (vertex_density(mesh.positions, [cam], [dmap], [vis], enabled=False) == 0).all()
    # two views: the average over the views where a vertex is visible
    raw1 = vertex_density(mesh.positions, [cam], [dmap], [vis], normalize=False)
    raw2 = vertex_density(
        mesh.positions, [cam, cam], [dmap, 3 * dmap], [vis, hidden], normalize=False
    )
    np.testing.assert_allclose(raw2[inside], raw1[inside])
    np.testing.assert_allclose(raw2[~inside], 2 * raw1[~inside])
    with pytest.raises(InputError, match="maps"):
        vertex_density(mesh.positions, [cam], [dmap, dmap], [vis])
    with pytest.raises(InputError, match="density map 0"):
        vertex_density(mesh.positions, [cam], [dmap[:10]], [vis])


def test_vertex_density_undoes_foreshortening_with_normals():
    """With normals, each view's lookup is multiplied by c = cos(normal, to camera) and the
    views are averaged with weights c; views behind the surface (c <= 0) are skipped."""
    mesh, top, _ = _plane_scene()
    n = np.tile([0.0, 0.0, 1.0], (mesh.V, 1))
    side = Camera(400.0, 400.0, 200, 200, 400, 400, look_at([2.0, 0, 1.5], [0, 0, 0]), name="s")
    below = Camera(400.0, 400.0, 200, 200, 400, 400, look_at([0, 0.1, -2.5], [0, 0, 0]), name="b")
    ones = np.full((400, 400), 2.0)
    vis = np.ones(mesh.V, dtype=bool)
    inside = np.abs(mesh.positions[:, :2]).max(axis=1) < 0.5  # projects into every view

    def cos(cam):
        d = cam.center - mesh.positions
        return d[:, 2] / np.linalg.norm(d, axis=1)

    c_top, c_side = cos(top), cos(side)
    assert 0.5 < c_side[inside].max() < 0.7 and c_top[inside].min() > 0.95
    got = vertex_density(
        mesh.positions,
        [top, side, below],
        [ones, 3 * ones, ones],
        [vis] * 3,
        normalize=False,
        normals=n,
    )
    want = 2.0 * (c_top**2 + 3 * c_side**2) / (c_top + c_side)  # ``below`` faces away
    np.testing.assert_allclose(got[inside], want[inside], rtol=1e-6)
    alone = vertex_density(  # one grazing view: c times its density, whatever the sum of c
        mesh.positions, [side], [ones], [vis], normalize=False, normals=n
    )
    np.testing.assert_allclose(alone[inside], 2.0 * c_side[inside], rtol=1e-6)
    plain = vertex_density(
        mesh.positions, [top, side], [ones, 3 * ones], [vis] * 2, normalize=False
    )
    np.testing.assert_allclose(plain[inside], 4.0)  # without normals: the plain mean
    with pytest.raises(InputError, match="normals"):
        vertex_density(mesh.positions, [top], [ones], [vis], normals=n[:5])


def _edge_lengths_near_and_far(mesh: Mesh) -> tuple[float, float]:
    e = build_topology(mesh.faces, mesh.V).edges
    p = mesh.positions
    length = np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)
    x = np.abs(0.5 * (p[e[:, 0], 0] + p[e[:, 1], 0]))
    return float(length[x < 0.2].mean()), float(length[x > 0.45].mean())


@pytest.mark.parametrize("use_density", [True, False])
def test_telc_refines_across_colour_boundaries(use_density):
    mesh, cam, image = _plane_scene()
    dmap = density_map(image)
    ref = 2.0 / 24
    mesh.set_attr("ref_len", np.full(mesh.V, ref))
    cfg = RemeshConfig(use_density=use_density, seed=3)
    for call in range(8):
        vis = np.ones(mesh.V, dtype=bool)
        f = vertex_density(mesh.positions, [cam], [dmap], [vis], radius=2)
        mesh.set_attr("density", f)
        mesh, _ = remesh(mesh, cfg, call)
    near, far = _edge_lengths_near_and_far(mesh)
    if use_density:
        assert near < 0.5 * far
    else:
        assert 0.7 * far < near < 1.4 * far


def test_coverage_counts():
    from mitremesh.render.photo_colors import coverage, fill_unseen

    seen = np.array([0, 1, 2, 0, 5])
    c = coverage(seen)
    assert (c["unseen"], c["seen_once"], c["vertices"]) == (2, 1, 5)
    assert c["unseen_fraction"] == 0.4 and c["below_two_fraction"] == 0.6
    cols = np.array([[np.nan] * 3, [0.2] * 3, [0.4] * 3, [np.nan] * 3, [0.6] * 3])
    np.testing.assert_allclose(fill_unseen(cols, seen)[[0, 3]], 0.4)
    np.testing.assert_allclose(fill_unseen(cols, seen, 0.5)[0], 0.5)
