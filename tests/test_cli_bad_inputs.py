"""Issue #14: every bad input to ``refine``, ``relight``, ``bind`` and ``init`` gives one
stderr line naming the file or field, exit code 2, no traceback, and writes nothing.

The inputs are built by :mod:`tests._bad_cli_inputs` (a 6-view 32x32 generated scene).
Each case runs through the real entry point :func:`mitremesh.cli.main` in-process (one
class per command); one test runs the installed ``mitremesh`` console script in a
subprocess. "Writes nothing" is checked on the whole folder: every file's size and mtime
is the same after the failed run (inputs untouched, no partial result left).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from mitremesh.cli import main

sys.path.insert(0, str(Path(__file__).parent))
from _bad_cli_inputs import ROOT, build_cases, snapshot, undo_read_only  # noqa: E402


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
]


class TestRefine:
    @pytest.mark.parametrize("name", _names("refine"))
    def test_bad_input(self, cases, name, capsys):
        _check(cases, name, capsys)


class TestRelight:
    @pytest.mark.parametrize("name", _names("relight"))
    def test_bad_input(self, cases, name, capsys):
        _check(cases, name, capsys)


class TestBind:
    @pytest.mark.parametrize("name", _names("bind"))
    def test_bad_input(self, cases, name, capsys):
        _check(cases, name, capsys)


class TestInit:
    @pytest.mark.parametrize("name", _names("init"))
    def test_bad_input(self, cases, name, capsys):
        _check(cases, name, capsys)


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
