"""Chamfer distance restricted to the observed surface (evaluate/observed.py)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from mitremesh.config import ChamferConfig
from mitremesh.evaluate.dtc import chamfer_scaled
from mitremesh.evaluate.observed import observed_mask
from mitremesh.io.camera import orbit_cameras
from mitremesh.mesh import Mesh

CFG = ChamferConfig(samples=20_000)


def sphere(radius: float, center=(0.0, 0.0, 0.0), subdivisions: int = 3) -> Mesh:
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return Mesh(np.asarray(s.vertices) + np.asarray(center), np.asarray(s.faces))


def union(*meshes: Mesh) -> Mesh:
    pos, faces, off = [], [], 0
    for m in meshes:
        pos.append(m.positions)
        faces.append(m.faces + off)
        off += m.V
    return Mesh(np.concatenate(pos), np.concatenate(faces))


@pytest.fixture(scope="module")
def cameras():
    return orbit_cameras(12, 4.0, 48, 48)


@pytest.fixture(scope="module")
def hollow_gt():
    """A ball with a sealed spherical cavity: no camera can see the inner surface."""
    return union(sphere(1.0), sphere(0.5))


def test_sealed_cavity_is_unobserved(hollow_gt, cameras):
    outer = sphere(1.0).positions
    inner = sphere(0.5).positions
    assert observed_mask(outer, hollow_gt, cameras).mean() > 0.95
    assert not observed_mask(inner, hollow_gt, cameras).any()


def test_guess_in_the_cavity_does_not_count(hollow_gt, cameras):
    """The plain Chamfer punishes a wrong guess where no view looks; the observed one not."""
    guess = union(sphere(1.0), sphere(0.3))  # the cavity guessed smaller
    plain = chamfer_scaled(guess, hollow_gt, CFG)
    seen = chamfer_scaled(guess, hollow_gt, CFG, cameras=cameras)
    exact = chamfer_scaled(hollow_gt, hollow_gt, CFG, cameras=cameras)
    assert plain["chamfer"] == pytest.approx(
        0.5 * (0.2 * 0.09 / 1.09 + 0.2 * 0.25 / 1.25), rel=0.05
    )
    assert seen["chamfer"] < 0.5 * plain["chamfer"]
    assert seen["chamfer"] == pytest.approx(exact["chamfer"], abs=0.003)
    assert seen["observed_gt_fraction"] == pytest.approx(0.8, abs=0.03)  # 1 / (1 + 0.25)


def test_errors_in_free_space_still_count(hollow_gt, cameras):
    """A blob floating next to the object and a shrunken outer surface both count."""
    blob = union(hollow_gt, sphere(0.2, center=(1.6, 0.0, 0.0), subdivisions=2))
    base = chamfer_scaled(hollow_gt, hollow_gt, CFG, cameras=cameras)["accuracy"]
    with_blob = chamfer_scaled(blob, hollow_gt, CFG, cameras=cameras)
    assert with_blob["accuracy"] > base + 0.01
    shrunk = union(sphere(0.9), sphere(0.5))
    r = chamfer_scaled(shrunk, hollow_gt, CFG, cameras=cameras)
    assert r["accuracy"] == pytest.approx(0.1, abs=0.01)  # the outer part, 0.1 inside
    assert r["completeness"] == pytest.approx(0.1, abs=0.01)
    assert r["observed_rec_fraction"] == pytest.approx(0.9**2 / (0.9**2 + 0.25), abs=0.03)


def test_observed_needs_a_mesh_and_cameras(hollow_gt, cameras):
    pts = hollow_gt.positions
    with pytest.raises(ValueError, match="as a Mesh"):
        chamfer_scaled(hollow_gt, pts, CFG, cameras=cameras)
    with pytest.raises(ValueError, match="at least one camera"):
        observed_mask(pts, hollow_gt, [])
