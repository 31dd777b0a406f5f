"""The DTU evaluation protocol (layer 8, numpy + scipy).

What the official DTU evaluation does, with the same numbers (all lengths in millimetres):

1. **Cull** the reconstruction (in the normalized space of the NeuS cameras) by the views'
   masks, each dilated by a disk of 24 px at 1600x1200: a vertex survives if, in every
   view, it projects outside the image or onto the dilated mask; a face survives if its
   three vertices do (:func:`cull_by_masks`).
2. **Map back** to millimetres with ``scale_mat`` (normalized -> original, the matrix of
   ``cameras_sphere.npz``) (:func:`apply_scale_mat`).
3. **Sample** the surface densely and **down-sample** it to 0.2 mm: walking the points in a
   random order, keep a point and drop every point within 0.2 mm of it
   (:func:`radius_downsample`, vectorized as rounds of "locally first" picks, which gives
   exactly the sequential result for the same order).
4. **Mask**: points inside the ObsMask bounding box enlarged by 60 mm (its upper side by
   120 mm, as the official script does) are the *in* set; those of them whose voxel
   ``round((p - BB[0]) / Res)`` is observed in ``ObsMask`` are the *in-obs* set.
5. **Accuracy** = mean distance from the in-obs points to the GT STL points;
   **completeness** = mean distance from the GT points above the ground plane ``P``
   (``[x, y, z, 1] . P > 0``) to the in set; distances of 20 mm or more are dropped;
   **overall** = their mean (:func:`dtu_distances`).

The official files: ``ObsMask/ObsMask{scan}_10.mat`` (``ObsMask``, ``BB``, ``Res``),
``ObsMask/Plane{scan}.mat`` (``P``) and ``Points/stl/stl{scan:03d}_total.ply``.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ..config import DTUConfig
from ..errors import FormatError, InputError
from ..geometry import face_areas, sample_surface
from ..io.camera import Camera
from ..mesh import Mesh, compact

log = logging.getLogger(__name__)


@dataclass
class ObsMask:
    """The observed region of a DTU scan.

    Attributes:
        mask: (X, Y, Z) bool voxel grid, True where the structured-light scanner saw space.
        bb: (2, 3) float64, the grid's min corner (row 0) and max corner (row 1) in mm.
        res: voxel size in mm.
    """

    mask: np.ndarray
    bb: np.ndarray
    res: float


def _loadmat(path: Path) -> dict:
    from scipy.io import loadmat

    if not path.is_file():
        raise FileNotFoundError(2, "file not found", str(path))
    try:
        return loadmat(str(path))
    except Exception as e:  # scipy raises several types for a bad file
        raise FormatError(f"{path}: not a readable MATLAB .mat file ({e})") from e


def load_obs_mask(path: str | os.PathLike) -> ObsMask:
    """Read ``ObsMask{scan}_10.mat`` (variables ``ObsMask``, ``BB``, ``Res``)."""
    path = Path(path)
    data = _loadmat(path)
    missing = [k for k in ("ObsMask", "BB", "Res") if k not in data]
    if missing:
        raise FormatError(f"{path}: missing variable(s) {missing}; expected ObsMask, BB, Res")
    mask = np.asarray(data["ObsMask"]).astype(bool)
    bb = np.asarray(data["BB"], dtype=np.float64)
    res = np.asarray(data["Res"], dtype=np.float64).ravel()
    if mask.ndim != 3:
        raise FormatError(f"{path}: ObsMask must be a 3-D array, got shape {mask.shape}")
    if bb.shape != (2, 3):
        raise FormatError(f"{path}: BB must be 2x3 (min and max corner), got {bb.shape}")
    if res.size != 1 or not res[0] > 0:
        raise FormatError(f"{path}: Res must be one positive number, got {res}")
    return ObsMask(mask, bb, float(res[0]))


def load_plane(path: str | os.PathLike) -> np.ndarray:
    """Read ``Plane{scan}.mat``: the (4,) ground plane ``P`` (points above: ``[p,1].P > 0``)."""
    path = Path(path)
    data = _loadmat(path)
    if "P" not in data:
        raise FormatError(f"{path}: no variable 'P' (the ground plane)")
    p = np.asarray(data["P"], dtype=np.float64).ravel()
    if p.shape != (4,) or not np.isfinite(p).all():
        raise FormatError(f"{path}: P must hold 4 finite numbers, got shape {p.shape}")
    return p


def load_points(path: str | os.PathLike) -> np.ndarray:
    """(N, 3) float64 vertex positions of a PLY point cloud (the DTU STL points)."""
    from ..io.ply import read_ply

    path = Path(path)
    elements, _ = read_ply(path)
    v = elements.get("vertex")
    if v is None or not all(k in v for k in "xyz"):
        raise FormatError(f"{path}: no 'vertex' element with x, y, z")
    return np.stack([np.asarray(v[k], dtype=np.float64) for k in "xyz"], axis=1)


@dataclass
class DTUReference:
    """Ground truth of one scan: STL points, observation mask and ground plane."""

    points: np.ndarray  # (N, 3) mm
    obs: ObsMask
    plane: np.ndarray  # (4,)


def load_reference(dataset_dir: str | os.PathLike, scan: int) -> DTUReference:
    """The official evaluation files of ``scan`` under ``dataset_dir`` (see the module doc)."""
    root = Path(dataset_dir)
    if not root.is_dir():
        raise InputError(f"{root}: DTU evaluation folder not found (needs ObsMask/, Points/)")
    return DTUReference(
        load_points(root / "Points" / "stl" / f"stl{scan:03d}_total.ply"),
        load_obs_mask(root / "ObsMask" / f"ObsMask{scan}_10.mat"),
        load_plane(root / "ObsMask" / f"Plane{scan}.mat"),
    )


# ---------------------------------------------------------------------------------------
# Culling and units
# ---------------------------------------------------------------------------------------


def disk_kernel(radius: int) -> np.ndarray:
    """(2r+1, 2r+1) uint8 disk: pixels whose centre is within ``radius`` of the centre."""
    y, x = np.mgrid[-radius : radius + 1, -radius : radius + 1]
    return (x * x + y * y <= radius * radius).astype(np.uint8)


def cull_by_masks(
    mesh: Mesh,
    cameras: list[Camera],
    masks: list[np.ndarray],
    dilation: float = 24.0,
    dilation_width: int = 1600,
) -> Mesh:
    """Keep the part of ``mesh`` that every view sees inside its dilated mask.

    Args:
        mesh: the reconstruction in the cameras' space.
        cameras: the views (corner-origin pixel coordinates).
        masks: (H, W) bool per camera.
        dilation: disk radius in pixels at an image width of ``dilation_width``.
        dilation_width: see ``dilation`` (scaled to each camera's width).

    Returns:
        The culled mesh (faces with three kept vertices, unreferenced vertices removed).
    """
    import cv2

    if len(cameras) != len(masks) or not cameras:
        raise ValueError(f"cull_by_masks: need one mask per camera, got {len(masks)}")
    keep = np.ones(mesh.V, dtype=bool)
    for cam, mask in zip(cameras, masks):
        if mask.shape != (cam.height, cam.width):
            raise ValueError(
                f"cull_by_masks: mask of view {cam.name!r} is {mask.shape}, camera "
                f"{cam.height}x{cam.width}"
            )
        r = int(round(dilation * cam.width / dilation_width))
        grown = cv2.dilate(mask.astype(np.uint8), disk_kernel(r)) > 0 if r > 0 else mask
        uv, z = cam.project(mesh.positions)
        px = np.floor(uv).astype(np.int64)  # (V, 2) pixel column, row
        inside = (z > 0) & (px[:, 0] >= 0) & (px[:, 0] < cam.width)
        inside &= (px[:, 1] >= 0) & (px[:, 1] < cam.height)
        hit = np.zeros(mesh.V, dtype=bool)
        hit[inside] = grown[px[inside, 1], px[inside, 0]]
        keep &= hit | ~inside
    faces = mesh.faces[keep[mesh.faces].all(axis=1)]
    used = np.zeros(mesh.V, dtype=bool)
    used[faces.ravel()] = True
    return compact(Mesh(mesh.positions, faces, mesh.attrs, mesh.rules), used)


def apply_scale_mat(points: np.ndarray, scale_mat: np.ndarray) -> np.ndarray:
    """(N, 3) normalized points -> original units: ``scale_mat @ [p, 1]`` (affine part)."""
    s = np.asarray(scale_mat, dtype=np.float64)
    if s.shape != (4, 4):
        raise ValueError(f"apply_scale_mat: scale_mat must be 4x4, got {s.shape}")
    return points @ s[:3, :3].T + s[:3, 3]


# ---------------------------------------------------------------------------------------
# Sampling and down-sampling
# ---------------------------------------------------------------------------------------


def sample_dense(
    positions: np.ndarray, faces: np.ndarray, spacing: float, oversample: float = 2.0, seed=0
) -> np.ndarray:
    """Vertices plus area-weighted surface samples, ``oversample`` per ``spacing**2``.

    Returns:
        (N, 3) points (to be thinned by :func:`radius_downsample` at ``spacing``).
    """
    if not spacing > 0:
        raise ValueError(f"sample_dense: spacing must be > 0, got {spacing}")
    area = float(face_areas(positions, faces).sum()) if len(faces) else 0.0
    count = int(np.ceil(oversample * area / spacing**2))
    if count == 0:
        return np.asarray(positions, dtype=np.float64)
    pts = sample_surface(positions, faces, count, seed)[0]
    return np.concatenate([positions, pts], axis=0)


def radius_downsample(points: np.ndarray, radius: float, seed: int = 0) -> np.ndarray:
    """Indices of a thinning of ``points`` in which no two kept points are within ``radius``.

    The result is that of the sequential rule of the official script: visit the points in
    a random order (seeded); keep a point unless an earlier kept point lies within
    ``radius``. Vectorized: each round keeps every undecided point that precedes all its
    undecided neighbours, then drops the neighbours of the kept ones; about log(N) rounds.

    Args:
        points: (N, 3).
        radius: the minimum distance between kept points (pairs at exactly ``radius``
            count as neighbours).
        seed: seed of the visiting order.

    Returns:
        (M,) int64 indices into ``points``, sorted.
    """
    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.random.default_rng(seed).permutation(n)
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    pairs = cKDTree(pts).query_pairs(radius, output_type="ndarray")  # (P, 2) i < j
    # orient every pair from the earlier point to the later one
    swap = rank[pairs[:, 0]] > rank[pairs[:, 1]]
    first = np.where(swap, pairs[:, 1], pairs[:, 0])
    later = np.where(swap, pairs[:, 0], pairs[:, 1])
    state = np.zeros(n, dtype=np.int8)  # 0 undecided, 1 kept, -1 dropped
    while first.size:
        blocked = np.zeros(n, dtype=bool)
        blocked[later] = True  # has an undecided earlier neighbour
        chosen = (state == 0) & ~blocked
        state[chosen] = 1
        state[later[chosen[first]]] = -1
        live = (state[first] == 0) & (state[later] == 0)
        first, later = first[live], later[live]
    state[state == 0] = 1  # no undecided neighbour left
    return np.flatnonzero(state == 1)


# ---------------------------------------------------------------------------------------
# Distances
# ---------------------------------------------------------------------------------------


def observed(points: np.ndarray, obs: ObsMask, patch: float = 60.0) -> tuple[np.ndarray, ...]:
    """Masks of the *in* and *in-obs* points (step 4 of the module doc).

    Returns:
        (inbound (N,) bool, in_obs (N,) bool); ``in_obs`` implies ``inbound``.
    """
    lo, hi = obs.bb[0], obs.bb[1]
    inbound = np.all((points >= lo - patch) & (points < hi + 2 * patch), axis=1)
    grid = np.rint((points - lo) / obs.res).astype(np.int64)  # (N, 3) voxel index
    shape = np.asarray(obs.mask.shape)
    in_grid = inbound & np.all((grid >= 0) & (grid < shape), axis=1)
    in_obs = np.zeros(len(points), dtype=bool)
    g = grid[in_grid]
    in_obs[in_grid] = obs.mask[g[:, 0], g[:, 1], g[:, 2]]
    return inbound, in_obs


def _mean_below(d: np.ndarray, cap: float) -> float:
    kept = d[d < cap]
    return float(kept.mean()) if len(kept) else float(cap)


def dtu_distances(
    points: np.ndarray,
    gt_points: np.ndarray,
    obs: ObsMask,
    plane: np.ndarray,
    max_dist: float = 20.0,
    patch: float = 60.0,
) -> dict:
    """Accuracy, completeness and overall of down-sampled reconstruction ``points`` (mm).

    Args:
        points: (N, 3) reconstruction points, already at the evaluation density.
        gt_points: (M, 3) STL points.
        obs: the observation mask.
        plane: (4,) ground plane; GT points with ``[p, 1] . plane <= 0`` are ignored.
        max_dist: distances >= this are left out of the means.
        patch: bounding-box margin of the *in* set.

    Returns:
        dict with ``accuracy``, ``completeness``, ``overall`` (mm) and the point counts
        ``n_points``, ``n_in``, ``n_in_obs``, ``n_gt``, ``n_gt_above``, plus the
        fractions of distances kept under the cap (``accuracy_kept``, ``completeness_kept``).
    """
    pts = np.asarray(points, dtype=np.float64)
    gt = np.asarray(gt_points, dtype=np.float64)
    for name, a in (("points", pts), ("gt_points", gt)):
        if a.ndim != 2 or a.shape[1] != 3 or not len(a):
            raise ValueError(f"dtu_distances: {name} must be a non-empty (N, 3) array")
    inbound, in_obs = observed(pts, obs, patch)
    data_in, data_obs = pts[inbound], pts[in_obs]
    above = gt @ plane[:3] + plane[3] > 0
    gt_above = gt[above]
    if not len(data_obs) or not len(gt_above):
        raise InputError(
            f"DTU evaluation: {len(data_obs)} reconstruction points inside the observation "
            f"mask and {len(gt_above)} GT points above the plane; is the mesh in millimetres "
            "(scale_mat applied) and the right scan?"
        )
    d2s = cKDTree(gt).query(data_obs, k=1)[0]
    s2d = cKDTree(data_in).query(gt_above, k=1)[0]
    acc, comp = _mean_below(d2s, max_dist), _mean_below(s2d, max_dist)
    return {
        "accuracy": acc,
        "completeness": comp,
        "overall": 0.5 * (acc + comp),
        "accuracy_kept": float(np.mean(d2s < max_dist)),
        "completeness_kept": float(np.mean(s2d < max_dist)),
        "n_points": len(pts),
        "n_in": int(inbound.sum()),
        "n_in_obs": int(in_obs.sum()),
        "n_gt": len(gt),
        "n_gt_above": int(above.sum()),
        "max_dist": float(max_dist),
    }


def evaluate_dtu(
    mesh: Mesh,
    reference: DTUReference,
    cfg: DTUConfig | None = None,
    cameras: list[Camera] | None = None,
    masks: list[np.ndarray] | None = None,
    scale_mat: np.ndarray | None = None,
) -> dict:
    """The whole protocol on a mesh: cull, map to mm, sample, down-sample, distances.

    Args:
        mesh: the reconstruction, in the normalized camera space when ``scale_mat`` is
            given, else already in millimetres.
        reference: the scan's STL points, ObsMask and plane.
        cfg: protocol settings (default :class:`~mitremesh.config.DTUConfig`).
        cameras, masks: the views used for culling (skipped when None).
        scale_mat: (4, 4) normalized -> millimetres (``scale_mat_0`` of the capture).

    Returns:
        :func:`dtu_distances`'s dict plus ``vertices_culled``/``faces_culled``.
    """
    cfg = cfg or DTUConfig()
    if cameras is not None and masks is not None:
        mesh = cull_by_masks(mesh, cameras, masks, cfg.mask_dilation, cfg.dilation_width)
        if mesh.F == 0:
            raise InputError("DTU evaluation: the mask culling removed every face")
    pos = mesh.positions if scale_mat is None else apply_scale_mat(mesh.positions, scale_mat)
    dense = sample_dense(pos, mesh.faces, cfg.downsample, cfg.oversample, cfg.seed)
    pts = dense[radius_downsample(dense, cfg.downsample, cfg.seed)]
    out = dtu_distances(
        pts, reference.points, reference.obs, reference.plane, cfg.max_dist, cfg.patch
    )
    out.update(vertices_culled=mesh.V, faces_culled=mesh.F)
    return out
