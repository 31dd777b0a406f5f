"""Initial meshes from Gaussian splats: rendered depth vs mesh depth, TSDF of splats, errors."""

from __future__ import annotations

import numpy as np
import pytest
from _init_scene import capture_of, chamfer_mean, gt_mesh, make_views, surface_gaussians

from mitremesh.config import InitConfig
from mitremesh.errors import FormatError
from mitremesh.init import initial_mesh, mesh_from_gaussians, render_depth_frames

pytest.importorskip("mitremesh.render.gaussians")
from mitremesh.io.gaussian_ply import save_gaussians  # noqa: E402


@pytest.fixture(scope="module")
def torus(mi):
    gt = gt_mesh("torus")
    return gt, make_views(gt, n_views=8, res=48), surface_gaussians(gt, 6000)


def test_surface_gaussians_render_the_mesh_depth(torus):
    gt, views, g = torus
    cfg = InitConfig(gaussian_spp=4)
    frames = render_depth_frames(g, [v.camera for v in views[:3]], cfg)
    for f, v in zip(frames, views):
        covered, hit = f.depth > 0, v.depth > 0
        assert (covered != hit).mean() < 0.03  # silhouettes agree up to edge pixels
        err = np.abs(f.depth - v.depth)[covered & hit]
        # tangent discs on a curved surface: ~0.3% of the diagonal (1.9); storing ray
        # distance instead of z would give a median error of 0.017-0.04 here
        assert np.median(err) < 0.01 and np.percentile(err, 90) < 0.04, v.name


@pytest.mark.parametrize("depth_kind", ["median", "expected"])
def test_tsdf_of_gaussians_is_close_to_gt(torus, depth_kind):
    gt, views, g = torus
    cfg = InitConfig(voxel_size=1 / 48, gaussian_spp=4, gaussian_depth=depth_kind, color="volume")
    mesh, vol = mesh_from_gaussians(g, [v.camera for v in views], cfg)
    diag = float(np.linalg.norm(np.ptp(gt.positions, axis=0)))
    assert chamfer_mean(mesh, gt) < 0.008 * diag
    # colours fused from the splats' own rendered colour
    from _init_scene import color_field

    assert np.abs(mesh.attrs["color"] - color_field(mesh.positions)).mean() < 0.03


def test_initial_mesh_from_a_gaussian_ply(torus, tmp_path):
    gt, views, g = torus
    path = tmp_path / "point_cloud.ply"
    save_gaussians(path, g)
    cfg = InitConfig(voxel_size=1 / 40, gaussian_spp=2)
    mesh = initial_mesh(capture_of(views, held_out=[0]), "auto", gaussians_path=path, cfg=cfg)
    assert "color" in mesh.attrs and mesh.F > 1000
    assert chamfer_mean(mesh, gt) < 0.02


def test_bad_gaussian_ply_fields_give_clear_errors(torus, tmp_path):
    _, views, _ = torus
    cap = capture_of(views)
    bad = tmp_path / "bad.ply"
    bad.write_bytes(
        b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
        b"property float z\nend_header\n0 0 0\n"
    )
    with pytest.raises(FormatError, match=r"bad\.ply.*f_dc"):
        initial_mesh(cap, "gaussians", gaussians_path=bad)
    with pytest.raises(FileNotFoundError):
        initial_mesh(cap, "gaussians", gaussians_path=tmp_path / "missing.ply")
