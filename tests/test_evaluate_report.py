"""``mitremesh eval`` on a tiny generated scene: metrics JSON, HTML report, screenshot."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from mitremesh.config import EvalConfig


@pytest.fixture(scope="module")
def scene(tmp_path_factory, mi):
    from mitremesh.scenegen import SceneConfig, make_scene

    out = tmp_path_factory.mktemp("evalscene")
    make_scene("band", out, SceneConfig(views=10, resolution=48, spp=2))
    return out


def _fake_stats() -> dict:
    steps = [
        {"step": s, "rgb": 0.2 / s, "geo": 0.01, "total": 0.2 / s + 0.01} for s in range(1, 21)
    ]
    seconds = {"total": 12.5, "render": 4.0}
    return {"steps": steps, "vertices": [[0, 1000], [10, 1400], [20, 1500]], "seconds": seconds}


def test_held_out_views_follow_the_capture_split(scene):
    from mitremesh.evaluate.harness import held_out_views
    from mitremesh.pipeline import load_capture

    cap = load_capture(scene)
    assert held_out_views(cap) == cap.test_ids == [0, 8]
    assert held_out_views(cap, every=3) == [0, 3, 6, 9]
    with pytest.raises(ValueError, match="test_every"):
        held_out_views(cap, every=-1)


def test_evaluate_mesh_ranks_gt_above_initial(scene, tmp_path):
    from mitremesh.evaluate.harness import evaluate_mesh
    from mitremesh.io.meshes import load_mesh
    from mitremesh.pipeline import load_capture

    cap = load_capture(scene)
    gt, init = load_mesh(scene / "gt.ply"), load_mesh(scene / "init.ply")
    cfg = EvalConfig(spp=2)
    cfg.chamfer.samples = 20_000
    res = evaluate_mesh(cap, gt, tmp_path, cfg, gt=gt, initial=init, stats=_fake_stats())
    ev, ini = res["render"]["evaluated"], res["render"]["initial"]
    # the GT mesh reproduces the (GT-rendered) photos far better than the coarse mesh
    assert ev["psnr_masked"] > ini["psnr_masked"] + 1.5
    assert [r["view"] for r in ev["per_view"]] == [0, 8]
    cd_gt = res["geometry"]["evaluated"]["chamfer"]["chamfer"]
    cd_init = res["geometry"]["initial"]["chamfer"]["chamfer"]
    assert cd_gt < 0.5 * cd_init  # what remains is the sampling noise of 20k samples
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["render"]["evaluated"]["psnr"] == pytest.approx(ev["psnr"])
    assert saved["evaluated"]["vertices"] == gt.V
    page = (tmp_path / "report.html").read_text()
    _check_self_contained(page, n_views=2, initial=True, plots=2)
    # labels say what each number is; the held-out table compares masked PSNR too
    for label in ("Chamfer accuracy", "Chamfer completeness", "Chamfer distance (mean)"):
        assert f">{label}<" in page
    assert "Chamfer chamfer" not in page
    head = re.search(r"<h2>Held-out views</h2><table><tr>(.*?)</tr>", page).group(1)
    cols = re.findall(r"<th[^>]*>([^<]*)</th>", head)
    assert cols == ["view", "psnr initial", "psnr", "ssim", "psnr masked initial", "psnr masked"]
    first = f"{ini['per_view'][0]['psnr_masked']:.4g}"
    assert f"<td>{first}</td>" in page
    assert "refinement time: 12.5 s" in page


def _check_self_contained(page: str, n_views: int, initial: bool, plots: int) -> None:
    srcs = re.findall(r'src="([^"]*)"', page)
    assert srcs and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert not re.search(r"(href|src)=\"?(https?:|file:|/)", page)
    assert "<script" not in page
    per_panel = 5 if initial else 3
    assert len(srcs) == n_views * per_panel + 1 + plots  # + colour bar + plots
    for s in srcs:  # every embedded picture decodes as a PNG
        import base64

        assert base64.b64decode(s.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"


def _chromium():
    from mitremesh.evaluate.report import find_chromium

    exe = find_chromium()
    if exe is None and os.geteuid() == 0 and shutil.which("apt-get"):
        env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
        try:
            subprocess.run(
                ["apt-get", "install", "-y", "-q", "chromium"],
                capture_output=True,
                timeout=600,
                env=env,
            )
        except (OSError, subprocess.TimeoutExpired):
            pass
        exe = find_chromium()
    if exe is None:
        pytest.skip("no chromium binary and it could not be installed (apt-get install chromium)")
    return exe


def test_eval_command_report_screenshot(scene, tmp_path):
    import cv2

    from mitremesh.cli import main

    exe = _chromium()
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    shutil.copy(scene / "init.ply", run_dir / "refined.ply")
    (run_dir / "stats.json").write_text(json.dumps(_fake_stats()))
    out, shot = tmp_path / "eval", tmp_path / "shot.png"
    argv = ["eval", "--capture", str(scene), "--mesh", str(run_dir / "refined.ply")]
    argv += ["--out", str(out), "--spp", "2", "--samples", "5000", "--no-scene-meshes"]
    argv += ["--gt", str(scene / "gt.ply"), "--test-every", "5"]
    assert main(argv) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["test_views"] == [0, 5] and "initial" not in metrics["render"]
    assert metrics["names"]["stats"].endswith("stats.json")  # found next to the mesh
    _check_self_contained((out / "report.html").read_text(), n_views=2, initial=False, plots=2)

    from mitremesh.evaluate.report import screenshot

    screenshot(out / "report.html", shot, width=1000, height=1400, chromium=exe)
    img = cv2.imread(str(shot))[..., ::-1].astype(np.int64)  # RGB
    assert img.shape[:2] == (1400, 1000)
    non_white = (img < 235).any(axis=-1).mean()
    assert 0.05 < non_white < 0.9, f"page looks blank or broken ({non_white:.3f} non-white)"
    # the heat maps' bright end (inferno: yellow/orange) and the renders' red stripes show
    hot = (img[..., 0] > 200) & (img[..., 1] > 150) & (img[..., 2] < 130)
    red = (img[..., 0] > 150) & (img[..., 1] < 80) & (img[..., 2] < 80)
    assert hot.sum() > 200 and red.sum() > 200


def test_eval_command_input_errors(scene, tmp_path, capsys):
    from mitremesh.cli import main

    base = ["eval", "--capture", str(scene), "--mesh", str(scene / "init.ply")]
    assert main(base + ["--out", str(tmp_path), "--dtu", str(tmp_path)]) == 2
    assert "--scan" in capsys.readouterr().err
    assert main(base[:4] + [str(tmp_path / "nope.ply"), "--out", str(tmp_path)]) == 2
    assert "nope.ply" in capsys.readouterr().err


def test_eval_command_dtu_protocol_on_fabricated_reference(scene, tmp_path):
    """--dtu/--scan read ObsMask/Plane/STL files; an uncoloured mesh gets photo colours."""
    from scipy.io import savemat

    from mitremesh.cli import main
    from mitremesh.io.meshes import load_mesh, save_mesh
    from mitremesh.io.ply import write_ply
    from mitremesh.mesh import Mesh

    gt = load_mesh(scene / "gt.ply")
    # the band's scene units are read as millimetres: observe its whole bounding box
    lo, hi = gt.positions.min(0) - 0.5, gt.positions.max(0) + 0.5
    res = 0.05
    shape = tuple(int(n) for n in np.ceil((hi - lo) / res) + 1)
    root = tmp_path / "dtu"
    (root / "ObsMask").mkdir(parents=True)
    (root / "Points" / "stl").mkdir(parents=True)
    savemat(
        root / "ObsMask" / "ObsMask3_10.mat",
        {"ObsMask": np.ones(shape, bool), "BB": np.stack([lo, hi]), "Res": res},
    )
    savemat(root / "ObsMask" / "Plane3.mat", {"P": np.array([[0.0], [1.0], [0.0], [100.0]])})
    pts = gt.positions.astype(np.float32)
    write_ply(
        root / "Points" / "stl" / "stl003_total.ply",
        {"vertex": {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]}},
    )
    plain = tmp_path / "plain.ply"
    save_mesh(plain, Mesh(gt.positions, gt.faces))
    out = tmp_path / "eval"
    argv = ["eval", "--capture", str(scene), "--mesh", str(plain), "--out", str(out)]
    argv += ["--dtu", str(root), "--scan", "3", "--spp", "2", "--no-report"]
    assert main(argv) == 0
    m = json.loads((out / "metrics.json").read_text())
    d = m["geometry"]["evaluated"]["dtu"]
    assert d["n_gt"] == gt.V and d["n_gt_above"] == gt.V
    # the GT surface against its own vertices: well below the 0.2 mm sample spacing + edges
    edge = np.linalg.norm(gt.positions[gt.faces[:, 0]] - gt.positions[gt.faces[:, 1]], axis=1)
    assert d["accuracy"] < edge.mean() and d["completeness"] < 0.2
    # scene.json supplied the initial mesh: the GT surface scores better than it
    assert d["overall"] < m["geometry"]["initial"]["dtu"]["overall"]
    assert m["render"]["evaluated"]["psnr_masked"] > 17  # colours estimated from the photos
    assert not (out / "report.html").exists()
