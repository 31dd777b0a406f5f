"""DTU protocol on fabricated ObsMask/Plane files and hand-computed point sets; DTC Chamfer."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.io import savemat
from scipy.spatial import cKDTree

from mitremesh.config import ChamferConfig, DTUConfig
from mitremesh.errors import FormatError, InputError
from mitremesh.evaluate import dtu
from mitremesh.evaluate.dtc import chamfer_scaled
from mitremesh.io.camera import Camera, look_at
from mitremesh.mesh import Mesh


def _sequential_downsample(points, radius, seed):
    """The official script's loop, kept as the slow reference."""
    order = np.random.default_rng(seed).permutation(len(points))
    tree = cKDTree(points)
    keep = np.ones(len(points), dtype=bool)
    for i in order:
        if keep[i]:
            keep[tree.query_ball_point(points[i], radius)] = False
            keep[i] = True
    return np.flatnonzero(keep)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_radius_downsample_matches_sequential_reference(seed):
    rng = np.random.default_rng(seed)
    pts = rng.random((3000, 3)) * [4.0, 4.0, 0.5]
    kept = dtu.radius_downsample(pts, 0.2, seed=seed)
    np.testing.assert_array_equal(kept, _sequential_downsample(pts, 0.2, seed))
    # no two kept points are within the radius; every dropped point is near a kept one
    assert len(cKDTree(pts[kept]).query_pairs(0.2)) == 0
    d = cKDTree(pts[kept]).query(pts, k=1)[0]
    assert d.max() <= 0.2


def test_radius_downsample_edge_cases():
    assert dtu.radius_downsample(np.zeros((0, 3)), 0.2).size == 0
    same = np.zeros((5, 3))
    assert len(dtu.radius_downsample(same, 0.2)) == 1
    far = np.eye(3) * 10
    np.testing.assert_array_equal(dtu.radius_downsample(far, 0.2), [0, 1, 2])


def _write_reference(tmp_path, mask, bb, res, plane):
    savemat(tmp_path / "ObsMask1_10.mat", {"ObsMask": mask, "BB": bb, "Res": res})
    savemat(tmp_path / "Plane1.mat", {"P": np.asarray(plane, float).reshape(4, 1)})
    return dtu.load_obs_mask(tmp_path / "ObsMask1_10.mat"), dtu.load_plane(tmp_path / "Plane1.mat")


def test_mat_files_round_trip_and_errors(tmp_path):
    mask = np.zeros((4, 5, 6), dtype=np.uint8)
    mask[1, 2, 3] = 1
    obs, plane = _write_reference(tmp_path, mask, [[0, 0, 0], [3, 4, 5]], 1.0, [0, 0, 1, -2])
    assert obs.mask.dtype == bool and obs.mask.shape == (4, 5, 6) and obs.mask.sum() == 1
    np.testing.assert_array_equal(obs.bb, [[0, 0, 0], [3, 4, 5]])
    assert obs.res == 1.0
    np.testing.assert_array_equal(plane, [0, 0, 1, -2])
    savemat(tmp_path / "bad.mat", {"ObsMask": mask, "BB": np.zeros((3, 3)), "Res": 1.0})
    with pytest.raises(FormatError, match="BB must be 2x3"):
        dtu.load_obs_mask(tmp_path / "bad.mat")
    savemat(tmp_path / "noP.mat", {"Q": np.zeros(4)})
    with pytest.raises(FormatError, match="no variable 'P'"):
        dtu.load_plane(tmp_path / "noP.mat")
    (tmp_path / "junk.mat").write_bytes(b"not a mat file")
    with pytest.raises(FormatError, match="junk.mat"):
        dtu.load_obs_mask(tmp_path / "junk.mat")


