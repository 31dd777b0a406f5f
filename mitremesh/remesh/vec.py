"""Small vectorized geometry kernels of the remesher on structure-of-arrays positions.

Gathering rows of an (N, 3) array by index is several times slower in numpy than
gathering three contiguous 1-D arrays, so the hot paths transpose positions once.
"""

from __future__ import annotations

import numpy as np


def soa(positions: np.ndarray) -> np.ndarray:
    """(3, V) contiguous copy of (V, 3) positions."""
    return np.ascontiguousarray(positions.T)


def lengths(xyz: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) distances between vertices ``a`` and ``b`` (N,) of (3, V) positions."""
    total = np.zeros(len(a))
    for x in xyz:
        d = x[a] - x[b]
        total += d * d
    return np.sqrt(total)


def triangle_normals(xyz: np.ndarray, f0: np.ndarray, f1: np.ndarray, f2: np.ndarray):
    """(3, N) unnormalized normals (length 2·area) of triangles (f0, f1, f2) (N,)."""
    x, y, z = xyz
    ax, ay, az = x[f1] - x[f0], y[f1] - y[f0], z[f1] - z[f0]
    bx, by, bz = x[f2] - x[f0], y[f2] - y[f0], z[f2] - z[f0]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx])


def norm(v: np.ndarray) -> np.ndarray:
    """(N,) lengths of (3, N) vectors."""
    return np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N,) dot products of (3, N) vectors."""
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def rows(values: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``values[index]`` along axis 0 (np.take, faster than fancy indexing for 2-D)."""
    return np.take(values, index, axis=0)
