"""Meshes from signed distance functions: marching cubes, smoothing, TSDF-like coarse meshes.

The coarse initial mesh imitates what a Gaussian-splatting reconstruction followed by TSDF
fusion gives: marching cubes on a coarse grid (about 1/64 of the object size) of a *biased*
distance field (a seeded, smooth, mostly outward error field stands in for the fusion
error), Taubin-smoothed, with colours blurred over the mesh. The error field's amplitude is
searched so that the mean Chamfer distance to the ground truth lands near a target fraction
of the GT bounding-box diagonal; the search is deterministic for a given seed.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np
from skimage.measure import marching_cubes

from ..geometry import bbox_diagonal, uniform_laplacian
from ..mesh import Mesh, MeshError, validate
from ..metrics import chamfer

log = logging.getLogger(__name__)

SDF = Callable[[np.ndarray], np.ndarray]

_CHUNK = 1 << 18  # points per SDF evaluation (bounds the (N, K) temporaries)


def eval_chunked(fn: SDF, points: np.ndarray) -> np.ndarray:
    """``fn`` applied to (N, 3) ``points`` in chunks; returns the concatenated results."""
    if len(points) <= _CHUNK:
        return fn(points)
    return np.concatenate([fn(points[i : i + _CHUNK]) for i in range(0, len(points), _CHUNK)])


def grid_points(
    lo: np.ndarray, hi: np.ndarray, cell: float
) -> tuple[np.ndarray, tuple, np.ndarray]:
    """Regular grid of spacing ``cell`` covering [lo, hi] padded by two cells.

    Returns:
        points (N, 3) in C order of the grid, the grid shape (nx, ny, nz), origin (3,).
    """
    lo = np.asarray(lo, dtype=np.float64) - 2 * cell
    hi = np.asarray(hi, dtype=np.float64) + 2 * cell
    n = np.ceil((hi - lo) / cell).astype(int) + 1
    if np.prod(n) > 600**3:
        raise ValueError(f"grid_points: grid {tuple(n)} is too large (cell {cell:g})")
    axes = [lo[i] + cell * np.arange(n[i]) for i in range(3)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return points, tuple(int(k) for k in n), lo


def grid_mesh(values: np.ndarray, origin: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Marching cubes of the zero level set of grid ``values`` (nx, ny, nz), negative inside.

    Returns:
        positions (V, 3) float64 and faces (F, 3) int64, oriented outward, without
        degenerate or duplicate faces.
    """
    values = np.asarray(values, dtype=np.float32)
    if values.min() >= 0 or values.max() <= 0:
        raise ValueError("grid_mesh: the distance field has no zero crossing inside the box")
    border = np.concatenate(
        [values[[0, -1]].ravel(), values[:, [0, -1]].ravel(), values[:, :, [0, -1]].ravel()]
    )
    if border.min() <= 0:
        raise ValueError("grid_mesh: the object reaches the box border; enlarge lo/hi")
    verts, faces, _, _ = marching_cubes(values, 0.0, spacing=(cell,) * 3, allow_degenerate=False)
    positions = verts.astype(np.float64) + origin
    faces = faces.astype(np.int64)
    if _signed_volume(positions, faces) < 0:
        faces = faces[:, ::-1].copy()
    mesh, _ = validate(Mesh(positions, faces), source="marching cubes", repair=True)
    return mesh.positions, mesh.faces


def sdf_mesh(
    sdf: SDF, lo: np.ndarray, hi: np.ndarray, cell: float
) -> tuple[np.ndarray, np.ndarray]:
    """Marching cubes of ``sdf``'s zero level set on a grid of spacing ``cell``.

    Args:
        sdf: (N, 3) -> (N,) signed distance, negative inside.
        lo, hi: (3,) corners of a box containing the object (padded by two cells here).
        cell: grid spacing.

    Returns:
        positions (V, 3) and faces (F, 3), as :func:`grid_mesh`.
    """
    points, shape, origin = grid_points(lo, hi, cell)
    return grid_mesh(eval_chunked(sdf, points).reshape(shape), origin, cell)


