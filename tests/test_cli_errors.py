"""Bad input to ``mitremesh inspect`` gives one stderr line naming the file, exit code 2.

Every case runs ``python -m mitremesh inspect ...`` in a subprocess (all started at once,
then collected) and checks: exit code 2, exactly one non-empty stderr line, the offending
file named in it, and no traceback.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mitremesh.io.camera import orbit_cameras
from mitremesh.io.cameras import save_nerf
from mitremesh.io.colmap import save_colmap
from mitremesh.io.images import write_image
from mitremesh.io.meshes import save_mesh
from mitremesh.io.ply import write_ply
from mitremesh.mesh import Mesh

ROOT = Path(__file__).resolve().parents[1]


def _tetra() -> Mesh:
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    return Mesh(pos, [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def _nerf(root: Path, n: int = 3) -> None:
    cams = orbit_cameras(n, 2.0, 16, 12)
    for c in cams:
        write_image(root / "images" / f"{c.name}.png", np.full((12, 16, 3), 0.5))
    save_nerf(root / "transforms.json", cams, [f"images/{c.name}.png" for c in cams])


def _cases(tmp: Path) -> dict[str, tuple[list[str], str]]:
    """name -> (inspect arguments, text the error line must contain)."""
    cases = {}
    cases["missing_mesh"] = (["--mesh", str(tmp / "nope.ply")], "nope.ply")
    cases["missing_capture"] = (["--capture", str(tmp / "no_such_dir")], "no_such_dir")

    bad_json = tmp / "bad_json"
    _nerf(bad_json)
    (bad_json / "transforms.json").write_text('{"frames": [{"file_path": "a",]}')
    cases["malformed_json"] = (["--capture", str(bad_json)], "transforms.json: malformed JSON")

    count = tmp / "count"
    _nerf(count, n=4)
    (count / "images" / "view_001.png").unlink()
    cases["image_count"] = (["--capture", str(count)], "transforms.json: 1 of 4 cameras")

    corrupt_img = tmp / "corrupt_img"
    _nerf(corrupt_img)
    (corrupt_img / "images" / "view_002.png").write_bytes(b"\x89PNG\r\n\x1a\n broken")
    cases["corrupt_image"] = (["--capture", str(corrupt_img)], "view_002.png")

    save_mesh(tmp / "ok.ply", _tetra())
    data = (tmp / "ok.ply").read_bytes()
    (tmp / "truncated.ply").write_bytes(data[:-5])
    cases["truncated_ply"] = (
        ["--mesh", str(tmp / "truncated.ply")],
        "truncated.ply: element 'face'",
    )
    (tmp / "corrupt.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex x\n")
    cases["corrupt_ply"] = (["--mesh", str(tmp / "corrupt.ply")], "corrupt.ply")
    (tmp / "notply.ply").write_bytes(bytes(range(256)))
    cases["not_ply"] = (["--mesh", str(tmp / "notply.ply")], "notply.ply: not a PLY file")

    m = _tetra()
    cols = {k: m.positions[:, i].astype(np.float32) for i, k in enumerate("xyz")}
    faces = m.faces.astype(np.int32)
    faces[2, 1] = 9
    write_ply(tmp / "index.ply", {"vertex": cols, "face": {"vertex_indices": faces}})
    cases["face_index"] = (["--mesh", str(tmp / "index.ply")], "index.ply: face indices must lie")

    (tmp / "bad.xml").write_text('<scene version="3.0.0"><sensor type="perspective">')
    cases["bad_scene"] = (["--scene", str(tmp / "bad.xml")], "bad.xml: Mitsuba cannot load")
    cases["no_input"] = ([], "give --capture")

    colmap_bin = tmp / "colmap_bin" / "sparse" / "0"
    save_colmap(colmap_bin, orbit_cameras(2, 2.0, 16, 12), ["a.png", "b.png"], binary=True)
    (colmap_bin / "cameras.bin").write_bytes((colmap_bin / "cameras.bin").read_bytes()[:-3])
    cases["colmap_bin_truncated"] = (
        ["--capture", str(tmp / "colmap_bin")],
        "cameras.bin: truncated at byte",
    )
    dtc = tmp / "dtc" / "images"
    dtc.mkdir(parents=True)
    (dtc / "CameraRig.json").write_text('{"intrinsic": {"width": 16, "height": 12, "fov": 40}}')
    cases["dtc_rig"] = (["--capture", str(tmp / "dtc")], "CameraRig.json: needs 'intrinsic'")
    return cases


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cli")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = {}
    for name, (args, want) in _cases(tmp).items():
        cmd = [sys.executable, "-m", "mitremesh", "inspect", *args]
        procs[name] = (subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True), want)  # fmt: skip
    out = {}
    for name, (p, want) in procs.items():
        stdout, stderr = p.communicate(timeout=120)
        out[name] = (p.returncode, stdout, stderr, want)
    ok_mesh = tmp / "ok.ply"
    good = subprocess.run(
        [sys.executable, "-m", "mitremesh", "inspect", "--mesh", str(ok_mesh)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    out["_ok"] = (good.returncode, good.stdout, good.stderr, "")
    return out


CASES = [
    "missing_mesh",
    "missing_capture",
    "malformed_json",
    "image_count",
    "corrupt_image",
    "truncated_ply",
    "corrupt_ply",
    "not_ply",
    "face_index",
    "bad_scene",
    "no_input",
    "colmap_bin_truncated",
    "dtc_rig",
]


@pytest.mark.parametrize("case", CASES)
def test_bad_input_is_one_line_exit_2(results, case):
    rc, stdout, stderr, want = results[case]
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert "Traceback" not in stderr, stderr
    assert rc == 2, (rc, stderr)
    assert len(lines) == 1, stderr
    assert lines[0].startswith("mitremesh inspect: error: "), lines[0]
    assert want in lines[0], lines[0]


def test_good_input_prints_a_summary(results):
    rc, stdout, stderr, _ = results["_ok"]
    assert rc == 0, stderr
    assert "vertices     4" in stdout and "faces        4" in stdout and "euler char.  2" in stdout


def test_every_case_is_checked(tmp_path):
    assert sorted(_cases(tmp_path)) == sorted(CASES)
