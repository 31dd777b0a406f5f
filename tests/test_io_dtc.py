"""DTC object layout: cameras, 16-bit RGBA masks, GT depth for init --depth and eval.

The fixture writes a DTC folder of an analytic sphere (ray-sphere intersection per pixel:
photo, mask, camera-z depth with 1e10 background, normals), so the GT is exact.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mitremesh.config import ChamferConfig, InitConfig
from mitremesh.errors import FormatError, InputError
from mitremesh.io.camera import orbit_cameras
from mitremesh.io.cameras import GL_TO_CV
from mitremesh.io.capture import detect_format
from mitremesh.io.images import write_image
from mitremesh.mesh import Mesh
from mitremesh.pipeline import load_capture

R = 0.6
W, H, FOV = 48, 36, 40.0


def _sphere_maps(cam):
    o, d = cam.pixel_rays()  # (HW, 3) each
    b = (o * d).sum(1)
    disc = b * b - ((o * o).sum(1) - R * R)
    hit = disc > 0
    t = -b - np.sqrt(np.maximum(disc, 0))
    p = o + t[:, None] * d
    z = np.where(hit, cam.to_camera(p)[:, 2], 1e10)
    n = np.where(hit[:, None], p / R, 0)
    rgb = np.where(hit[:, None], 0.5 + 0.4 * n, 0.0)
    shape = (cam.height, cam.width)
    return rgb.reshape(*shape, 3), hit.reshape(shape), z.reshape(shape), n.reshape(*shape, 3)


def write_dtc(root, n=6):
    cams = orbit_cameras(n, 2.2, W, H, fov_deg=FOV)
    rig = {"intrinsic": {"width": W, "height": H, "fov": FOV}, "to_world": []}
    d = root / "images" / "rgb"
    for k, cam in enumerate(cams):
        rig["to_world"].append((cam.c2w @ GL_TO_CV).tolist())  # OpenCV -> OpenGL axes
        rgb, hit, z, n = _sphere_maps(cam)
        write_image(d / f"rgb{k:07d}.png", rgb)
        m16 = np.full((H, W, 4), 65535, np.uint16)
        m16[..., :3] = hit[..., None] * 65535  # the mask in RGB, constant alpha
        write_image(d / f"mask{k:07d}.png", m16, bits=16)
        write_image(d / f"depth{k:07d}.exr", np.repeat(z[..., None], 3, 2).astype(np.float32))
        write_image(d / f"normal{k:07d}.exr", n.astype(np.float32))
    (root / "images" / "CameraRig.json").write_text(json.dumps(rig))
    return cams


@pytest.fixture(scope="module")
def dtc(tmp_path_factory):
    root = tmp_path_factory.mktemp("dtc_obj")
    return root, write_dtc(root)


def test_dtc_cameras_masks_and_files(dtc):
    root, cams = dtc
    assert detect_format(root) == "dtc"
    cap = load_capture(root)
    assert cap.meta["format"] == "dtc" and len(cap.views) == 6
    f = 0.5 * W / math.tan(math.radians(FOV) / 2)
    pts = np.random.default_rng(0).uniform(-0.4, 0.4, (8, 3))
    rig = json.loads((root / "images" / "CameraRig.json").read_text())
    for k, v in enumerate(cap.views):
        assert v.name == f"rgb{k:07d}"
        assert (v.camera.fx, v.camera.fy, v.camera.cx, v.camera.cy) == (f, f, W / 2, H / 2)
        # raw OpenGL math: camera looks down -z with y up
        m = np.asarray(rig["to_world"][k])
        pc = (pts - m[:3, 3]) @ m[:3, :3]
        raw = np.stack([W / 2 + f * pc[:, 0] / -pc[:, 2], H / 2 - f * pc[:, 1] / -pc[:, 2]], 1)
        np.testing.assert_allclose(v.camera.project(pts)[0], raw, atol=1e-9)
        _, hit, _, _ = _sphere_maps(cams[k])
        np.testing.assert_array_equal(v.mask, hit)
        assert cap.meta["depth_paths"][v.name].name == f"depth{k:07d}.exr"
        assert cap.meta["normal_paths"][v.name].name == f"normal{k:07d}.exr"
    assert cap.meta["scene_scale"] == pytest.approx(2.2, rel=1e-6)


def test_dtc_depth_initializes_a_mesh(dtc, mi):
    from mitremesh.init import initial_mesh

    root, _ = dtc
    cap = load_capture(root)
    mesh = initial_mesh(cap, "depth", depth_dir=root / "images" / "rgb", cfg=InitConfig(1 / 40))
    r = np.linalg.norm(mesh.positions, axis=1)
    assert np.median(np.abs(r - R)) < 0.01  # the unseen bottom cap is filled by carving


def test_dtc_eval_depth_error_and_chamfer(dtc, mi):
    from mitremesh.evaluate.gt_depth import depth_metrics, load_gt_depth
    from mitremesh.procedural.meshing import sdf_mesh
    from mitremesh.render.renderer import MeshRenderer

    root, _ = dtc
    cap = load_capture(root)
    gt = load_gt_depth(cap)
    assert sorted(gt) == list(range(6)) and (gt[0] == 0).any()  # 1e10 -> no depth
    renderer = MeshRenderer(cap.cameras)
    cfg = ChamferConfig(samples=20_000)
    out = {}
    for rad in (R, 1.1 * R):
        pos, faces = sdf_mesh(
            lambda p, r=rad: np.linalg.norm(p, axis=1) - r, -np.ones(3), np.ones(3), 0.04
        )
        out[rad] = depth_metrics(cap, Mesh(pos, faces), renderer, gt, cfg, spp=4)
    good, bad = out[R], out[1.1 * R]
    assert good["depth_abs"] < 0.01 and good["coverage"] > 0.95
    # the GT depth covers what the cameras saw: completeness is tight, accuracy also
    # counts the sphere's unseen bottom cap
    assert good["chamfer"]["completeness"] < 0.01 and good["chamfer"]["chamfer"] < 0.02
    assert bad["depth_abs"] > 0.04 and bad["chamfer"]["completeness"] > 0.05


def test_dtc_bad_input(tmp_path):
    write_dtc(tmp_path, n=2)
    rig_file = tmp_path / "images" / "CameraRig.json"
    rig = json.loads(rig_file.read_text())
    rig_file.write_text(json.dumps({"intrinsic": rig["intrinsic"]}))
    with pytest.raises(FormatError, match=r"CameraRig\.json: needs 'intrinsic' and 'to_world'"):
        load_capture(tmp_path)
    rig_file.write_text(json.dumps({**rig, "to_world": rig["to_world"] * 2}))
    with pytest.raises(InputError, match="4 cameras in 'to_world' but 2 rgbNNNNNNN images"):
        load_capture(tmp_path)
    rig_file.write_text(json.dumps({**rig, "intrinsic": {"width": 48, "height": 36}}))
    with pytest.raises(FormatError, match="'width', 'height', 'fov'"):
        load_capture(tmp_path)


def test_dtc_evaluate_mesh_reports_gt_depth(dtc, mi, tmp_path):
    from mitremesh.config import EvalConfig
    from mitremesh.evaluate.harness import evaluate_mesh
    from mitremesh.procedural.meshing import sdf_mesh

    root, _ = dtc
    cap = load_capture(root)
    pos, faces = sdf_mesh(lambda p: np.linalg.norm(p, axis=1) - R, -np.ones(3), np.ones(3), 0.05)
    mesh = Mesh(pos, faces, {"color": 0.5 + 0.4 * pos / R})
    cfg = EvalConfig(spp=2)
    cfg.chamfer.samples = 10_000
    res = evaluate_mesh(cap, mesh, tmp_path, cfg, write_report=False)
    geo = res["geometry"]["evaluated"]["gt_depth"]
    assert geo["views"] == 6 and geo["depth_abs"] < 0.01
    assert json.loads((tmp_path / "metrics.json").read_text())["geometry"]["evaluated"]["gt_depth"]
