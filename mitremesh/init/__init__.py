"""Initial meshes (layer 8): TSDF fusion of depth maps or rendered Gaussian splats, visual
hulls from masks, marching cubes and clean-up.

Importing this package loads numpy code only; Mitsuba is imported when Gaussians are
rendered or vertices are coloured from the photos (visibility ray tests).

Main entry: :func:`initial_mesh` (capture -> coloured :class:`~mitremesh.mesh.Mesh`).
Array-level building blocks: :func:`fuse_tsdf`, :func:`carve`, :func:`extract_surface`,
:func:`clean_mesh`, :func:`mesh_from_depth`, :func:`mesh_from_masks`,
:func:`mesh_from_gaussians`, :func:`colors_from_photos`.
"""

from __future__ import annotations

from .colors import colors_from_photos
from .extract import clean_mesh, colors_from_volume, extract_surface
from .from_depth import load_depth_maps, mesh_from_depth, read_depth
from .from_gaussians import mesh_from_gaussians, render_depth_frames
from .grid import VoxelGrid
from .initial import METHODS, initial_mesh
from .tsdf import DepthFrame, TSDFVolume, fuse_tsdf
from .visual_hull import carve, mesh_from_masks

__all__ = [
    "METHODS",
    "DepthFrame",
    "TSDFVolume",
    "VoxelGrid",
    "carve",
    "clean_mesh",
    "colors_from_photos",
    "colors_from_volume",
    "extract_surface",
    "fuse_tsdf",
    "initial_mesh",
    "load_depth_maps",
    "mesh_from_depth",
    "mesh_from_gaussians",
    "mesh_from_masks",
    "read_depth",
    "render_depth_frames",
]
