"""Backend: libLLVM discovery before the first kernel, variant choice, plugin registration."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from mitremesh.backend import llvm


def _fake_libs(tmp_path, names):
    for n in names:
        (tmp_path / n).write_bytes(b"")
    return [str(tmp_path)]


def test_newest_usable_libllvm_is_chosen(tmp_path, monkeypatch):
    monkeypatch.delenv("DRJIT_LIBLLVM_PATH", raising=False)
    dirs = _fake_libs(tmp_path, ["libLLVM-14.so.1", "libLLVM-15.so", "libLLVM.so.19.1"])
    assert [v for v, _ in llvm.candidates(dirs)] == [19, 15, 14]
    assert llvm.find_libllvm(dirs).endswith("libLLVM.so.19.1")


def test_only_old_libllvm_gives_one_clear_error(tmp_path, monkeypatch):
    monkeypatch.delenv("DRJIT_LIBLLVM_PATH", raising=False)
    dirs = _fake_libs(tmp_path, ["libLLVM-14.so.1", "libLLVM-15.so.1"])
    with pytest.raises(llvm.BackendError, match="apt-get install -y libllvm19"):
        llvm.find_libllvm(dirs)


def test_forced_path_must_exist(monkeypatch):
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", "/nonexistent/libLLVM.so")
    with pytest.raises(llvm.BackendError, match="does not exist"):
        llvm.find_libllvm()


def test_missing_libllvm_is_reported_before_drjit_loads(tmp_path):
    """In a fresh process with no usable libLLVM, ensure() raises before importing drjit."""
    code = (
        "import sys\n"
        "from mitremesh.backend import llvm, ensure, BackendError\n"
        f"llvm.SEARCH_DIRS[:] = [{str(tmp_path)!r}]\n"
        "try:\n"
        "    ensure('llvm_ad_rgb')\n"
        "except BackendError as e:\n"
        "    print('ERR', e); print('drjit' in sys.modules); sys.exit(3)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "DRJIT_LIBLLVM_PATH"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.returncode == 3, r.stdout + r.stderr
    assert "libllvm19" in r.stdout and r.stdout.strip().endswith("False")
    assert "LLVM ERROR" not in r.stderr


def test_ensure_is_idempotent_and_registers_the_integrator(mi):
    from mitremesh import backend

    assert backend.ensure("llvm") is mi
    assert mi.variant() == "llvm_ad_rgb"
    integrator = mi.load_dict({"type": "vcolor_projective"})
    assert "vcolor" in type(integrator).__name__.lower() or integrator is not None


def test_unavailable_variant_is_a_clear_error(mi):
    import drjit as dr

    from mitremesh import backend

    if dr.has_backend(dr.JitBackend.CUDA):
        pytest.skip("a CUDA device is present")
    with pytest.raises(backend.BackendError, match="not available"):
        backend.ensure("cuda")
    with pytest.raises(backend.BackendError, match="unknown Mitsuba variant"):
        backend.ensure("nonsense_variant")
    assert mi.variant() == "llvm_ad_rgb"


def test_ensure_without_argument_keeps_the_active_variant():
    """A process that chose its variant keeps it: ensure() follows neither the default nor
    $MITREMESH_VARIANT then (here: cuda, which this machine may lack, so a switch would
    also raise)."""
    code = (
        "import os\n"
        "import mitsuba as mi\n"
        "from mitremesh import backend\n"
        "mi.set_variant('llvm_ad_rgb')\n"  # chosen by the process, not by mitremesh
        "os.environ['MITREMESH_VARIANT'] = 'cuda_ad_rgb'\n"
        "assert backend.ensure() is mi\n"
        "print('VARIANT', mi.variant(), backend.active_variant())\n"
        "mi.load_dict({'type': 'vcolor_projective'})\n"  # plugins registered for it
    )
    env = {k: v for k, v in os.environ.items() if k != "MITREMESH_VARIANT"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "VARIANT llvm_ad_rgb llvm_ad_rgb"


def test_switching_variant_with_live_objects_is_refused(mi, monkeypatch):
    import gc
    import weakref

    from mitremesh.backend import BackendError, variant
    from mitremesh.render.scene import MeshScene

    monkeypatch.setattr(variant, "_LIVE", weakref.WeakSet())  # only this test's objects
    scene = MeshScene()  # tracks itself
    with pytest.raises(BackendError, match="cannot switch the Mitsuba variant from "
                       "'llvm_ad_rgb' to 'cuda_ad_rgb': 1 object.*MeshScene"):  # fmt: skip
        variant._check_switch("llvm_ad_rgb", "cuda_ad_rgb")
    variant._check_switch("llvm_ad_rgb", "llvm_ad_rgb")  # no switch: always fine
    del scene
    gc.collect()
    variant._check_switch("llvm_ad_rgb", "cuda_ad_rgb")  # nothing alive: allowed
    assert mi.variant() == "llvm_ad_rgb"