def _signed_volume(positions: np.ndarray, faces: np.ndarray) -> float:
    v0, v1, v2 = (positions[faces[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->i", v0, np.cross(v1, v2)).sum() / 6.0)


def sdf_mesh_with_faces(
    sdf: SDF, lo: np.ndarray, hi: np.ndarray, faces: int
) -> tuple[np.ndarray, np.ndarray]:
    """Marching cubes whose grid is sized so that the mesh has about ``faces`` triangles.

    The face count of marching cubes scales as 1 / cell^2; a pilot run on a coarse grid
    gives the constant.
    """
    if faces < 100:
        raise ValueError(f"sdf_mesh_with_faces: faces must be >= 100, got {faces}")
    extent = float(np.max(np.asarray(hi) - np.asarray(lo)))
    cell = extent / 40.0
    _, f0 = sdf_mesh(sdf, lo, hi, cell)
    cell *= np.sqrt(len(f0) / faces)
    return sdf_mesh(sdf, lo, hi, cell)


def taubin_smooth(
    positions: np.ndarray,
    faces: np.ndarray,
    iterations: int,
    lam: float = 0.5,
    mu: float = -0.53,
) -> np.ndarray:
    """(V, 3) positions after ``iterations`` Taubin λ|μ steps (smooths without shrinking)."""
    lap = uniform_laplacian(len(positions), faces)
    p = positions.copy()
    for _ in range(iterations):
        p -= lam * (lap @ p)
        p -= mu * (lap @ p)
    return p


def diffuse(
    values: np.ndarray, faces: np.ndarray, iterations: int, alpha: float = 0.5
) -> np.ndarray:
    """(V, k) per-vertex values blurred by ``iterations`` explicit steps of 1-ring averaging."""
    lap = uniform_laplacian(len(values), faces)
    v = values.copy()
    for _ in range(iterations):
        v -= alpha * (lap @ v)
    return v


def project_to_surface(
    sdf: SDF, points: np.ndarray, steps: int = 4, eps: float = 1e-4
) -> np.ndarray:
    """(N, 3) points moved onto the zero level set by Newton steps along the SDF gradient."""
    p = np.asarray(points, dtype=np.float64).copy()
    offsets = np.eye(3) * eps
    for _ in range(steps):
        d = eval_chunked(sdf, p)
        grad = np.stack(
            [(eval_chunked(sdf, p + o) - eval_chunked(sdf, p - o)) / (2 * eps) for o in offsets],
            axis=1,
        )
        g2 = np.maximum((grad**2).sum(axis=1), 1e-12)
        p -= (d / g2)[:, None] * grad
    return p


def error_field(seed: int, extent: float, modes: int = 8) -> SDF:
    """A smooth seeded field of mean ≈0.5 and spread ≈±0.5 (the fusion error's shape).

    Two octaves of random plane waves: wavelengths around the object size (global bias and
    bloat) and around a fifth of it (lumpy surface).
    """
    rng = np.random.default_rng(seed)
    dirs = rng.normal(size=(2 * modes, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    wavelength = np.concatenate(
        [extent * rng.uniform(0.7, 1.3, modes), extent / 5 * rng.uniform(0.7, 1.3, modes)]
    )
    omega = dirs * (2 * np.pi / wavelength)[:, None]  # (2M, 3)
    phase = rng.uniform(0, 2 * np.pi, 2 * modes)
    weight = np.concatenate([np.full(modes, 0.35), np.full(modes, 0.15)]) / np.sqrt(modes / 2)

    def field(p: np.ndarray) -> np.ndarray:
        return 0.5 + np.sin(p @ omega.T + phase) @ weight

    return field


def coarse_mesh(
    sdf: SDF,
    color: Callable[[np.ndarray], np.ndarray],
    lo: np.ndarray,
    hi: np.ndarray,
    gt: Mesh,
    seed: int = 0,
    cell_fraction: float = 1 / 64,
    smooth_iterations: int = 10,
    color_blur: int = 8,
    target: float = 0.01,
    accept: tuple[float, float] = (0.005, 0.02),
    samples: int = 40_000,
) -> tuple[Mesh, dict]:
    """A TSDF-extraction-like coarse mesh of the object whose Chamfer to ``gt`` is controlled.

    Args:
        sdf, color: the object's distance and colour fields.
        lo, hi: (3,) box containing the object.
        gt: the ground-truth mesh (Chamfer reference; its diagonal scales ``target``).
        seed: seeds the error field.
        cell_fraction: grid spacing as a fraction of the largest box side.
        smooth_iterations: Taubin iterations after marching cubes.
        color_blur: 1-ring colour diffusion steps.
        target: aimed mean Chamfer distance, as a fraction of the GT diagonal.
        accept: the fraction range the result must land in.
        samples: surface samples per mesh for the Chamfer estimate.

    Returns:
        (mesh with a ``color`` column, info dict: ``chamfer`` (metrics.chamfer output),
        ``cd_fraction``, ``error_amplitude``, ``cell``).

    Raises:
        MeshError: no amplitude puts the Chamfer distance inside ``accept``.
    """
    diag = bbox_diagonal(gt.positions)
    extent = float(np.max(np.asarray(hi) - np.asarray(lo)))
    cell = extent * cell_fraction
    # the distance and error fields are sampled once; each amplitude only re-runs
    # marching cubes (the padding leaves room for the largest amplitude tried)
    max_amp = 0.05 * extent
    points, shape, origin = grid_points(
        np.asarray(lo) - 3 * max_amp, np.asarray(hi) + 3 * max_amp, cell
    )
    base = eval_chunked(sdf, points).reshape(shape)
    err = eval_chunked(error_field(seed, extent), points).reshape(shape)

    def build(amp: float) -> tuple[np.ndarray, np.ndarray, dict]:
        pos, faces = grid_mesh(base - amp * err, origin, cell)
        pos = taubin_smooth(pos, faces, smooth_iterations)
        cd = chamfer((pos, faces), gt, samples=samples, seed=seed)
        return pos, faces, cd

    # CD(amp) grows monotonically from the discretization error at amp = 0: bracket the
    # target, then regula falsi finds it in a few marching-cubes runs.
    tried: list[tuple[float, float, tuple]] = []  # (|frac - target|, amp, result)

    def excess(amp: float) -> float:
        result = build(amp)
        frac = result[2]["mean"] / diag
        tried.append((abs(frac - target), amp, result))
        return frac - target

    a_lo, f_lo = 0.0, excess(0.0)
    a_hi = min(2.0 * target * diag, max_amp)
    f_hi = excess(a_hi)
    while f_hi < 0 and f_lo < 0 and a_hi < max_amp:
        a_lo, f_lo, a_hi = a_hi, f_hi, min(2.0 * a_hi, max_amp)
        f_hi = excess(a_hi)
    for _ in range(8):
        if min(t[0] for t in tried) < 0.1 * target or f_lo >= 0 or f_hi <= 0:
            break
        a = a_lo - f_lo * (a_hi - a_lo) / (f_hi - f_lo)
        f = excess(a)
        if f < 0:
            a_lo, f_lo = a, f
        else:
            a_hi, f_hi = a, f
    _, amp, (pos, faces, cd) = min(tried, key=lambda t: t[0])
    frac = cd["mean"] / diag
    if not accept[0] <= frac <= accept[1]:
        raise MeshError(
            f"coarse mesh: Chamfer {frac:.4f} of the diagonal is outside [{accept[0]}, "
            f"{accept[1]}] (cell {cell:g}, smoothing {smooth_iterations})"
        )
    col = eval_chunked(color, project_to_surface(sdf, pos))
    col = np.clip(diffuse(col, faces, color_blur), 0.0, 1.0)
    log.info("coarse mesh: %d faces, Chamfer %.4f of the diagonal", len(faces), frac)
    info = {"chamfer": cd, "cd_fraction": frac, "error_amplitude": amp, "cell": cell}
    return Mesh(pos, faces, {"color": col}), info
