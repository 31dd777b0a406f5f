"""Light textured assets (layer 8.7): decimation, UV atlas, texture baking and fine-tuning.

    result = export_asset("refined.ply", "out/", capture="scene/", faces=20_000)

Modules: :mod:`.decimate` (pymeshlab quadric collapse, manifold check), :mod:`.atlas`
(xatlas charts, texel coverage, seam padding), :mod:`.bake` (texels from photos or from a
dense mesh), :mod:`.render` (the textured mesh through the project's integrator),
:mod:`.finetune` (texels by differentiable rendering), :mod:`.export` (the pipeline).
"""

from __future__ import annotations

from .export import (
    AssetConfig,
    AssetResult,
    asset_metrics,
    export_asset,
    finetune_asset,
    make_asset,
)
from .finetune import FinetuneConfig

__all__ = [
    "AssetConfig",
    "AssetResult",
    "FinetuneConfig",
    "asset_metrics",
    "export_asset",
    "finetune_asset",
    "make_asset",
]
