"""Surface extraction: marching cubes (scikit-image), clean-up, colours from a volume.

Fields follow one sign convention: ``extract_surface`` finds ``field == level`` with the
inside where the field is *below* the level (TSDF: negative inside) unless ``inside_above``
is set (visual hull: positive inside). Faces come out counter-clockwise seen from outside.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
from scipy import ndimage
from scipy.sparse.csgraph import connected_components

from ..errors import InputError
from ..geometry import unique_edges
from ..mesh import Mesh, compact
from ..remesh import collapse_degenerate, degenerate_faces
from .grid import VoxelGrid

log = logging.getLogger(__name__)


def cube_mask(valid: np.ndarray) -> np.ndarray:
    """(NX, NY, NZ) bool: cubes whose 8 corners are all ``valid``.

    scikit-image tests its ``mask`` at a cube's first corner only; this makes the test
    cover the whole cube, so no surface is placed against unobserved voxels.
    """
    v = np.asarray(valid, dtype=bool)
    out = v.copy()
    out[:-1] &= v[1:]
    out[:, :-1] &= out[:, 1:].copy()
    out[:, :, :-1] &= out[:, :, 1:].copy()
    return out


def extract_surface(
    field: np.ndarray,
    grid: VoxelGrid,
    level: float = 0.0,
    inside_above: bool = False,
    valid: np.ndarray | None = None,
) -> Mesh:
    """Marching cubes on ``field`` (NX, NY, NZ) sampled at ``grid``'s voxel centres.

    Args:
        field: scalar volume.
        grid: where the samples sit in world space.
        level: iso value.
        inside_above: the inside is where ``field > level`` (default: below).
        valid: (NX, NY, NZ) bool; only cubes with all corners valid produce triangles.

    Returns:
        The surface as a :class:`Mesh` in world coordinates, outward orientation.

    Raises:
        InputError: the field has no crossing of ``level`` in the valid region.
    """
    from skimage.measure import marching_cubes

    vol = np.asarray(field, dtype=np.float32)
    if inside_above:
        vol, level = -vol, -level
    # A margin of "outside" around the grid closes surfaces cut by its border.
    vol = np.pad(vol, 1, mode="constant", constant_values=max(float(vol.max()), level + 1.0))
    mask = None
    if valid is not None:
        mask = cube_mask(np.pad(np.asarray(valid, dtype=bool), 1, constant_values=True))
    lo, hi = float(vol.min()), float(vol.max())
    if not lo < level < hi:
        raise InputError(f"no surface: the volume never crosses level {level} ({lo}..{hi})")
    try:
        verts, faces, _, _ = marching_cubes(
            vol, level=level, mask=mask, gradient_direction="descent", allow_degenerate=False
        )
    except RuntimeError as e:  # skimage: "No surface found at the given iso value."
        raise InputError(f"no surface found in the volume: {e}") from None
    positions = grid.origin + grid.voxel_size * (verts.astype(np.float64) - 1.0)
    # "descent": the inside has the lower values; faces then wind outward.
    return Mesh(positions, faces.astype(np.int64))


def signed_volume(positions: np.ndarray, faces: np.ndarray) -> float:
    """Signed enclosed volume (positive for outward-facing closed surfaces)."""
    v0, v1, v2 = (positions[faces[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->i", v0, np.cross(v1, v2)).sum() / 6.0)


def clean_mesh(mesh: Mesh, min_component_fraction: float = 0.05, keep_largest: bool = False):
    """Remove small connected pieces, degenerate/duplicate faces and non-manifold faces.

    Args:
        mesh: input mesh.
        min_component_fraction: pieces with fewer faces than this fraction of the
            largest piece are dropped.
        keep_largest: keep only the largest piece.

    Returns:
        (mesh, report): cleaned mesh (unreferenced vertices removed) and a list of lines.
    """
    report: list[str] = []
    f = mesh.faces
    deg = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])
    _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
    keep = np.zeros(len(f), dtype=bool)
    keep[first] = True
    keep &= ~deg
    if (~keep).any():
        report.append(f"removed {int((~keep).sum())} degenerate or duplicate faces")
    f = f[keep]
    bad = _nonmanifold_faces(f)
    if bad.any():
        report.append(f"removed {int(bad.sum())} faces at non-manifold edges")
        f = f[~bad]
    if len(f) == 0:
        raise InputError("mesh clean-up removed every face")
    labels = face_components(mesh.V, f)
    counts = np.bincount(labels)
    largest = int(counts.argmax())
    if keep_largest:
        good = np.zeros(len(counts), dtype=bool)
        good[largest] = True
    else:
        good = counts >= min_component_fraction * counts[largest]
    dropped = int((~good).sum())
    if dropped:
        report.append(
            f"removed {dropped} of {len(counts)} connected pieces "
            f"({int(counts[~good].sum())} faces)"
        )
    f = f[good[labels]]
    used = np.zeros(mesh.V, dtype=bool)
    used[f.ravel()] = True
    out = compact(Mesh(mesh.positions, f, mesh.attrs, mesh.rules), used)
    n_deg = int(degenerate_faces(out).sum())
    if n_deg:
        out, left = collapse_degenerate(out)
        report.append(f"collapsed {n_deg - left} zero-area faces ({left} left)")
    for line in report:
        log.info("clean-up: %s", line)
    return out, report


def face_components(num_vertices: int, faces: np.ndarray) -> np.ndarray:
    """(F,) int64 label of the vertex-connected piece each face belongs to."""
    f = np.asarray(faces, dtype=np.int64)
    i = np.concatenate([f[:, 0], f[:, 1]])
    j = np.concatenate([f[:, 1], f[:, 2]])
    a = sp.coo_matrix((np.ones(len(i), dtype=np.int8), (i, j)), (num_vertices, num_vertices))
    _, vlabel = connected_components(a, directed=False)
    return vlabel[f[:, 0]].astype(np.int64)


def _nonmanifold_faces(faces: np.ndarray) -> np.ndarray:
    """(F,) bool: faces touching an edge shared by more than two faces."""
    if len(faces) == 0:
        return np.zeros(0, dtype=bool)
    edges, face_edges = unique_edges(faces)
    count = np.bincount(face_edges.ravel(), minlength=len(edges))
    return (count[face_edges] > 2).any(axis=1)


def sample_volume(volume: np.ndarray, grid: VoxelGrid, points: np.ndarray) -> np.ndarray:
    """Trilinear samples of ``volume`` (NX, NY, NZ[, C]) at (N, 3) world points.

    Returns:
        (N,) or (N, C) float64; points outside the grid take the nearest border value.
    """
    idx = grid.to_index(points).T  # (3, N)
    vol = np.asarray(volume)
    if vol.ndim == 3:
        return ndimage.map_coordinates(vol, idx, order=1, mode="nearest").astype(np.float64)
    return np.stack(
        [
            ndimage.map_coordinates(vol[..., c], idx, order=1, mode="nearest")
            for c in range(vol.shape[-1])
        ],
        axis=1,
    ).astype(np.float64)


def colors_from_volume(
    mesh: Mesh, grid: VoxelGrid, color: np.ndarray, color_weight: np.ndarray
) -> np.ndarray:
    """(V, 3) vertex colours from a fused colour volume (weight-normalized trilinear).

    Voxels without colour observations do not dilute the result; vertices with none
    around them get mid grey.
    """
    w = np.asarray(color_weight, dtype=np.float32)
    has = (w > 0).astype(np.float32)
    num = sample_volume(color * has[..., None], grid, mesh.positions)
    den = sample_volume(has, grid, mesh.positions)
    out = np.where(den[:, None] > 1e-6, num / np.maximum(den, 1e-6)[:, None], 0.5)
    return np.clip(out, 0.0, 1.0)
