"""Marching cubes extraction, cube masks and mesh clean-up."""

from __future__ import annotations

import numpy as np
import pytest

from mitremesh.errors import InputError
from mitremesh.geometry import unique_edges
from mitremesh.init import VoxelGrid, clean_mesh, extract_surface
from mitremesh.init.extract import (
    colors_from_volume,
    cube_mask,
    face_components,
    sample_volume,
    signed_volume,
)
from mitremesh.mesh import Mesh


def _sphere_sdf(grid, center, radius):
    p = grid.points().reshape(grid.shape + (3,))
    return np.linalg.norm(p - center, axis=-1) - radius


def test_sphere_is_closed_outward_and_accurate():
    grid = VoxelGrid.from_bounds(-np.ones(3), np.ones(3), 0.05)
    c = np.array([0.2, -0.1, 0.05])
    mesh = extract_surface(_sphere_sdf(grid, c, 0.5), grid)
    r = np.linalg.norm(mesh.positions - c, axis=1)
    assert np.abs(r - 0.5).max() < 0.01  # linear interpolation along voxel edges
    _, fe = unique_edges(mesh.faces)
    assert (np.bincount(fe.ravel()) == 2).all()
    assert signed_volume(mesh.positions, mesh.faces) == pytest.approx(4 / 3 * np.pi / 8, rel=0.02)
    # positive inside (visual-hull convention) gives the same surface, same orientation
    flipped = extract_surface(-_sphere_sdf(grid, c, 0.5), grid, inside_above=True)
    np.testing.assert_allclose(
        signed_volume(flipped.positions, flipped.faces), signed_volume(mesh.positions, mesh.faces)
    )


def test_surface_cut_by_the_grid_border_is_closed():
    grid = VoxelGrid.from_bounds(-np.ones(3) * 0.4, np.ones(3) * 0.4, 0.05)
    mesh = extract_surface(_sphere_sdf(grid, np.zeros(3), 0.5), grid)  # sphere pokes out
    _, fe = unique_edges(mesh.faces)
    assert (np.bincount(fe.ravel()) == 2).all()
    assert signed_volume(mesh.positions, mesh.faces) > 0


def test_cube_mask_matches_definition():
    rng = np.random.default_rng(0)
    valid = rng.random((5, 6, 7)) > 0.2
    got = cube_mask(valid)
    want = np.zeros_like(valid)
    for i, j, k in np.ndindex(*valid.shape):
        block = valid[i : i + 2, j : j + 2, k : k + 2]
        want[i, j, k] = block.all()
    np.testing.assert_array_equal(got, want)


def test_invalid_region_produces_no_triangles():
    grid = VoxelGrid.from_bounds(-np.ones(3), np.ones(3), 0.05)
    sdf = _sphere_sdf(grid, np.zeros(3), 0.5)
    valid = np.ones(grid.shape, dtype=bool)
    valid[: grid.shape[0] // 2] = False  # the half x < 0 is unknown
    mesh = extract_surface(sdf, grid, valid=valid)
    assert mesh.positions[:, 0].min() > -0.05
    with pytest.raises(InputError, match="never crosses"):
        extract_surface(np.ones(grid.shape), grid)


def test_clean_removes_small_pieces_and_bad_faces():
    grid = VoxelGrid.from_bounds(-np.ones(3), np.ones(3), 0.05)
    sdf = np.minimum(
        _sphere_sdf(grid, np.array([-0.4, 0, 0]), 0.45),
        _sphere_sdf(grid, np.array([0.65, 0, 0]), 0.12),
    )
    mesh = extract_surface(sdf, grid)
    labels = face_components(mesh.V, mesh.faces)
    assert len(np.unique(labels)) == 2
    # add a duplicate and a degenerate face
    faces = np.concatenate([mesh.faces, mesh.faces[:1], [[0, 0, 1]]])
    dirty = Mesh(mesh.positions, faces)
    kept, report = clean_mesh(dirty, min_component_fraction=0.01)
    assert kept.F == mesh.F and any("degenerate" in r for r in report)
    big, report = clean_mesh(dirty, min_component_fraction=0.2)
    assert big.positions[:, 0].max() < 0.2 and any("pieces" in r for r in report)
    largest, _ = clean_mesh(dirty, keep_largest=True)
    assert largest.F == big.F
    assert largest.V == len(np.unique(largest.faces))  # unreferenced vertices dropped


def test_volume_sampling_and_colors():
    grid = VoxelGrid.from_bounds(np.zeros(3), np.ones(3), 0.1)
    p = grid.points().reshape(grid.shape + (3,))
    lin = p @ np.array([1.0, 2.0, -0.5])  # trilinear sampling reproduces linear fields
    q = np.random.default_rng(1).uniform(0.1, 0.9, (50, 3))
    np.testing.assert_allclose(sample_volume(lin, grid, q), q @ [1.0, 2.0, -0.5], atol=1e-5)
    color = np.clip(p, 0, 1).astype(np.float32)
    weight = np.ones(grid.shape, np.float32)
    weight[:, :, :3] = 0  # unobserved voxels must not pull colours towards 0
    color[:, :, :3] = 0
    mesh = Mesh(q, np.zeros((0, 3), np.int64))
    got = colors_from_volume(mesh, grid, color, weight)
    kz = grid.to_index(q)[:, 2]
    ok, unseen = kz >= 3, kz < 2
    np.testing.assert_allclose(got[ok], np.clip(q[ok], 0, 1), atol=1e-5)
    assert (got[unseen] == 0.5).all() and unseen.any()
    mid = ~ok & ~unseen  # only observed corners count: the colour of the voxels at kz = 3
    assert np.abs(got[mid] - q[mid]).max() < grid.voxel_size + 1e-6
