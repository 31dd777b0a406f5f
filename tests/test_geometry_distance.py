"""Exact point-to-surface distance (geometry.distance_to_surface), the Chamfer metric's core."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mitremesh.geometry import closest_points_on_triangles, distance_to_surface


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_closest_point_on_triangle_is_on_it_and_nearest(seed):
    """The closest point lies in the triangle and no point of the triangle is nearer."""
    rng = np.random.default_rng(seed)
    tri = rng.normal(size=(3, 3))
    if seed % 5 == 0:
        tri[2] = tri[1]  # degenerate: a segment
    p = rng.normal(size=(1, 3)) * 2
    q = closest_points_on_triangles(p, tri[None, 0], tri[None, 1], tri[None, 2])[0]
    u, v = rng.random(4000), rng.random(4000)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    dense = tri[0] + u[:, None] * (tri[1] - tri[0]) + v[:, None] * (tri[2] - tri[0])
    d = np.linalg.norm(q - p[0])
    assert d <= np.linalg.norm(dense - p[0], axis=1).min() + 1e-9
    # q is a point of the triangle: its distance to the dense samples is within a spacing
    assert np.linalg.norm(dense - q, axis=1).min() < 0.1 * np.ptp(tri, axis=0).max() + 1e-9


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_distance_to_surface_equals_brute_force(seed):
    """The candidate search never misses the nearest face (needles and degenerate faces)."""
    rng = np.random.default_rng(seed)
    pos = rng.normal(size=(40, 3))
    faces = rng.integers(0, 40, size=(80, 3))
    faces[:4, 2] = faces[:4, 1]  # zero-area faces
    pos[faces[4:7, 0]] *= 6.0  # long needles
    pts = rng.normal(size=(300, 3)) * 3
    d = distance_to_surface(pts, pos, faces, k=4)
    q = np.repeat(pts, len(faces), axis=0)
    t = np.tile(pos[faces], (len(pts), 1, 1))
    ref = np.linalg.norm(closest_points_on_triangles(q, t[:, 0], t[:, 1], t[:, 2]) - q, axis=1)
    np.testing.assert_allclose(d, ref.reshape(len(pts), len(faces)).min(axis=1), atol=1e-12)
