"""mitremesh: texture-guided Gaussian-mesh joint optimization on Mitsuba 3 / Dr.Jit.

Importing the package has no side effects: no Mitsuba variant is set and nothing is
registered. The public API is loaded lazily, so ``import mitremesh`` stays cheap and does
not import mitsuba until a rendering function is called.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _dist_version

try:  # the one version number lives in pyproject.toml; the installed metadata carries it
    __version__ = _dist_version("mitremesh")
except PackageNotFoundError:  # pragma: no cover - a source tree that was never installed
    __version__ = "0+unknown"

# public name -> "module:attribute"
_API = {
    # data
    "Mesh": "mitremesh.mesh:Mesh",
    "Camera": "mitremesh.io.camera:Camera",
    "Capture": "mitremesh.io.capture:Capture",
    "View": "mitremesh.io.capture:View",
    "Gaussians": "mitremesh.io.gaussian_ply:Gaussians",
    # configuration
    "RefineConfig": "mitremesh.config:RefineConfig",
    "LargeStepsConfig": "mitremesh.config:LargeStepsConfig",
    "SceneConfig": "mitremesh.config:SceneConfig",
    "preset": "mitremesh.config:preset",
    # input / output
    "load_capture": "mitremesh.pipeline:load_capture",
    "load_mesh": "mitremesh.io.meshes:load_mesh",
    "save_mesh": "mitremesh.io.meshes:save_mesh",
    "read_image": "mitremesh.io.images:read_image",
    "write_image": "mitremesh.io.images:write_image",
    "load_scene": "mitremesh.render.scene_xml:load_scene",
    "load_gaussians": "mitremesh.io.gaussian_ply:load_gaussians",
    "save_gaussians": "mitremesh.io.gaussian_ply:save_gaussians",
    "make_scene": "mitremesh.scenegen:make_scene",
    # the job
    "initial_mesh": "mitremesh.init:initial_mesh",
    "refine": "mitremesh.optimize.refine:refine",
    "refine_largesteps": "mitremesh.optimize.baseline:refine_largesteps",
    "refine_to_folder": "mitremesh.pipeline:refine_to_folder",
    "remesh": "mitremesh.remesh:remesh",
    "MeshRenderer": "mitremesh.render.renderer:MeshRenderer",
    "bind_gaussians": "mitremesh.gaussians.binding:bind_gaussians",
    "deform": "mitremesh.gaussians.deform:deform",
    "render_gaussians": "mitremesh.render.gaussians:render_gaussians",
    "transfer_materials": "mitremesh.relight:transfer_materials",
    "relight": "mitremesh.relight:relight",
    "load_r3dg": "mitremesh.relight:load_r3dg",
    "fit_materials": "mitremesh.relight:fit_materials",
    "estimate_materials": "mitremesh.relight:estimate_materials",
    "export_scene": "mitremesh.relight:export_scene",
    "export_asset": "mitremesh.asset.export:export_asset",
    "make_asset": "mitremesh.asset.export:make_asset",
    "Envmap": "mitremesh.relight:Envmap",
    # evaluation
    "evaluate": "mitremesh.evaluate.harness:evaluate_mesh",
    "evaluate_mesh": "mitremesh.evaluate.harness:evaluate_mesh",
    "evaluate_dtu": "mitremesh.evaluate.dtu:evaluate_dtu",
    "chamfer_scaled": "mitremesh.evaluate.dtc:chamfer_scaled",
    "run_batch": "mitremesh.evaluate.batch:run_batch",
    "chamfer": "mitremesh.metrics:chamfer",
    "psnr": "mitremesh.metrics:psnr",
    "ssim": "mitremesh.metrics:ssim",
}


def __getattr__(name: str):
    target = _API.get(name)
    if target is None:
        raise AttributeError(f"module 'mitremesh' has no attribute {name!r}")
    mod, attr = target.split(":")
    return getattr(importlib.import_module(mod), attr)


def __dir__():
    return sorted(list(globals()) + list(_API))
