"""Relighting (layer 8): material clouds -> per-vertex PBR materials -> env-map renders.

Importing this package does not import mitsuba; rendering functions call
``backend.ensure()`` when they run.
"""

from __future__ import annotations

from .export import export_scene
from .finetune import estimate_materials, fit_materials
from .pipeline import RelightResult, load_materials, relight, render_relit
from .r3dg import MaterialCloud, load_material_gaussians, load_r3dg, save_r3dg
from .scene import Envmap, MaterialScene, envmap_to_world
from .transfer import TransferReport, transfer_materials

__all__ = [
    "Envmap",
    "MaterialCloud",
    "MaterialScene",
    "RelightResult",
    "TransferReport",
    "envmap_to_world",
    "estimate_materials",
    "export_scene",
    "fit_materials",
    "load_material_gaussians",
    "load_materials",
    "load_r3dg",
    "relight",
    "render_relit",
    "save_r3dg",
    "transfer_materials",
]
