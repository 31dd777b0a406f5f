"""Issues #14 and #30: every bad input to ``refine``, ``relight``, ``bind``, ``init``,
``export-scene`` and ``batch`` gives one stderr line naming the file or field, exit code 2,
no traceback, and writes nothing; faults while writing (a full disk, monkeypatched ENOSPC)
name the file and the reason and leave no result that looks finished; a second run into a
locked folder (a real second process holds the lock) is refused naming the first.

The inputs are built by :mod:`tests._bad_cli_inputs` (a 6-view 32x32 generated scene).
Each case runs through the real entry point :func:`mitremesh.cli.main` in-process (one
class per command); one test runs the installed ``mitremesh`` console script in a
subprocess. "Writes nothing" is checked on the whole folder: every file's size and mtime
is the same after the failed run (inputs untouched, no partial result left).
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from mitremesh.cli import main

sys.path.insert(0, str(Path(__file__).parent))
from _bad_cli_inputs import (  # noqa: E402
    ROOT,
    _refine,
    build_cases,
    fill_disk,
    hold_lock,
    snapshot,
    undo_read_only,
)


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bad_inputs")
    built = build_cases(tmp)
    yield tmp, built
    undo_read_only(tmp / "read_only")


def _check(cases, name: str, capsys) -> None:
    tmp, all_cases = cases
    case = all_cases[name]
    before = snapshot(tmp)
    capsys.readouterr()
    code = main(case.argv)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, err
    assert "Traceback" not in err
    assert len(lines) == 1, err
    assert lines[0].startswith(f"mitremesh {case.command}: error: "), lines[0]
    assert case.want in lines[0], lines[0]
    assert not [p for p in case.absent if p.exists()]
    assert snapshot(tmp) == before, "a failed run changed files"


def _error_line(argv: list[str], capsys) -> str:
    """Run ``argv`` in-process; its one stderr line (exit code 2, no traceback)."""
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, err
    assert "Traceback" not in err and len(lines) == 1, err
    assert lines[0].startswith(f"mitremesh {argv[0]}: error: "), lines[0]
    return lines[0]


def _no_temp_files(folder: Path) -> None:
    """No temporary file and no lock file left in ``folder``."""
    left = [p.name for p in folder.iterdir() if p.name.startswith(".") or p.suffix == ".tmp"]
    assert not left, left


#: the files of a finished run besides the checkpoint and config.toml
FINISHED = ("refined.ply", "stats.json", "before_after.png", "loss.png")


def _names(command: str) -> list[str]:
    return [n for n in CASES if n.split("_")[0] == command]


CASES = [
    "refine_dtu_singular",
    "refine_mesh_outside_views",
    "refine_empty_masks",
    "refine_out_is_capture",
    "refine_out_is_mesh",
    "refine_iterations_0",
    "refine_iterations_negative",
    "refine_out_under_file",
    "refine_out_read_only",
    "relight_envmap_not_image",
    "relight_envmap_empty_hdr",
    "bind_out_under_file",
    "bind_out_read_only",
    "init_out_under_file",
    "init_out_read_only",
    # issue #30
    "refine_photo_cut_short_png",
    "refine_photo_cut_short_jpg",
    "refine_config_lr_negative",
    "refine_config_lr_nan",
    "refine_resume_damaged_checkpoint",
    "refine_resume_other_mesh",
    "init_depth_uint16",
    "init_gaussians_empty",
]


class TestRefine:
    @pytest.mark.parametrize("name", _names("refine"))
    def test_bad_input(self, cases, name, capsys):
        _check(cases, name, capsys)

    @pytest.mark.parametrize("name", ["stats.json", "checkpoint.npz"])
    def test_disk_full_leaves_no_finished_run(self, cases, monkeypatch, capsys, name):
        """Row 1: the write fails with ENOSPC; one line names the file and "disk full", the
        temporary file is gone, no result file is left; once there is room ``--resume``
        finishes from the final checkpoint."""
        tmp = cases[0]
        out = tmp / f"o_full_{name}"
        argv = _refine(tmp / "scene", tmp / "scene" / "init.ply", out)
        full = [name]
        fill_disk(monkeypatch, full)
        line = _error_line(argv, capsys)
        assert f"{out / name}: cannot write: disk full" in line, line
        _no_temp_files(out)
        assert not [n for n in FINISHED if (out / n).exists()]
        if name == "stats.json":
            full.clear()
            assert main([*argv, "--resume"]) == 0
            assert all((out / n).is_file() for n in FINISHED)

    def test_second_run_into_a_locked_folder(self, cases, capsys, caplog):
        """Row 2: a real second process holds ``--out``: the run exits 2 naming it and
        changes nothing; once that process is killed its stale lock is taken over."""
        from mitremesh.lock import LOCK_NAME, folder_lock

        tmp = cases[0]
        out = tmp / "o_locked"
        holder = hold_lock(out)
        try:
            before = snapshot(tmp)
            line = _error_line(_refine(tmp / "scene", tmp / "scene" / "init.ply", out), capsys)
            assert f"in use by another mitremesh run (pid {holder.pid} on" in line, line
            assert snapshot(tmp) == before
        finally:
            holder.send_signal(signal.SIGKILL)
            holder.wait()
        assert (out / LOCK_NAME).is_file()  # a killed process cannot release it
        with caplog.at_level(logging.WARNING, logger="mitremesh.lock"), folder_lock(out):
            pass
        assert f"pid {holder.pid}" in caplog.text and "no longer running" in caplog.text
        assert not (out / LOCK_NAME).exists()

    def test_largesteps_without_its_extra(self, cases, monkeypatch, capsys):
        """Row 10: checked before any work, with the pip command."""
        tmp = cases[0]
        monkeypatch.setitem(sys.modules, "cholespy", None)  # as if not installed
        out = tmp / "o_largesteps"
        argv = ["refine", "--capture", str(tmp / "scene"), "--mesh", str(tmp / "scene" / "init.ply"),
                "--out", str(out), "--method", "largesteps", "--iterations", "1", "--quiet"]  # fmt: skip
        line = _error_line(argv, capsys)
        assert "--method largesteps needs the optional package 'cholespy'" in line, line
        assert "pip install 'mitremesh[largesteps]'" in line
        assert not out.exists()


class TestRelight:
    @pytest.mark.parametrize("name", _names("relight"))
    def test_bad_input(self, cases, name, capsys):
        _check(cases, name, capsys)


class TestBind:
    @pytest.mark.parametrize("name", _names("bind"))
    def test_bad_input(self, cases, name, capsys):
        _check(cases, name, capsys)

    def test_disk_full_writing_the_ply(self, cases, monkeypatch, capsys):
        tmp = cases[0]
        out = tmp / "o_bind" / "g.ply"
        out.parent.mkdir()
        fill_disk(monkeypatch, ["g.ply"])
        line = _error_line(["bind", "--mesh", str(tmp / "scene" / "init.ply"), "--out", str(out)],
                           capsys)  # fmt: skip
        assert f"{out}: cannot write: disk full (no space left on device)" in line, line
        assert not list(out.parent.iterdir())


class TestInit:
    @pytest.mark.parametrize("name", _names("init"))
    def test_bad_input(self, cases, name, capsys):
        _check(cases, name, capsys)

    def test_integer_depth_reads_through_depth_scale(self, tmp_path):
        from mitremesh.io.depth import read_depth

        np = pytest.importorskip("numpy")
        np.save(tmp_path / "d.npy", np.array([[0, 1500], [3000, 65535]], dtype=np.uint16))
        d = read_depth(tmp_path / "d.npy", scale=0.001)
        assert d.dtype == np.float32
        np.testing.assert_allclose(d, [[0, 1.5], [3.0, 65.535]], rtol=1e-6)


class TestExportScene:
    def test_disk_full_writing_scene_xml(self, cases, monkeypatch, capsys):
        tmp = cases[0]
        xml = tmp / "o_export" / "scene.xml"
        fill_disk(monkeypatch, ["scene.xml"])
        argv = ["export-scene", "--capture", str(tmp / "scene"), "--mesh",
                str(tmp / "scene" / "init.ply"), "--out", str(xml)]  # fmt: skip
        line = _error_line(argv, capsys)
        assert f"{xml}: cannot write: disk full (no space left on device)" in line, line
        # the photos, masks and mesh written before the XML are removed with it, and the
        # output folder the command made with them
        assert not xml.parent.exists(), list(xml.parent.iterdir())


class TestBatch:
    @pytest.fixture
    def manifest(self, cases):
        tmp = cases[0]
        path = tmp / "jobs.toml"
        path.write_text('out = "runs"\npreset = "fast"\neval = false\n[[job]]\nname = "band"\n'
                        'capture = "scene"\nmesh = "scene/init.ply"\n')  # fmt: skip
        return path

    def test_ray_without_its_extra(self, manifest, monkeypatch, capsys):
        monkeypatch.setitem(sys.modules, "ray", None)  # as if not installed
        line = _error_line(["batch", str(manifest), "--ray", "local", "--quiet"], capsys)
        assert "--ray needs the optional package 'ray'" in line, line
        assert "pip install 'mitremesh[ray]'" in line
        assert not (manifest.parent / "runs").exists()

    def test_job_run_by_another_process(self, manifest, capsys):
        """Row 2 for batch: the job's folder is locked by a real second process."""
        job = manifest.parent / "runs" / "band"
        holder = hold_lock(job)
        try:
            capsys.readouterr()
            code = main(["batch", str(manifest), "--quiet"])
            err = capsys.readouterr().err.strip()
        finally:
            holder.send_signal(signal.SIGKILL)
            holder.wait()
        assert code == 2, err
        assert err.startswith("mitremesh batch: error: job 'band': out ") and "\n" not in err
        assert f"in use by another mitremesh run (pid {holder.pid} on" in err, err
        assert sorted(p.name for p in job.iterdir()) == [".mitremesh.lock"]  # the holder's


