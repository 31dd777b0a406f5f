"""Deformations of vertex positions, and moving a mesh with its bound Gaussians (layer 4).

The position maps (:func:`twist`, :func:`bend`, :func:`scale`, :func:`displace`) take and
return (V, 3) arrays. :func:`deform` applies one to a mesh and carries the one-to-one bound
Gaussians along: each Gaussian keeps its appearance (opacity, SH, extras) while its centre,
rotation and scales follow its vertex's frame, recomputed from the deformed mesh with the
rest pose's anchor edges (see :mod:`.binding`).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import FormatError, InputError
from ..io.gaussian_ply import Gaussians, matrix_to_quat, quat_to_matrix
from ..mesh import Mesh
from .binding import DEFAULT_NORMAL_SCALE, vertex_frames

log = logging.getLogger(__name__)

AXES = {"x": 0, "y": 1, "z": 2}


def _axis(axis: str | int) -> int:
    if isinstance(axis, str) and axis.lower() in AXES:
        return AXES[axis.lower()]
    if axis in (0, 1, 2):
        return int(axis)
    raise ValueError(f"axis must be one of x, y, z, got {axis!r}")


def _center(positions: np.ndarray, center) -> np.ndarray:
    if center is None:
        return 0.5 * (positions.min(axis=0) + positions.max(axis=0))
    return np.asarray(center, dtype=np.float64).reshape(3)


def _extent(positions: np.ndarray, axis: int) -> tuple[float, float]:
    """(lowest coordinate, span) of ``positions`` (V, 3) along ``axis`` (0, 0 when empty)."""
    if not len(positions):
        return 0.0, 0.0
    lo = float(positions[:, axis].min())
    return lo, float(positions[:, axis].max()) - lo


def twist(
    positions: np.ndarray, angle_deg: float, axis: str | int = "z", center=None
) -> np.ndarray:
    """Twist about the line along ``axis`` through ``center`` (default: the bbox centre).

    The rotation angle grows linearly along the axis, from 0 at the lowest vertex to
    ``angle_deg`` at the highest (right-handed about +axis).

    Args:
        positions: (V, 3).
        angle_deg: the twist at the highest vertex, degrees.
        axis: ``"x"``/``"y"``/``"z"`` or 0/1/2.
        center: (3,) a point on the twist line, or None.

    Returns:
        (V, 3) twisted positions.
    """
    p = np.asarray(positions, dtype=np.float64)
    a = _axis(axis)
    b, c = (a + 1) % 3, (a + 2) % 3
    lo, span = _extent(p, a)
    frac = (p[:, a] - lo) / span if span > 0 else np.zeros(len(p))
    theta = np.radians(angle_deg) * frac
    ctr = _center(p, center)
    u, v = p[:, b] - ctr[b], p[:, c] - ctr[c]
    out = p.copy()
    out[:, b] = ctr[b] + np.cos(theta) * u - np.sin(theta) * v
    out[:, c] = ctr[c] + np.sin(theta) * u + np.cos(theta) * v
    return out


def bend(
    positions: np.ndarray,
    angle_deg: float,
    axis: str | int = "y",
    toward: str | int | None = None,
    center=None,
) -> np.ndarray:
    """Bend the ``axis`` direction into a circular arc of total angle ``angle_deg``.

    The neutral line runs along ``axis`` through ``center`` (default: the bbox centre) and
    keeps its length; the lowest vertex along ``axis`` stays in place and the shape curves
    toward ``+toward`` (default: the next axis, x -> y -> z -> x).

    Returns:
        (V, 3) bent positions of ``positions`` (V, 3).
    """
    p = np.asarray(positions, dtype=np.float64)
    a = _axis(axis)
    b = (a + 1) % 3 if toward is None else _axis(toward)
    if a == b:
        raise ValueError(f"bend: toward ({toward!r}) must differ from axis ({axis!r})")
    ctr = _center(p, center)
    lo, span = _extent(p, a)
    if span <= 0 or angle_deg == 0:
        return p.copy()
    k = np.radians(angle_deg) / span  # curvature of the neutral line
    t = p[:, a] - lo
    u = p[:, b] - ctr[b]
    phi = k * t
    r = 1.0 / k - u  # distance from the bend centre
    out = p.copy()
    out[:, a] = lo + r * np.sin(phi)
    out[:, b] = ctr[b] + 1.0 / k - r * np.cos(phi)
    return out


def scale(positions: np.ndarray, factors, center=None) -> np.ndarray:
    """Scale about ``center`` (default: the bbox centre) by a scalar or per-axis (3,) factors."""
    p = np.asarray(positions, dtype=np.float64)
    f = np.broadcast_to(np.asarray(factors, dtype=np.float64), (3,))
    if not np.isfinite(f).all() or (f == 0).any():
        raise ValueError(f"scale factors must be finite and non-zero, got {f.tolist()}")
    ctr = _center(p, center)
    return (p - ctr) * f + ctr


def displace(positions: np.ndarray, displacement: np.ndarray) -> np.ndarray:
    """``positions + displacement``, both (V, 3)."""
    p = np.asarray(positions, dtype=np.float64)
    d = np.asarray(displacement, dtype=np.float64)
    if d.shape != p.shape:
        raise ValueError(f"displacement must have shape {p.shape}, got {d.shape}")
    return p + d


def load_displacement(path: str | os.PathLike, num_vertices: int) -> np.ndarray:
    """Read a per-vertex displacement field: ``.npy`` or text (whitespace/comma, V rows of 3).

    Raises:
        FormatError: unreadable file, wrong shape (expects (num_vertices, 3)) or NaN/inf.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "displacement file not found", str(path))
    try:
        if path.suffix.lower() == ".npy":
            d = np.load(path, allow_pickle=False)
        else:
            text = path.read_text().replace(",", " ")
            d = np.loadtxt(text.splitlines(), dtype=np.float64, ndmin=2, comments="#")
    except (ValueError, OSError) as e:
        raise FormatError(f"{path}: cannot read a displacement array ({e})") from None
    d = np.asarray(d, dtype=np.float64)
    if d.shape != (num_vertices, 3):
        raise FormatError(
            f"{path}: displacement must have shape ({num_vertices}, 3) (one xyz row per mesh "
            f"vertex), got {d.shape}"
        )
    if not np.isfinite(d).all():
        raise FormatError(f"{path}: displacement contains NaN or inf")
    return d


