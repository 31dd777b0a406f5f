"""Find a libLLVM that drjit's LLVM backend can use (version >= 16) before the first kernel.

Debian's default libLLVM 14/15 makes drjit abort with "LLVM ERROR: Cannot select ..." deep
inside a kernel launch; we detect that situation up front and raise one clear error instead.
"""

from __future__ import annotations

import glob
import os
import re

MIN_VERSION = 16
DEBIAN_PACKAGE = "libllvm19"

#: Where drjit itself looks (plus a few common prefixes); tests may replace this list.
SEARCH_DIRS = [
    "/usr/lib/x86_64-linux-gnu",
    "/usr/lib/aarch64-linux-gnu",
    "/usr/lib64",
    "/usr/lib",
    "/usr/local/lib",
    "/opt/homebrew/opt/llvm/lib",
    "/usr/local/opt/llvm/lib",
]


class BackendError(RuntimeError):
    """The Mitsuba/Dr.Jit backend cannot run on this machine (message says how to fix it)."""


def _version_of(path: str) -> int | None:
    name = os.path.basename(path)
    m = re.search(r"libLLVM[-.]?(\d+)", name) or re.search(r"libLLVM\.so\.(\d+)", name)
    if m:
        return int(m.group(1))
    # e.g. /usr/lib/llvm-19/lib/libLLVM.so
    m = re.search(r"llvm-(\d+)", path)
    return int(m.group(1)) if m else None


def candidates(search_dirs: list[str] | None = None) -> list[tuple[int, str]]:
    """All libLLVM shared libraries found, as (major version, path), newest first."""
    dirs = SEARCH_DIRS if search_dirs is None else search_dirs
    found: dict[str, int] = {}
    for d in dirs:
        patterns = [os.path.join(d, "libLLVM*.so*"), os.path.join(d, "libLLVM*.dylib")]
        patterns.append(os.path.join(d, "llvm-*", "lib", "libLLVM*.so*"))
        for pattern in patterns:
            for path in glob.glob(pattern):
                v = _version_of(path)
                if v is not None and os.path.isfile(path):
                    found.setdefault(os.path.realpath(path), v)
    return sorted(((v, p) for p, v in found.items()), reverse=True)


def find_libllvm(search_dirs: list[str] | None = None) -> str:
    """Return the path drjit should load, setting nothing.

    ``DRJIT_LIBLLVM_PATH`` wins when set (it must exist). Otherwise the newest libLLVM with
    major version >= 16 is returned.

    Raises:
        BackendError: no usable libLLVM exists; the message names the package to install.
    """
    forced = os.environ.get("DRJIT_LIBLLVM_PATH")
    if forced:
        if not os.path.isfile(forced):
            raise BackendError(
                f"DRJIT_LIBLLVM_PATH={forced!r} does not exist; unset it or point it at a "
                f"libLLVM >= {MIN_VERSION} (e.g. install the Debian package {DEBIAN_PACKAGE})"
            )
        return forced
    found = candidates(search_dirs)
    good = [(v, p) for v, p in found if v >= MIN_VERSION]
    if not good:
        have = ", ".join(f"{p} (LLVM {v})" for v, p in found) or "none"
        raise BackendError(
            f"drjit's LLVM backend needs libLLVM >= {MIN_VERSION}; found: {have}. "
            f"Install it with: apt-get install -y {DEBIAN_PACKAGE}  "
            "(or set DRJIT_LIBLLVM_PATH to a libLLVM >= 16)"
        )
    return good[0][1]


def configure_libllvm(search_dirs: list[str] | None = None) -> str:
    """Point drjit at a usable libLLVM through ``DRJIT_LIBLLVM_PATH``; returns the path."""
    path = find_libllvm(search_dirs)
    os.environ["DRJIT_LIBLLVM_PATH"] = path
    return path
