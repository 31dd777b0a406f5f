"""``initial_mesh`` (method choice, training views only, colours), depth folders, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _init_scene import capture_of, chamfer_mean, color_field, gt_mesh, make_views

from mitremesh.config import ConfigError, InitConfig
from mitremesh.errors import FormatError, InputError
from mitremesh.init import initial_mesh, load_depth_maps, read_depth
from mitremesh.init.initial import choose_method


@pytest.fixture(scope="module")
def torus(mi):
    gt = gt_mesh("torus")
    return gt, make_views(gt, n_views=10, res=48)


CFG = InitConfig(voxel_size=1 / 40)


def test_visual_hull_uses_training_views_only_and_colours_from_photos(torus):
    gt, views = torus
    views = [type(v)(**vars(v)) for v in views]
    views[0].mask = np.zeros_like(views[0].mask)  # a held-out view would carve everything
    views[0].image = np.ones_like(views[0].image)  # ... and whiten the colours
    mesh = initial_mesh(capture_of(views, held_out=[0]), cfg=CFG)
    assert chamfer_mean(mesh, gt) < 0.03
    err = np.abs(mesh.attrs["color"] - color_field(mesh.positions))
    # hull vertices sit up to a voxel off the surface, where the colour field differs
    assert np.median(err) < 0.03


def test_method_choice_and_errors(torus, tmp_path):
    _, views = torus
    cap = capture_of(views)
    assert choose_method(cap, "auto", None, None) == "visual_hull"
    assert choose_method(cap, "auto", None, tmp_path) == "depth"
    assert choose_method(cap, "auto", tmp_path / "g.ply", tmp_path) == "gaussians"
    bare = capture_of([type(v)(**{**vars(v), "mask": None}) for v in views])
    with pytest.raises(InputError, match="no input for an initial mesh"):
        initial_mesh(bare)
    with pytest.raises(InputError, match="needs masks"):
        initial_mesh(bare, "visual_hull")
    with pytest.raises(InputError, match="needs a depth folder"):
        initial_mesh(cap, "depth")
    with pytest.raises(InputError, match="must be one of"):
        initial_mesh(cap, "poisson")
    with pytest.raises(ConfigError, match=r"voxel_size: expected in \(0, 0.5\]"):
        initial_mesh(cap, cfg=InitConfig(voxel_size=0))
    with pytest.raises(ConfigError, match="init.color"):
        initial_mesh(cap, cfg=InitConfig(color="vertex"))


def test_depth_folder_matching_resizing_and_fusion(torus, tmp_path):
    gt, views = torus
    d = tmp_path / "depth"
    d.mkdir()
    for i, v in enumerate(views):
        if i % 3 == 0:
            np.save(d / f"{v.name}.npy", v.depth)
        elif i % 3 == 1:
            np.save(d / f"depth_{i:03d}.npy", v.depth[::2, ::2])  # half size: resized
        # every third view has no depth file and is skipped
    cams = [v.camera for v in views]
    maps = load_depth_maps(d, cams, list(range(len(views))))
    assert sorted(maps) == [i for i in range(len(views)) if i % 3 != 2]
    assert all(m.shape == (48, 48) for m in maps.values())
    np.testing.assert_array_equal(maps[0], views[0].depth)
    mesh = initial_mesh(capture_of(views), "depth", depth_dir=d, cfg=CFG)
    assert chamfer_mean(mesh, gt) < 0.02


def test_depth_files_errors(torus, tmp_path):
    _, views = torus
    cams = [v.camera for v in views[:2]]
    with pytest.raises(InputError, match="depth folder not found"):
        load_depth_maps(tmp_path / "nope", cams, [0, 1])
    with pytest.raises(
        InputError, match=r"no depth file matches any view \(expected e\.g\. view_000"
    ):
        load_depth_maps(tmp_path, cams, [0, 1])
    np.save(tmp_path / "view_000.npy", np.zeros(5))
    with pytest.raises(FormatError, match=r"view_000\.npy: depth must be an \(H, W\)"):
        load_depth_maps(tmp_path, cams, [0, 1])
    np.save(tmp_path / "view_000.npy", np.zeros((48, 20)))
    with pytest.raises(FormatError, match="different aspect ratio"):
        load_depth_maps(tmp_path, cams, [0, 1])
    (tmp_path / "x.npy").write_bytes(b"not numpy")
    with pytest.raises(FormatError, match="not a readable .npy"):
        read_depth(tmp_path / "x.npy")


def test_exr_depth_round_trip(tmp_path):
    from mitremesh.io.images import exr_backend, write_image

    if exr_backend() is None:
        pytest.skip("no EXR support in this installation")
    z = np.random.default_rng(0).uniform(1, 3, (6, 8)).astype(np.float32)
    write_image(tmp_path / "view_000.exr", z)
    np.testing.assert_array_equal(read_depth(tmp_path / "view_000.exr"), z)


def _write_nerf(folder, views):
    """A NeRF capture folder (RGBA PNG, alpha = mask) following the scene contract."""
    from mitremesh.io.images import write_image

    cam = views[0].camera
    frames = []
    for v in views:
        rgba = np.concatenate([v.image, v.mask[..., None].astype(np.float32)], axis=2)
        write_image(folder / "images" / f"{v.name}.png", rgba)
        gl = v.camera.c2w @ np.diag([1.0, -1.0, -1.0, 1.0])  # OpenCV -> OpenGL axes
        frames.append({"file_path": f"images/{v.name}.png", "transform_matrix": gl.tolist()})
    meta = {
        "w": cam.width, "h": cam.height, "fl_x": cam.fx, "fl_y": cam.fy, "cx": cam.cx,
        "cy": cam.cy, "camera_angle_x": 2 * np.arctan(cam.width / 2 / cam.fx),
        "frames": frames, "held_out": [0],
    }  # fmt: skip
    (folder / "transforms.json").write_text(json.dumps(meta))


def test_cli_init(torus, tmp_path, capsys):
    pytest.importorskip("mitremesh.io.capture")
    from mitremesh.cli import main
    from mitremesh.io.meshes import load_mesh

    gt, views = torus
    _write_nerf(tmp_path, views)
    out = tmp_path / "init.ply"
    rc = main(["init", "--capture", str(tmp_path), "--masks", "--out", str(out),
               "--resolution", "40", "--quiet"])  # fmt: skip
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["method"] == "visual_hull" and summary["faces"] > 500
    mesh = load_mesh(out)
    assert chamfer_mean(mesh, gt) < 0.03 and mesh.colors is not None
    rc = main(["init", "--capture", str(tmp_path), "--depth", str(tmp_path / "none"),
               "--out", str(tmp_path / "x.ply")])  # fmt: skip
    assert rc == 2 and "depth folder not found" in capsys.readouterr().err


def test_cli_config_file_and_overrides(tmp_path):
    from mitremesh.cli import build_parser
    from mitremesh.cli.init import build_config

    (tmp_path / "init.toml").write_text('voxel_size = 0.01\ncolor = "volume"\ntruncation = 3\n')
    argv = ["init", "--capture", "c", "--out", "o.ply", "--config", str(tmp_path / "init.toml"),
            "--bounds", "-1", "-1", "-1", "1", "1", "1", "--keep-largest"]  # fmt: skip
    cfg = build_config(build_parser().parse_args(argv))
    assert (cfg.voxel_size, cfg.color, cfg.truncation) == (0.01, "volume", 3.0)
    assert tuple(cfg.bounds) == (-1, -1, -1, 1, 1, 1) and cfg.keep_largest
    cfg = build_config(build_parser().parse_args(argv + ["--resolution", "50"]))
    assert cfg.voxel_size == pytest.approx(0.02)
    (tmp_path / "bad.toml").write_text("voxels = 3\n")
    with pytest.raises(ConfigError, match="unknown key 'voxels'"):
        build_config(build_parser().parse_args(argv[:5] + ["--config", str(tmp_path / "bad.toml")]))
