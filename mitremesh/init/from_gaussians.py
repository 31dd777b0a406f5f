"""Initial meshes from Gaussian splats: render depth per view, then TSDF fusion.

The Gaussians (a 3DGS/2DGS PLY or a :class:`~mitremesh.io.gaussian_ply.Gaussians`) are
ray traced from every training camera with Mitsuba's ``ellipsoids`` shape
(:class:`~mitremesh.render.gaussians.GaussianRenderer`). Pixels whose accumulated opacity
is below ``cfg.gaussian_alpha`` hold no surface: they carve free space like background
pixels of a depth map. Where the capture has masks, pixels outside them carve too. The
rest follows :func:`~mitremesh.init.from_depth.mesh_from_depth`.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from tqdm import tqdm

from ..config import InitConfig
from ..errors import InputError
from ..io.camera import Camera
from ..io.gaussian_ply import Gaussians, load_gaussians
from ..mesh import Mesh
from .from_depth import mesh_from_depth
from .grid import check_config
from .tsdf import DepthFrame, TSDFVolume

log = logging.getLogger(__name__)


def render_depth_frames(
    gaussians: Gaussians | str | os.PathLike,
    cameras: Sequence[Camera],
    cfg: InitConfig | None = None,
    masks: Sequence[np.ndarray | None] | None = None,
    images: Sequence[np.ndarray | None] | None = None,
    progress: bool = False,
) -> list[DepthFrame]:
    """Render z-depth of the Gaussians from every camera as TSDF input.

    Args:
        gaussians: the splats or the path of their PLY file.
        cameras: the views.
        cfg: ``gaussian_spp``, ``gaussian_alpha`` and ``gaussian_depth`` are used.
        masks: optional (H, W) bool masks per view (None entries allowed).
        images: optional (H, W, 3) photos per view for colour fusion; None uses the
            Gaussians' own rendered colour.
        progress: show a progress bar.

    Returns:
        One :class:`DepthFrame` per camera; depth 0 where the opacity is too low.
    """
    from ..render.gaussians import GaussianRenderer

    cfg = cfg or InitConfig()
    check_config(cfg)
    g = gaussians if isinstance(gaussians, Gaussians) else load_gaussians(gaussians)
    if len(g.means) == 0:
        source = gaussians if not isinstance(gaussians, Gaussians) else "the Gaussians"
        raise InputError(f"{source}: holds 0 Gaussians; expected a 3DGS PLY with splats")
    key = "median_depth" if cfg.gaussian_depth == "median" else "depth"
    masks = [None] * len(cameras) if masks is None else list(masks)
    images = [None] * len(cameras) if images is None else list(images)
    kwargs = {}
    if key == "median_depth" and all(im is not None for im in images):
        # Neither the median depth (T = 0.5) nor the coverage test (1 - T >= alpha) needs
        # the ray past this transmittance, and the rendered colour is not used: stopping
        # early is 2-3x faster than compositing down to T = 0.01.
        kwargs["min_transmittance"] = min(0.25, 0.5 * (1.0 - cfg.gaussian_alpha))
    renderer = GaussianRenderer(g, **kwargs)
    frames = []
    for cam, mask, image in tqdm(
        list(zip(cameras, masks, images)), desc="gaussian depth", disable=not progress
    ):
        out = renderer.render(cam, spp=cfg.gaussian_spp, channels=("rgb", key, "alpha"))
        depth = np.where(out["alpha"] >= cfg.gaussian_alpha, out[key], 0.0)
        if image is None:
            # rgb is premultiplied over black: un-premultiply for the surface colour
            a = np.maximum(out["alpha"], 1e-6)[..., None]
            image = np.clip(out["rgb"] / a, 0.0, 1.0)
        frames.append(DepthFrame(cam, depth, mask, image))
    return frames


def mesh_from_gaussians(
    gaussians: Gaussians | str | os.PathLike,
    cameras: Sequence[Camera],
    cfg: InitConfig | None = None,
    masks: Sequence[np.ndarray | None] | None = None,
    images: Sequence[np.ndarray | None] | None = None,
    progress: bool = False,
) -> tuple[Mesh, TSDFVolume]:
    """Gaussian splats -> rendered depth -> TSDF -> cleaned marching-cubes mesh.

    Arguments as :func:`render_depth_frames`. Returns (mesh, volume); the mesh carries
    "color" from the colour volume when ``cfg.color == "volume"``.
    """
    cfg = cfg or InitConfig()
    frames = render_depth_frames(gaussians, cameras, cfg, masks, images, progress)
    covered = float(np.mean([(f.depth > 0).mean() for f in frames]))
    if covered == 0:
        source = gaussians if not isinstance(gaussians, Gaussians) else "the Gaussians"
        raise InputError(
            f"{source}: the Gaussians cover no pixel of any training view (opacity >= "
            f"gaussian_alpha {cfg.gaussian_alpha}); expected splats in front of the cameras"
        )
    log.info("Gaussian depth: %d views, %.1f%% of pixels with a surface", len(frames),
             100 * covered)  # fmt: skip
    # rendered depth is camera-space z whatever the depth-folder setting says
    return mesh_from_depth(frames, replace(cfg, depth_is_ray_distance=False), progress=progress)