@pytest.mark.parametrize("command", ["eval", "relight", "export-scene"])
def test_output_folder_in_use_by_another_process(cases, command, capsys):
    """eval, relight and export-scene take the output folder's lock as refine does: a second command
    into a folder a running one writes to is refused before any work, nothing changed."""
    tmp = cases[0]
    out = tmp / f"o_locked_{command}"
    if command == "eval":
        argv = ["eval", "--capture", str(tmp / "scene"), "--mesh",
                str(tmp / "scene" / "init.ply"), "--out", str(out)]  # fmt: skip
    elif command == "export-scene":
        argv = ["export-scene", "--capture", str(tmp / "scene"), "--mesh",
                str(tmp / "scene" / "init.ply"), "--out", str(out / "scene.xml")]  # fmt: skip
    else:
        argv = ["relight", "--mesh", str(tmp / "sphere.ply"), "--materials",
                str(tmp / "r3dg.ply"), "--envmap", "sky", "--out", str(out), "--views", "1",
                "--res", "8", "--spp", "1"]  # fmt: skip
    holder = hold_lock(out)
    try:
        before = snapshot(tmp)
        line = _error_line(argv, capsys)
        assert line.startswith(f"mitremesh {command}: error: --out "), line
        assert f"in use by another mitremesh run (pid {holder.pid} on" in line, line
        assert snapshot(tmp) == before
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()


