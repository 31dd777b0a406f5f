"""TSDF fusion: against a slow reference, chunk invariance, masks, GT depth -> small Chamfer."""

from __future__ import annotations

import numpy as np
import pytest
from _init_scene import CENTER, chamfer_mean, color_field, gt_mesh, make_views, sphere_depth

from mitremesh.config import InitConfig
from mitremesh.errors import InputError
from mitremesh.init import DepthFrame, VoxelGrid, fuse_tsdf, mesh_from_depth
from mitremesh.init.tsdf import depth_points, ray_to_z
from mitremesh.io.camera import orbit_cameras


def _reference_fuse(frames, grid, trunc_vox, carve_missing=True):
    """Per-voxel, per-view loops straight from the definition (tiny grids only)."""
    trunc = trunc_vox * grid.voxel_size
    tsdf = np.zeros(grid.shape)
    weight = np.zeros(grid.shape)
    for idx in np.ndindex(*grid.shape):
        p = grid.origin + grid.voxel_size * np.array(idx)
        for f in frames:
            cam = f.camera
            uv, z = cam.project(p[None])
            u, v, z = uv[0, 0], uv[0, 1], z[0]
            if not (z > cam.near and 0 <= u < cam.width and 0 <= v < cam.height):
                continue
            d = f.depth[int(v), int(u)]
            if f.mask is not None and not f.mask[int(v), int(u)]:
                val = 1.0
            elif d > 0 and d - z >= -trunc:
                val = min((d - z) / trunc, 1.0)
            elif d <= 0 and f.mask is None and carve_missing:
                val = 1.0
            else:
                continue
            tsdf[idx] = (tsdf[idx] * weight[idx] + val) / (weight[idx] + 1)
            weight[idx] += 1
    return tsdf, weight


@pytest.fixture(scope="module")
def sphere_frames():
    cams = orbit_cameras(8, 2.5, 40, 32, center=CENTER)
    return [DepthFrame(c, sphere_depth(c, CENTER, 0.5)) for c in cams]


def test_fusion_matches_slow_reference(sphere_frames):
    grid = VoxelGrid.from_bounds(CENTER - 0.6, CENTER + 0.6, 0.12)
    frames = list(sphere_frames[:3])
    # one masked view (mask = a box, smaller than the silhouette) exercises mask carving
    mask = np.zeros((32, 40), dtype=bool)
    mask[6:26, 8:30] = True
    frames[1] = DepthFrame(frames[1].camera, frames[1].depth, mask)
    ref_t, ref_w = _reference_fuse(frames, grid, 2.0)
    vol = fuse_tsdf(frames, grid, truncation_voxels=2.0)
    np.testing.assert_array_equal(vol.weight, ref_w)
    np.testing.assert_allclose(vol.tsdf, ref_t, atol=2e-5)
    assert (ref_w > 0).mean() > 0.5 and (ref_t < 0).any() and (ref_t == 1).any()


def test_chunking_does_not_change_the_result(sphere_frames):
    grid = VoxelGrid.from_bounds(CENTER - 0.6, CENTER + 0.6, 0.04)
    whole = fuse_tsdf(sphere_frames, grid, chunk_voxels=grid.size)
    sliced = fuse_tsdf(sphere_frames, grid, chunk_voxels=1)  # one slice per slab
    np.testing.assert_array_equal(whole.weight, sliced.weight)
    np.testing.assert_allclose(whole.tsdf, sliced.tsdf, atol=1e-6)


def test_sphere_surface_from_analytic_depth(sphere_frames):
    mesh, vol = mesh_from_depth(sphere_frames, InitConfig(voxel_size=1 / 48))
    r = np.linalg.norm(mesh.positions - CENTER, axis=1)
    # the error is dominated by the pixel footprint (~0.05 at this distance)
    assert abs(r.mean() - 0.5) < 0.01 and np.abs(r - 0.5).max() < 0.03
    assert vol.grid.voxel_size < 0.03
    # closed, outward-oriented surface
    from mitremesh.geometry import unique_edges
    from mitremesh.init.extract import signed_volume

    edges, fe = unique_edges(mesh.faces)
    assert (np.bincount(fe.ravel()) == 2).all()
    assert signed_volume(mesh.positions, mesh.faces) == pytest.approx(4 / 3 * np.pi / 8, rel=0.06)


def test_masks_carve_free_space_even_without_depth(sphere_frames):
    grid = VoxelGrid.from_bounds(CENTER - 0.6, CENTER + 0.6, 0.05)
    frames = [DepthFrame(f.camera, np.zeros_like(f.depth), f.depth > 0) for f in sphere_frames]
    vol = fuse_tsdf(frames, grid)
    p = grid.points().reshape(grid.shape + (3,))
    r = np.linalg.norm(p - CENTER, axis=-1)
    # outside every silhouette cone -> carved (+1); inside the sphere nothing is observed
    assert (vol.tsdf[(r > 0.75) & (vol.weight > 0)] == 1).all()
    assert (vol.weight[r < 0.45] == 0).all()
    # without masks, pixels without depth carve only when asked to
    bare = [DepthFrame(f.camera, np.zeros_like(f.depth)) for f in sphere_frames]
    assert fuse_tsdf(bare, grid, carve_missing_depth=False).weight.max() == 0
    assert fuse_tsdf(bare, grid, carve_missing_depth=True).weight.max() > 0


@pytest.mark.parametrize("kind", ["sphere", "torus"])
def test_tsdf_of_gt_depth_is_close_to_gt(mi, kind):
    gt = gt_mesh(kind)
    views = make_views(gt, n_views=12, res=64)
    frames = [DepthFrame(v.camera, v.depth, None, v.image) for v in views]
    mesh, vol = mesh_from_depth(frames, InitConfig(voxel_size=1 / 64, color="volume"))
    diag = float(np.linalg.norm(np.ptp(gt.positions, axis=0)))
    cd = chamfer_mean(mesh, gt)
    assert cd < 0.006 * diag, f"{kind}: Chamfer {cd:.4f} vs diagonal {diag:.3f}"
    err = np.abs(mesh.attrs["color"] - color_field(mesh.positions))
    assert err.mean() < 0.01 and np.percentile(err, 99) < 0.05


def test_depth_points_and_ray_conversion(sphere_frames):
    f = sphere_frames[0]
    pts = depth_points([f])
    assert np.abs(np.linalg.norm(pts - CENTER, axis=1) - 0.5).max() < 1e-6
    o, d = f.camera.pixel_rays()
    t = f.depth.reshape(-1) / (d @ f.camera.forward)  # ray distance
    np.testing.assert_allclose(ray_to_z(t.reshape(f.depth.shape), f.camera), f.depth, atol=1e-9)


def test_bad_frames_raise():
    cam = orbit_cameras(1, 2.0, 16, 12)[0]
    with pytest.raises(InputError, match=r"depth map has shape \(3, 3\)"):
        DepthFrame(cam, np.zeros((3, 3)))
    with pytest.raises(InputError, match="mask has shape"):
        DepthFrame(cam, np.zeros((12, 16)), np.ones((4, 4), bool))
    with pytest.raises(InputError, match="at least one"):
        fuse_tsdf([], VoxelGrid.from_bounds(np.zeros(3), np.ones(3), 0.5))