def _rotate_sh1(sh: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """Rotate the degree-1 SH bands of (N, K, 3) coefficients by (N, 3, 3) rotations.

    With the 3DGS basis (−C1·y, C1·z, −C1·x) the band is f(d) = C1·w·d with
    w = (−c3, −c1, c2); rotating the function by R maps w to R·w.
    """
    out = sh.copy()
    if sh.shape[1] < 4:
        return out
    c1, c2, c3 = sh[:, 1], sh[:, 2], sh[:, 3]  # (N, 3 colours)
    w = np.stack([-c3, -c1, c2], axis=1)  # (N, 3 xyz, 3 colours)
    w = rot @ w
    out[:, 1], out[:, 2], out[:, 3] = -w[:, 1], w[:, 2], -w[:, 0]
    return out


def deform(
    mesh: Mesh,
    gaussians: Gaussians | None,
    fn: Callable[[np.ndarray], np.ndarray] | np.ndarray,
    normal_scale: float | str = DEFAULT_NORMAL_SCALE,
) -> tuple[Mesh, Gaussians | None]:
    """Move the mesh vertices with ``fn`` and the bound Gaussians with them.

    For Gaussian i bound to vertex i, let R and R' be the vertex's frame before and after
    (:func:`~.binding.vertex_frames`, same anchor edges) and S, S' its binding scales
    (``normal_scale`` convention). The Gaussian's rotation becomes R'·Rᵀ·Rg, its offset
    from the vertex is rotated the same way, and each of its axes is stretched by S'/S
    measured along that axis in the frame. For Gaussians made by :func:`bind_gaussians`
    this is exactly re-binding the deformed mesh (keeping opacity, colour and extras).
    Degree-1 SH bands are rotated with the frame; higher bands are kept as they are.

    Args:
        mesh: the rest mesh.
        gaussians: its bound Gaussians (N = mesh.V), or None to move the mesh alone.
        fn: (V, 3) -> (V, 3) position map, or the (V, 3) deformed positions.
        normal_scale: the normal-axis convention the Gaussians were bound with.

    Returns:
        (deformed mesh, moved Gaussians or None).

    Raises:
        InputError: the Gaussians are not one per vertex.
    """
    new = fn(mesh.positions.copy()) if callable(fn) else fn
    new = np.asarray(new, dtype=np.float64)
    if new.shape != mesh.positions.shape:
        raise ValueError(
            f"deformed positions must have shape {mesh.positions.shape}, got {new.shape}"
        )
    if not np.isfinite(new).all():
        raise ValueError("deformed positions contain NaN or inf")
    if gaussians is not None and gaussians.N != mesh.V:
        raise InputError(
            f"the Gaussians ({gaussians.N}) are not bound one-to-one to the mesh ({mesh.V} "
            "vertices); bind them with `mitremesh bind` on this mesh"
        )
    out = Mesh(
        new, mesh.faces.copy(), {k: v.copy() for k, v in mesh.attrs.items()}, dict(mesh.rules)
    )
    if gaussians is None:
        return out, None

    rest = vertex_frames(mesh.positions, mesh.faces)
    moved = vertex_frames(new, mesh.faces, anchors=rest.anchors)
    delta = moved.rotations @ rest.rotations.transpose(0, 2, 1)  # (V, 3, 3)
    g = gaussians
    local = rest.rotations.transpose(0, 2, 1) @ quat_to_matrix(g.quats)  # Gaussian axes in frame
    stretch = moved.scales(normal_scale) / np.maximum(rest.scales(normal_scale), 1e-300)
    factor = np.linalg.norm(stretch[:, :, None] * local, axis=1)  # (V, 3) per Gaussian axis
    offset = np.einsum("vij,vj->vi", delta, g.means - mesh.positions)
    if g.sh.shape[1] > 4 and np.abs(g.sh[:, 4:]).max() > 0:
        log.warning("deform: SH bands of degree >= 2 are not rotated with the surface")
    normals = None if g.normals is None else moved.rotations[:, :, 0].copy()
    moved_g = Gaussians(
        means=new + offset,
        scales=g.scales * factor,
        quats=matrix_to_quat(moved.rotations @ local),
        opacities=g.opacities.copy(),
        sh=_rotate_sh1(g.sh, delta),
        extra={k: v.copy() for k, v in g.extra.items()},
        normals=normals,
    )
    return out, moved_g
