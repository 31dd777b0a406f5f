"""Light textured assets (layer 8.7): decimation, UV atlas, texture baking and fine-tuning.

    result = export_asset("refined.ply", "out/", capture="scene/", faces=20_000)

Modules: :mod:`.config` (the settings), :mod:`.decimate` (pymeshlab quadric collapse,
manifold check), :mod:`.atlas` (xatlas charts, texel coverage, seam padding), :mod:`.bake`
(texels from photos or from a dense mesh), :mod:`.render` (the textured mesh through the
project's integrator), :mod:`.finetune` (texels by differentiable rendering),
:mod:`.export` (the pipeline).

Importing this package loads only the settings; the pipeline (scipy, OpenCV, the renderer)
is imported on first use of one of its names, so ``mitremesh export-asset --help`` and the
other commands do not pay for it, and a missing optional package (pymeshlab, xatlas) is
reported by :func:`mitremesh.extras.require_extra` when the pipeline runs.
"""

from __future__ import annotations

from .config import AssetConfig, FinetuneConfig

#: names of :mod:`.export`, imported on first access
_EXPORT = ("AssetResult", "asset_metrics", "export_asset", "finetune_asset", "make_asset")

__all__ = ["AssetConfig", "FinetuneConfig", *_EXPORT]


def __getattr__(name: str):
    if name in _EXPORT:
        from . import export

        return getattr(export, name)
    raise AttributeError(f"module 'mitremesh.asset' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_EXPORT))
