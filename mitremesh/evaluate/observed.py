"""Chamfer samples restricted to the observed surface (the DTU protocol's idea, layer 8).

Photos constrain only the part of an object some camera sees: the inside of a mug below
the rim's shadow line, the underside of a statue on its plinth, the far side of a scan are
guesses, before and after refinement. The DTU protocol therefore evaluates inside an
observability mask: ground-truth points the scanner saw (completeness), and reconstructed
points in the observed region (accuracy). For a ground-truth *mesh* and the capture's
cameras the same split is:

- a ground-truth sample is *observed* when at least one camera sees it: it projects into
  the image, in front of the camera, and the segment to the camera centre is not blocked
  by the ground-truth mesh itself; completeness uses the observed ground-truth samples;
- accuracy uses the reconstructed samples whose nearest ground-truth sample is observed,
  so a reconstruction error out in free space or behind a seen surface still counts (its
  nearest ground truth is what the cameras saw), while a guessed surface in a sealed or
  unseen cavity (next to ground truth no view sees) does not.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

from ..io.camera import Camera
from ..mesh import Mesh
from ..render.raycast import MeshRaycaster


def observed_mask(points: np.ndarray, gt: Mesh, cameras: Sequence[Camera]) -> np.ndarray:
    """(N,) bool: each point of ``gt``'s surface is seen by at least one camera.

    Args:
        points: (N, 3) points on the surface of ``gt``.
        gt: the mesh that occludes (the ground truth).
        cameras: the views that count (usually the training views).
    """
    if not cameras:
        raise ValueError("observed_mask: need at least one camera")
    caster = MeshRaycaster(gt.positions, gt.faces)
    pts = np.asarray(points, dtype=np.float64)
    seen = np.zeros(len(pts), dtype=bool)
    for cam in cameras:
        todo = np.flatnonzero(~seen & cam.in_view(pts))
        if len(todo):
            seen[todo[caster.visible(pts[todo], cam)]] = True
    return seen


def observed_samples(
    rec_points: np.ndarray, gt_points: np.ndarray, gt: Mesh, cameras: Sequence[Camera]
) -> tuple[np.ndarray, np.ndarray, dict]:
    """The Chamfer samples of the observed surface (see the module doc).

    Args:
        rec_points: (Na, 3) samples of the reconstruction.
        gt_points: (Nb, 3) samples of ``gt``.

    Returns:
        rec_kept (Na', 3), gt_kept (Nb', 3) and ``{"observed_gt_fraction",
        "observed_rec_fraction"}`` (the fractions kept).
    """
    seen = observed_mask(gt_points, gt, cameras)
    if not seen.any():
        raise ValueError("observed_samples: no camera sees any point of the ground truth")
    keep = seen[cKDTree(gt_points).query(rec_points, k=1)[1]]
    if not keep.any():
        raise ValueError(
            "observed_samples: no point of the reconstruction lies next to observed ground truth"
        )
    summary = {
        "observed_gt_fraction": float(seen.mean()),
        "observed_rec_fraction": float(keep.mean()),
    }
    return rec_points[keep], gt_points[seen], summary
