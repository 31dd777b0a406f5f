"""The only entry into Mitsuba/Dr.Jit: variant choice, libLLVM discovery, plugin registration.

Importing this package does not import mitsuba; :func:`ensure` does, once per variant.
"""

from __future__ import annotations

from .llvm import BackendError, find_libllvm
from .variant import active_variant, ensure, plugin, single_threaded, track

__all__ = [
    "BackendError",
    "active_variant",
    "ensure",
    "find_libllvm",
    "plugin",
    "single_threaded",
    "track",
]
