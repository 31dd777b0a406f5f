"""The public API resolves lazily and importing the package has no side effects."""

from __future__ import annotations

import subprocess
import sys

import mitremesh


def test_every_public_name_resolves():
    for name in mitremesh._API:
        assert getattr(mitremesh, name) is not None, name


def test_import_sets_no_variant():
    code = "import mitremesh, sys; print('mitsuba' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.stdout.strip() == "False"


def test_cli_help_lists_commands():
    r = subprocess.run(
        [sys.executable, "-m", "mitremesh", "--help"], capture_output=True, text=True
    )
    assert r.returncode == 0
    for cmd in ("refine", "demo", "make-scene", "inspect", "init", "bind", "deform"):
        assert cmd in r.stdout, cmd
