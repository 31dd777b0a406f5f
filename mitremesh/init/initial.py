"""``initial_mesh``: the one entry point that turns a capture into a coarse coloured mesh.

Methods:

- ``"gaussians"``: render the splats' depth from every training view, TSDF-fuse it.
- ``"depth"``: TSDF-fuse depth maps read from a folder (format: :mod:`.from_depth`).
- ``"visual_hull"``: carve the masks.
- ``"auto"``: the first of these whose input exists (a Gaussian PLY, a depth folder, masks
  in the capture); an error when none does.

Only the capture's training views are used (held-out views stay unseen). Vertex colours
come from the photos (``cfg.color == "photos"``, with visibility), from the TSDF colour
volume (``"volume"``; the visual hull has none and falls back to the photos) or are left
out (``"none"``).
"""

from __future__ import annotations

import logging
import os

import numpy as np

from ..config import InitConfig
from ..errors import InputError
from ..mesh import Mesh
from .colors import colors_from_photos
from .from_depth import load_depth_maps, mesh_from_depth
from .from_gaussians import mesh_from_gaussians
from .grid import check_config
from .tsdf import DepthFrame
from .visual_hull import mesh_from_masks

log = logging.getLogger(__name__)

METHODS = ("auto", "visual_hull", "depth", "gaussians")


def training_views(capture) -> list[tuple[int, object]]:
    """(capture index, view) of the training views (all views when none are listed)."""
    ids = list(getattr(capture, "train_ids", None) or range(len(capture.views)))
    if not ids:
        raise InputError("capture has no views")
    return [(i, capture.views[i]) for i in ids]


def choose_method(capture, method: str, gaussians_path, depth_dir) -> str:
    """Resolve ``"auto"`` and check that the chosen method's input exists."""
    if method not in METHODS:
        raise InputError(f"initial mesh method must be one of {METHODS}, got {method!r}")
    has_masks = any(v.mask is not None for _, v in training_views(capture))
    if method == "auto":
        if gaussians_path is not None:
            return "gaussians"
        if depth_dir is not None:
            return "depth"
        if has_masks:
            return "visual_hull"
        raise InputError(
            "no input for an initial mesh: give a Gaussian PLY, a depth folder, or a capture "
            "with masks (alpha channels or mask files) for the visual hull"
        )
    if method == "gaussians" and gaussians_path is None:
        raise InputError("method 'gaussians' needs a Gaussian PLY path")
    if method == "depth" and depth_dir is None:
        raise InputError("method 'depth' needs a depth folder")
    if method == "visual_hull" and not has_masks:
        raise InputError("method 'visual_hull' needs masks in the capture; none of its "
                         "training views has one")  # fmt: skip
    return method


def initial_mesh(
    capture,
    method: str = "auto",
    gaussians_path: str | os.PathLike | None = None,
    depth_dir: str | os.PathLike | None = None,
    cfg: InitConfig | None = None,
    progress: bool = False,
) -> Mesh:
    """Build a coarse initial mesh (with per-vertex "color" unless ``cfg.color == "none"``).

    Args:
        capture: a loaded capture (``mitremesh.io.capture.load_capture``): ``views`` with
            ``camera``, ``image`` (H, W, 3), ``mask`` (H, W) bool or None, ``name``; and
            ``train_ids``.
        method: "auto", "visual_hull", "depth" or "gaussians" (module doc).
        gaussians_path: 3DGS/2DGS PLY for "gaussians".
        depth_dir: depth folder for "depth".
        cfg: grid, truncation, clean-up and colour settings.
        progress: show progress bars.

    Returns:
        The cleaned mesh in the capture's world coordinates.
    """
    cfg = cfg or InitConfig()
    check_config(cfg)
    method = choose_method(capture, method, gaussians_path, depth_dir)
    views = training_views(capture)
    cams = [v.camera for _, v in views]
    masks = [v.mask for _, v in views]
    images = [v.image for _, v in views]
    log.info("initial mesh: %s from %d training views", method, len(views))
    volume = None
    if method == "gaussians":
        mesh, volume = mesh_from_gaussians(
            gaussians_path, cams, cfg, masks, images, progress=progress
        )
    elif method == "depth":
        depths = load_depth_maps(depth_dir, cams, [i for i, _ in views], cfg.depth_scale)
        frames = [DepthFrame(v.camera, depths[i], v.mask, v.image) for i, v in views if i in depths]
        mesh, volume = mesh_from_depth(frames, cfg, progress=progress)
    else:
        if any(m is None for m in masks):
            raise InputError("visual hull: every training view needs a mask")
        mesh, _, _ = mesh_from_masks(cams, masks, cfg, progress=progress)
    if cfg.color == "photos" or (cfg.color == "volume" and "color" not in mesh.attrs):
        if cfg.color == "volume":
            log.info("initial mesh: no colour volume for %s; colouring from photos", method)
        colors, _ = colors_from_photos(mesh, cams, images, masks)
        mesh.set_attr("color", colors)
    log.info(
        "initial mesh: %d vertices, %d faces%s", mesh.V, mesh.F,
        "" if volume is None else f", TSDF grid {volume.grid.shape}",
    )  # fmt: skip
    return mesh


def mesh_summary(mesh: Mesh) -> dict:
    """Vertex/face counts and bounding box of a mesh, for reports."""
    lo, hi = mesh.positions.min(axis=0), mesh.positions.max(axis=0)
    return {
        "vertices": mesh.V,
        "faces": mesh.F,
        "bbox_min": lo.tolist(),
        "bbox_max": hi.tolist(),
        "bbox_diagonal": float(np.linalg.norm(hi - lo)),
    }
