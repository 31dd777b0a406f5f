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
