"""Geometry against ground-truth depth maps (DTC captures) instead of a GT mesh (layer 8).

A capture whose loader found per-view depth files (``capture.meta["depth_paths"]``, camera
name -> file; DTC's ``depthNNNNNNN.exr``) is evaluated by

- **depth error**: the mesh's rendered camera-space z against the GT z on pixels where
  both exist (GT depth valid and render coverage >= 0.99): mean absolute error in scene
  units and as a fraction of the GT points' bounding-box diagonal, mean relative error
  |d - d̂| / d̂, and the coverage of the GT foreground by the render;
- **Chamfer distance** of the mesh against the back-projected GT depth of all views
  (:func:`~mitremesh.evaluate.dtc.chamfer_scaled` with ``cfg.chamfer``).
"""

from __future__ import annotations

import numpy as np

from ..config import ChamferConfig
from ..errors import InputError
from ..geometry import bbox_diagonal
from ..io.depth import backproject, fit_to_camera, read_depth
from ..mesh import Mesh
from ..render.renderer import MeshRenderer
from .dtc import chamfer_scaled


def load_gt_depth(capture) -> dict[int, np.ndarray]:
    """{view index: (H, W) float32 GT z (0 = none)} of the views that have a depth file."""
    paths = capture.meta.get("depth_paths") or {}
    out = {}
    for i, v in enumerate(capture.views):
        if v.name in paths:
            if v.name in capture.meta.get("row_scale", {}):
                raise InputError(f"{paths[v.name]}: GT depth of a view with non-square pixels")
            out[i] = fit_to_camera(read_depth(paths[v.name]), v.camera, str(paths[v.name]))
    return out


def depth_metrics(
    capture,
    mesh: Mesh,
    renderer: MeshRenderer,
    gt_depth: dict[int, np.ndarray],
    chamfer: ChamferConfig,
    spp: int = 4,
) -> dict:
    """Depth error and Chamfer distance of ``mesh`` against ``gt_depth`` (module doc).

    Args:
        capture: the capture (its cameras index ``gt_depth``).
        mesh: the mesh to measure.
        renderer: a :class:`MeshRenderer` over ``capture.cameras``.
        gt_depth: output of :func:`load_gt_depth` (non-empty).
        chamfer: settings of the Chamfer distance.
        spp: samples per pixel of the depth renders.
    """
    if not gt_depth:
        raise ValueError("depth_metrics: no GT depth maps")
    ids = sorted(gt_depth)
    pts = backproject(
        [capture.views[i].camera for i in ids], [gt_depth[i] for i in ids], None, chamfer.samples
    )
    diag = bbox_diagonal(pts)
    renderer.set_mesh(mesh.positions, mesh.faces, requires_grad=False)
    err, rel, cover = [], [], []
    for i in ids:
        out = renderer.render(i, channels=("depth", "alpha"), spp=spp, seed=30_000 + i)
        gt, alpha = gt_depth[i], out["alpha"]
        valid = np.isfinite(gt) & (gt > 0)
        both = valid & (alpha >= 0.99)
        z = out["depth"][both] / alpha[both]  # depth is premultiplied by coverage
        err.append(np.abs(z - gt[both]))
        rel.append(np.abs(z - gt[both]) / gt[both])
        cover.append(both.sum() / max(1, valid.sum()))
    e = np.concatenate(err)
    return {
        "views": len(ids),
        "depth_abs": float(e.mean()) if e.size else float("nan"),
        "depth_abs_diag": float(e.mean() / diag) if e.size else float("nan"),
        "depth_rel": float(np.concatenate(rel).mean()) if e.size else float("nan"),
        "coverage": float(np.mean(cover)),
        "chamfer": chamfer_scaled(mesh, pts, chamfer),
    }
