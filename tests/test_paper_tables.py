"""scripts/paper_tables.py: --quick fills defaults, never replaces explicit options."""

from __future__ import annotations

from _scripts import load_script


def test_quick_keeps_explicit_scenes_and_iterations():
    pt = load_script("paper_tables")
    a = pt.parse_args(["--quick", "--scenes", "bumpy", "--iterations", "7"])
    assert a.scenes == ["bumpy", "band"]  # + the ablation scene
    assert a.iterations == 7 and a.res == 48
    a = pt.parse_args(["--quick", "--res", "32"])
    assert a.scenes == ["band", "cup"] and a.iterations == 60 and a.res == 32
    a = pt.parse_args([])
    assert a.scenes == ["band", "bumpy", "cup", "lit"] and (a.iterations, a.res) == (120, 64)
    a = pt.parse_args(["--scenes", "cup", "--ablation-scene", "cup"])
    assert a.scenes == ["cup"]
