"""Per-vertex edge-length thresholds from ``ref_len``, tolerance ε and texture density f.

DESIGN §5/§8: ``lo = t·(1-ε)`` and ``hi = t·(1+ε)`` with the target length
``t = max(ref·φ, min(min_length, ref))`` and ``φ = max(1 - f, floor)``. The floor is our
deviation from the paper: with ``φ = 1 - f`` fully textured regions (f -> 1) would get zero
thresholds and split forever. ``min_length`` bounds how far texture shortens an edge in world
units (the refinement sets it to a pixel of its training views: a vertex colour finer than
a pixel has nothing in the photos to fit); it never lengthens an edge beyond ``ref``. An
edge (a face) uses the mean of its two (three) vertices' values.
"""

from __future__ import annotations

import numpy as np

from ..config import RemeshConfig
from ..errors import InputError
from ..mesh import Mesh


def vertex_thresholds(
    ref_len: np.ndarray,
    density: np.ndarray | None = None,
    epsilon: float = 0.5,
    floor: float = 0.2,
    min_length: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper edge-length thresholds per vertex.

    Args:
        ref_len: (V,) or (V, 1) positive reference edge lengths.
        density: (V,) or (V, 1) texture density f in [0, 1] (values outside are clipped),
            or None for f ≡ 0.
        epsilon: tolerance ε in [0, 1).
        floor: lower bound of the factor 1 - f, in (0, 1].
        min_length: lower bound (world units, >= 0) of the texture-shortened target
            ``ref·φ``; where ``ref`` itself is shorter, ``ref`` holds.

    Returns:
        lo, hi: (V,) float64 thresholds.

    Raises:
        InputError: for non-positive or non-finite ``ref_len`` or a bad ε / floor.
    """
    ref = np.asarray(ref_len, dtype=np.float64).reshape(-1)
    if not np.isfinite(ref).all() or (ref <= 0).any():
        raise InputError("attribute 'ref_len': expected finite values > 0")
    if not 0.0 <= epsilon < 1.0:
        raise InputError(f"RemeshConfig.epsilon: expected a value in [0, 1), got {epsilon}")
    if not 0.0 < floor <= 1.0:
        raise InputError(f"RemeshConfig.density_floor: expected a value in (0, 1], got {floor}")
    if not (np.isfinite(min_length) and min_length >= 0):
        raise InputError(f"remesh min_length: expected a finite length >= 0, got {min_length}")
    if density is None:
        phi = np.ones_like(ref)
    else:
        f = np.asarray(density, dtype=np.float64).reshape(-1)
        if f.shape != ref.shape:
            raise InputError(
                f"attribute 'density': expected {ref.shape[0]} values like 'ref_len', got {f.shape}"
            )
        phi = np.maximum(1.0 - np.clip(f, 0.0, 1.0), floor)
    base = np.maximum(ref * phi, np.minimum(min_length, ref))
    return base * (1.0 - epsilon), base * (1.0 + epsilon)


def mesh_thresholds(
    mesh: Mesh, cfg: RemeshConfig, min_length: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`vertex_thresholds` from the mesh's ``ref_len`` and (if enabled) ``density``.

    Raises:
        InputError: when ``mesh.attrs`` lacks a ``ref_len`` column of shape (V, 1).
    """
    ref = mesh.attrs.get("ref_len")
    if ref is None or ref.shape != (mesh.V, 1):
        got = "missing" if ref is None else f"shape {ref.shape}"
        raise InputError(
            f"mesh attribute 'ref_len': expected shape (V={mesh.V}, 1) for remeshing, got {got}"
        )
    density = mesh.attrs.get("density") if cfg.use_density else None
    return vertex_thresholds(ref, density, cfg.epsilon, cfg.density_floor, min_length)


def edge_mean(per_vertex: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(E,) mean of a (V,) per-vertex value over the endpoints of ``edges`` (E, 2)."""
    return 0.5 * (per_vertex[edges[:, 0]] + per_vertex[edges[:, 1]])


def as_vertex_array(value: float | np.ndarray, num_vertices: int, name: str) -> np.ndarray:
    """Broadcast a scalar or (V,)/(V, 1) threshold to a (V,) float64 array."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        return np.full(num_vertices, float(arr))
    arr = arr.reshape(-1)
    if arr.shape[0] != num_vertices:
        raise ValueError(f"{name}: expected a scalar or {num_vertices} values, got {arr.shape[0]}")
    return arr
