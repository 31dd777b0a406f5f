"""Optional dependencies (the ``pyproject.toml`` extras), checked before any work starts.

A feature that needs an extra calls :func:`require_extra` first, so a missing package is one
line with the pip command that installs it, not a ``ModuleNotFoundError`` after minutes of
set-up. The check looks the module up without importing it (importing ``ray`` takes
seconds).
"""

from __future__ import annotations

import importlib.util

from .errors import InputError

#: importable module -> the extra of ``pip install 'mitremesh[EXTRA]'`` that provides it
EXTRAS = {"cholespy": "largesteps", "ray": "ray", "pymeshlab": "asset", "xatlas": "asset"}


def require_extra(module: str, feature: str) -> None:
    """Raise InputError when ``module`` (one of :data:`EXTRAS`) is not installed.

    Args:
        module: the module the feature imports, e.g. ``"cholespy"``.
        feature: what needs it, as the user asked for it (``"--method largesteps"``).

    Raises:
        InputError: naming the feature, the package and the pip command.
    """
    if importlib.util.find_spec(module) is None:
        raise InputError(
            f"{feature} needs the optional package {module!r}, which is not installed: "
            f"pip install 'mitremesh[{EXTRAS[module]}]' (or pip install {module})"
        )