def test_every_case_is_checked(cases):
    assert sorted(cases[1]) == sorted(CASES)


def test_console_script_exits_2(cases):
    script = Path(sys.executable).parent / "mitremesh"
    if not script.is_file():
        pytest.skip(f"no console script next to {sys.executable}")
    case = cases[1]["refine_iterations_0"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([str(script), *case.argv], capture_output=True, text=True, env=env,
                       timeout=300)  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == "mitremesh refine: error: --iterations must be >= 1, got 0"


def test_unexpected_internal_error_keeps_its_traceback(cases, monkeypatch):
    """A bug is not bad input: it propagates (exit code 1 from the console script)."""

    def broken(*args, **kwargs):
        raise ZeroDivisionError("internal bug")

    monkeypatch.setattr("mitremesh.gaussians.bind_gaussians", broken)
    tmp = cases[0]
    with pytest.raises(ZeroDivisionError):
        main(["bind", "--mesh", str(tmp / "scene" / "init.ply"), "--out", str(tmp / "g.ply")])


def test_deep_error_naming_an_input_file_is_one_line(cases, monkeypatch, capsys):
    """A RuntimeError from deep inside (as Mitsuba raises) that names a file of the command
    line is bad input: one line, exit code 2."""
    tmp = cases[0]
    mesh = str(tmp / "scene" / "init.ply")

    def deep(path, *args, **kwargs):
        raise RuntimeError(f'[PLYMesh] "{path}": unexpected end of\n  file')

    monkeypatch.setattr("mitremesh.io.meshes.load_mesh", deep)
    code = main(["bind", "--mesh", mesh, "--out", str(tmp / "g2.ply")])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err == f'mitremesh bind: error: {mesh}: [PLYMesh] "{mesh}": unexpected end of file'
    assert not (tmp / "g2.ply").exists()


def test_check_output_path_rules(tmp_path):
    from mitremesh.atomic import check_output_path
    from mitremesh.errors import InputError

    (tmp_path / "in.ply").write_text("x")
    (tmp_path / "old.ply").write_text("x")
    (tmp_path / "run").mkdir()
    assert check_output_path(tmp_path / "old.ply", [tmp_path / "in.ply"], folder=False)
    assert check_output_path(tmp_path / "run", [tmp_path / "in.ply"])  # existing folder
    assert check_output_path(tmp_path / "new" / "deeper", [])  # created later, not now
    assert not (tmp_path / "new").exists()
    for out, inputs, folder, want in [
        (tmp_path / "in.ply", [tmp_path / "in.ply"], False, "is also an input"),
        (tmp_path, [tmp_path], True, "is also an input"),
        (tmp_path / "run", [], False, "exists and is a folder"),
        (tmp_path / "in.ply" / "x.ply", [], False, "in.ply is a file, not a folder"),
    ]:
        with pytest.raises(InputError, match=want):
            check_output_path(out, inputs, folder=folder)
    with pytest.raises(InputError, match="writing in.ply there would overwrite the input"):
        check_output_path(tmp_path, [tmp_path / "in.ply"], files=("in.ply",))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.ply", "old.ply", "run"]
