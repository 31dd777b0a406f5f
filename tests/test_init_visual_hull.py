"""Visual hull: contains the GT, is tight on convex shapes, honours min_views, clear errors."""

from __future__ import annotations

import numpy as np
import pytest
from _init_scene import CENTER, chamfer_mean, gt_mesh, make_views, sphere_depth, winding_number

from mitremesh.config import InitConfig
from mitremesh.errors import InputError
from mitremesh.geometry import vertex_normals
from mitremesh.init import VoxelGrid, carve, mesh_from_masks
from mitremesh.init.visual_hull import mask_signed_distance
from mitremesh.io.camera import orbit_cameras


@pytest.fixture(scope="module", params=["sphere", "torus"])
def scene(request, mi):
    gt = gt_mesh(request.param)
    return gt, make_views(gt, n_views=12, res=64)


def test_visual_hull_contains_the_gt(scene):
    gt, views = scene
    cams = [v.camera for v in views]
    hull, grid, field = mesh_from_masks(
        cams, [v.mask for v in views], InitConfig(voxel_size=1 / 64)
    )
    # Masks are sampled at pixel centres, so the hull is exact to about half a pixel
    # footprint (here larger than a voxel): GT points moved inward by that much are inside.
    footprint = 2.6 / cams[0].fx
    tol = max(grid.voxel_size, 0.5 * footprint) * 1.05
    inset = gt.positions - tol * vertex_normals(gt.positions, gt.faces)
    # the carved field is positive at every inset GT vertex ...
    from mitremesh.init.extract import sample_volume

    assert (sample_volume(field, grid, inset) > 0).all()
    # ... and the extracted surface encloses them (winding number, on a subsample)
    pick = np.random.default_rng(0).choice(len(inset), 100, replace=False)
    inside = winding_number(inset[pick], hull) > 0.5
    assert inside.all(), f"{(~inside).sum()} of 100 GT points outside the hull mesh"


def test_visual_hull_of_a_sphere_is_tight(mi):
    gt = gt_mesh("sphere")
    cams = orbit_cameras(16, 2.6, 96, 96, fov_deg=45.0, center=CENTER, seed=1)
    masks = [sphere_depth(c, CENTER, 0.5) > 0 for c in cams]
    hull, _, _ = mesh_from_masks(cams, masks, InitConfig(voxel_size=1 / 64))
    r = np.linalg.norm(hull.positions - CENTER, axis=1)
    assert r.min() > 0.5 - 0.02 and r.max() < 0.5 + 0.1
    assert chamfer_mean(hull, gt) < 0.015


def test_min_views_removes_regions_few_cameras_see():
    cams = orbit_cameras(6, 2.5, 32, 32, center=CENTER)
    masks = [np.ones((32, 32), dtype=bool) for _ in cams]  # everything is foreground
    grid = VoxelGrid.from_bounds(CENTER - 3, CENTER + 3, 0.25)
    all_views = carve(cams, masks, grid, min_views=1.0)
    one_view = carve(cams, masks, grid, min_views=0.0)
    # far corners fall in no image: outside either way; the centre is inside either way
    centre = tuple(np.round(grid.to_index(CENTER[None])[0]).astype(int))
    assert all_views[centre] > 0 and one_view[centre] > 0
    assert (all_views > 0).sum() < (one_view > 0).sum()


def test_mask_signed_distance():
    m = np.zeros((9, 9), dtype=bool)
    m[2:7, 2:7] = True
    sd = mask_signed_distance(m)
    assert sd[4, 4] == pytest.approx(2.5)  # 3 pixels to the nearest outside centre, -0.5
    assert sd[2, 4] == pytest.approx(0.5) and sd[1, 4] == pytest.approx(-0.5)
    assert (sd[m] > 0).all() and (sd[~m] < 0).all()


def test_empty_or_mismatched_masks_raise():
    cams = orbit_cameras(4, 2.5, 16, 16)
    empty = [np.zeros((16, 16), dtype=bool) for _ in cams]
    with pytest.raises(InputError, match="visual hull is empty"):
        mesh_from_masks(cams, empty)
    with pytest.raises(InputError, match="expected \\(16, 16\\)"):
        carve(
            cams, [np.ones((8, 8), bool)] * 4, VoxelGrid.from_bounds(-np.ones(3), np.ones(3), 0.5)
        )
    with pytest.raises(InputError, match="one mask per camera"):
        carve(cams, empty[:2], VoxelGrid.from_bounds(-np.ones(3), np.ones(3), 0.5))
