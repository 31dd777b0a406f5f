"""Decimation, UV atlas and seam padding of export-asset (mitremesh.asset)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("xatlas", reason="the 'asset' extra (xatlas) is not installed")
pytest.importorskip("pymeshlab", reason="the 'asset' extra (pymeshlab) is not installed")

from mitremesh.asset.atlas import (  # noqa: E402
    flipped_faces,
    pad_texture,
    signed_uv_areas,
    texel_hits,
    uv_atlas,
)
from mitremesh.asset.decimate import _nonmanifold_faces, decimate  # noqa: E402
from mitremesh.geometry import edge_table  # noqa: E402
from mitremesh.mesh import Mesh, validate  # noqa: E402


def _sphere(subdivisions: int = 3) -> Mesh:
    import trimesh

    s = trimesh.creation.icosphere(subdivisions)
    return Mesh(s.vertices, s.faces, {"color": 0.5 + 0.5 * s.vertices})


def _open_grid(n: int = 40) -> Mesh:
    """A wavy n×n grid on [0, 1]² (open boundary: the square's border)."""
    y, x = np.mgrid[0:n, 0:n] / (n - 1)
    pos = np.column_stack([x.ravel(), y.ravel(), 0.05 * np.sin(6 * x.ravel()) * y.ravel()])
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    faces = np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    return Mesh(pos, faces)


def _coverage_counts(uv: np.ndarray, faces: np.ndarray, res: int) -> np.ndarray:
    """Slow, obvious reference: per texel centre, how many UV triangles strictly contain it."""
    counts = np.zeros((res, res), np.int64)
    for tri in uv[faces]:
        lo = np.floor(tri.min(axis=0) * res).astype(int)
        hi = np.ceil(tri.max(axis=0) * res).astype(int)
        cx, cy = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1))
        p = np.column_stack([(cx.ravel() + 0.5) / res, (cy.ravel() + 0.5) / res])
        e = [tri[(k + 1) % 3] - tri[k] for k in range(3)]
        side = [e[k][0] * (p[:, 1] - tri[k][1]) - e[k][1] * (p[:, 0] - tri[k][0]) for k in range(3)]
        ccw = (side[0] > 1e-9) & (side[1] > 1e-9) & (side[2] > 1e-9)
        inside = ccw | ((side[0] < -1e-9) & (side[1] < -1e-9) & (side[2] < -1e-9))
        ok = inside & (cx.ravel() >= 0) & (cx.ravel() < res) & (cy.ravel() >= 0)
        ok &= cy.ravel() < res
        np.add.at(counts, (cy.ravel()[ok], cx.ravel()[ok]), 1)
    return counts


@pytest.mark.parametrize("make", [_sphere, _open_grid], ids=["closed", "open"])
def test_atlas_has_no_flipped_or_overlapping_charts(mi, make):
    mesh = make()
    res = 256
    atlas = uv_atlas(mesh.positions, mesh.faces, res, padding=2)
    # same faces, same corners: the cut mesh is the input mesh
    assert len(atlas.faces) == mesh.F
    np.testing.assert_array_equal(atlas.vmap[atlas.faces], mesh.faces)
    assert atlas.uv.min() >= 0.0 and atlas.uv.max() <= 1.0
    flipped = flipped_faces(atlas.uv, atlas.faces, atlas.chart)
    assert not flipped.any(), f"{int(flipped.sum())} UV triangles fold over or have no area"
    # every triangle turns like its chart: charts are mirrored whole or not at all
    sign = np.sign(signed_uv_areas(atlas.uv, atlas.faces))
    for c in range(atlas.charts):
        assert len(np.unique(sign[atlas.chart == c])) == 1
    counts = _coverage_counts(atlas.uv, atlas.faces, res)
    assert counts.max() == 1, f"{int((counts > 1).sum())} texels under two UV triangles"
    # the fast Mitsuba coverage agrees with the reference rasterization
    texel, face, bary = texel_hits(atlas.uv, atlas.faces, res)
    flat_ref = np.flipud(counts).ravel() > 0  # reference rows run up (v), ours down
    hit = np.zeros(res * res, bool)
    hit[texel] = True
    assert (hit & flat_ref).sum() >= 0.99 * flat_ref.sum()
    assert (hit & ~flat_ref).sum() <= 0.01 * flat_ref.sum()  # centres on shared edges
    np.testing.assert_allclose(bary.sum(axis=1), 1.0, atol=1e-6)
    assert (bary > -1e-4).all()


def test_pad_texture_fills_from_the_nearest_chart_texel():
    tex = np.zeros((8, 8, 3), np.float32)
    filled = np.zeros((8, 8), bool)
    tex[1, 1], filled[1, 1] = (1, 0, 0), True
    tex[6, 6], filled[6, 6] = (0, 0, 1), True
    out = pad_texture(tex, filled)
    np.testing.assert_array_equal(out[0, 0], (1, 0, 0))
    np.testing.assert_array_equal(out[2, 3], (1, 0, 0))
    np.testing.assert_array_equal(out[7, 7], (0, 0, 1))
    np.testing.assert_array_equal(out[1, 1], (1, 0, 0))  # filled texels are kept


def test_decimate_closed_stays_closed_manifold():
    mesh = _sphere(5)  # 20480 faces
    light, report = decimate(mesh, 2000)
    assert 1900 <= light.F <= 2000, light.F
    validate(light, repair=False)  # raises on non-manifold edges, degenerate faces
    assert (edge_table(light.faces, light.V).count == 2).all()
    r = np.linalg.norm(light.positions, axis=1)
    assert np.abs(r - 1).max() < 0.02  # the sphere stays a sphere
    assert "decimated 20480" in report[0]


def test_decimate_keeps_the_open_boundary():
    mesh = _open_grid(60)
    light, _ = decimate(mesh, 400)
    assert light.F <= 400
    validate(light, repair=False)
    table = edge_table(light.faces, light.V)
    bverts = np.unique(table.edges[table.count == 1])
    p = light.positions[bverts, :2]
    on_square = np.minimum(np.abs(p - 0).min(axis=1), np.abs(p - 1).min(axis=1))
    assert on_square.max() < 1e-9  # boundary vertices stay on the square's border
    # the border's corners survive
    for corner in ([0, 0], [1, 0], [0, 1], [1, 1]):
        assert np.linalg.norm(p - corner, axis=1).min() < 1e-9


def test_nonmanifold_faces_are_found():
    faces = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4], [2, 1, 5]])
    np.testing.assert_array_equal(_nonmanifold_faces(faces), [True, True, True, False])


def test_small_mesh_is_kept():
    mesh = _sphere(1)
    light, report = decimate(mesh, 10_000)
    assert light.F == mesh.F and "kept" in report[0]
    with pytest.raises(ValueError, match="faces"):
        decimate(mesh, 2)
