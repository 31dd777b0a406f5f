"""mitremesh: texture-guided Gaussian-mesh joint optimization on Mitsuba 3 / Dr.Jit.

Importing the package has no side effects: no Mitsuba variant is set and nothing is
registered. The public API is loaded lazily, so ``import mitremesh`` stays cheap and does
not import mitsuba until a rendering function is called.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

# public name -> "module:attribute"
_API = {
    "Mesh": "mitremesh.mesh:Mesh",
    "Camera": "mitremesh.io.camera:Camera",
}


def __getattr__(name: str):
    target = _API.get(name)
    if target is None:
        raise AttributeError(f"module 'mitremesh' has no attribute {name!r}")
    mod, attr = target.split(":")
    return getattr(importlib.import_module(mod), attr)


def __dir__():
    return sorted(list(globals()) + list(_API))