def test_distances_on_hand_computed_point_set(tmp_path):
    # grid voxels 0..10 (Res 1) on each axis; observed where the x index <= 5
    mask = np.zeros((11, 11, 11), dtype=bool)
    mask[:6] = True
    obs, plane = _write_reference(tmp_path, mask, [[0, 0, 0], [10, 10, 10]], 1.0, [0, 0, 1, -1])
    rec = np.array(
        [
            [2.0, 2.0, 2.0],  # a: observed; nearest GT g1 at 1.0
            [8.0, 2.0, 2.0],  # b: in the box, not observed (completeness target only)
            [200.0, 0.0, 3.0],  # c: outside the box + margin: ignored everywhere
            [2.0, 2.0, 9.0],  # d: observed, 6.0 from g1: above max_dist 5 -> dropped
            [5.4, 5.0, 2.5],  # e: x index rounds to 5: observed; nearest g3 at ~2.04
            [5.6, 9.0, 9.0],  # f: x index rounds to 6: not observed
            [-59.0, 2.0, 2.0],  # h: inside the lower margin but off the grid
        ]
    )
    gt = np.array(
        [
            [2.0, 2.0, 3.0],  # g1 above the plane z > 1
            [8.0, 2.0, 2.5],  # g2 above; nearest target b at 0.5
            [5.0, 5.0, 0.5],  # g3 below the plane: only an accuracy target
            [200.0, 0.5, 3.0],  # g4 above; c is excluded, so nearest is > max_dist
        ]
    )
    out = dtu.dtu_distances(rec, gt, obs, plane, max_dist=5.0, patch=60.0)
    d_e = np.linalg.norm(rec[4] - gt[2])
    assert out["accuracy"] == pytest.approx((1.0 + d_e) / 2)
    assert out["completeness"] == pytest.approx((1.0 + 0.5) / 2)
    assert out["overall"] == pytest.approx(0.5 * (out["accuracy"] + out["completeness"]))
    assert out["n_in"] == 6 and out["n_in_obs"] == 3 and out["n_gt_above"] == 3
    assert out["accuracy_kept"] == pytest.approx(2 / 3)
    assert out["completeness_kept"] == pytest.approx(2 / 3)
    with pytest.raises(InputError, match="millimetres"):
        dtu.dtu_distances(rec[[1, 2]], gt, obs, plane)


def _square(lo, hi, z, n=8):
    """(n+1)^2-vertex square [lo, hi]^2 at height z."""
    t = np.linspace(lo, hi, n + 1)
    x, y = np.meshgrid(t, t, indexing="ij")
    pos = np.stack([x.ravel(), y.ravel(), np.full(x.size, z)], axis=1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    faces = np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    )
    return Mesh(pos, faces)


def test_evaluate_dtu_offset_plane_gives_the_offset(tmp_path):
    # GT: the square [0, 10]^2 mm at z = 0, observed strictly inside (border voxels off)
    mask = np.zeros((21, 21, 9), dtype=bool)
    mask[1:20, 1:20, :] = True
    obs, plane = _write_reference(tmp_path, mask, [[0, 0, -2], [10, 10, 2]], 0.5, [0, 0, 1, 1])
    g = np.linspace(0, 10, 101)
    gx, gy = np.meshgrid(g, g)
    gt = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)
    ref = dtu.DTUReference(gt, obs, plane)
    # reconstruction: a larger square 1 mm above, given in a normalized space
    scale_mat = np.diag([5.0, 5.0, 5.0, 1.0])
    scale_mat[:3, 3] = [5.0, 5.0, 0.0]
    mm = _square(-2.0, 12.0, 1.0)
    normalized = Mesh((mm.positions - [5.0, 5.0, 0.0]) / 5.0, mm.faces)
    out = dtu.evaluate_dtu(normalized, ref, DTUConfig(), scale_mat=scale_mat)
    assert out["accuracy"] == pytest.approx(1.0, abs=0.005)
    assert out["completeness"] == pytest.approx(1.0, abs=0.01)
    # the thinned reconstruction has the 0.2 mm density
    assert out["n_points"] == pytest.approx(14 * 14 / 0.2**2 * 0.9, rel=0.5)
    same = dtu.evaluate_dtu(Mesh(mm.positions - [0, 0, 1.0], mm.faces), ref)
    # what remains is the 0.2 mm sampling of the reconstruction (completeness ~0.1 mm)
    assert same["accuracy"] < 0.05 and same["completeness"] < 0.12


def test_cull_by_masks_keeps_what_the_masks_see():
    cam = Camera(50.0, 50.0, 50.0, 50.0, 100, 100, look_at([0, 0, 5.0], [0, 0, 0]))
    mesh = _square(-8.0, 8.0, 0.0, n=80)  # wider than the view at the edges
    mask = np.zeros((100, 100), dtype=bool)
    mask[:, :50] = True  # left half of the image
    kept = dtu.cull_by_masks(mesh, [cam], [mask], dilation=0)
    uv, _ = cam.project(kept.positions)
    inside = (uv >= 0).all(axis=1) & (uv < 100).all(axis=1)
    assert (uv[inside, 0] < 50).all()
    assert (~inside).any(), "vertices outside the image are kept"
    assert kept.F > 0 and kept.faces.max() < kept.V
    grown = dtu.cull_by_masks(mesh, [cam], [mask], dilation=10, dilation_width=100)
    uv2, _ = cam.project(grown.positions)
    inside2 = (uv2 >= 0).all(axis=1) & (uv2 < 100).all(axis=1)
    assert uv2[inside2, 0].max() > 55 and uv2[inside2, 0].max() < 61
    with pytest.raises(ValueError, match="mask of view"):
        dtu.cull_by_masks(mesh, [cam], [mask[:50]])


def test_dtc_chamfer_scale_units_and_squared():
    # planes 0.1 apart: sample spacing (~0.007) adds < 1% to the distances
    a, b = _square(0.0, 1.0, 0.0, n=10), _square(0.0, 1.0, 0.1, n=10)
    base = dict(samples=20_000)
    mm = chamfer_scaled(a, b, ChamferConfig(unit="mm", scale=1.0, **base))
    assert mm["chamfer"] == pytest.approx(100.0, rel=0.01)
    cm = chamfer_scaled(a, b, ChamferConfig(unit="cm", scale=0.5, **base))
    assert cm["chamfer"] == pytest.approx(5.0, rel=0.01)
    sq = chamfer_scaled(a, b, ChamferConfig(unit="mm", squared=True, reduction="sum", **base))
    assert sq["chamfer"] == pytest.approx(2e4, rel=0.02) and sq["unit"] == "mm^2"
    rel = chamfer_scaled(a, b, ChamferConfig(unit="diag", **base))
    diag = np.linalg.norm(b.positions.max(0) - b.positions.min(0))
    assert rel["chamfer"] == pytest.approx(0.1 / diag, rel=0.01)
    capped = chamfer_scaled(a, b, ChamferConfig(unit="mm", cap=4.0, **base))
    assert capped["chamfer"] == pytest.approx(4.0)
    assert mm["fscore"] == 0.0 and chamfer_scaled(a, a, ChamferConfig(**base))["fscore"] > 0.99
    with pytest.raises(ValueError, match="unit"):
        chamfer_scaled(a, b, ChamferConfig(unit="inch"))


def test_cull_and_millimetres_on_real_dtu_calibration(shared_data):
    import cv2
    import trimesh

    from mitremesh.pipeline import load_capture

    cap = load_capture(shared_data / "formats" / "dtu_scan65", downscale=4, skip_missing=True)
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=1.0)  # the NeuS unit sphere
    mesh = Mesh(np.asarray(sphere.vertices), np.asarray(sphere.faces))
    cams, masks = [v.camera for v in cap.views], [v.mask for v in cap.views]
    kept = dtu.cull_by_masks(mesh, cams, masks, dilation=24, dilation_width=1600)
    assert 0.05 * mesh.V < kept.V < 0.95 * mesh.V
    r = round(24 * cams[0].width / 1600)
    for cam, mask in zip(cams, masks):
        grown = cv2.dilate(mask.astype(np.uint8), dtu.disk_kernel(r)) > 0
        uv, z = cam.project(kept.positions)
        px = np.floor(uv).astype(int)
        inside = (z > 0) & (px >= 0).all(1) & (px[:, 0] < cam.width) & (px[:, 1] < cam.height)
        assert grown[px[inside, 1], px[inside, 0]].all()
    mm = dtu.apply_scale_mat(kept.positions, cap.meta["scale_mats"][0])
    s = cap.meta["scale_mats"][0]
    radius = np.linalg.norm(mm - s[:3, 3], axis=1)
    np.testing.assert_allclose(radius, s[0, 0], rtol=1e-6)  # the unit sphere in mm
