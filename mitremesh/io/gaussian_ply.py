"""The standard 3D Gaussian Splatting PLY file: :class:`Gaussians`, reader and writer (layer 3).

Layout written (one ``vertex`` element, float32, binary little endian), in this order, as the
reference 3DGS implementation writes it so that common splat viewers and Mitsuba's
``ellipsoids`` shape open the file::

    x y z  nx ny nz  f_dc_0..2  f_rest_0..(3*(K-1)-1)  opacity  scale_0..2  rot_0..3  [extras]

Stored activations: ``opacity`` is the logit of the opacity, ``scale_i`` the natural log of
the standard deviation along local axis i, ``rot`` a quaternion (w, x, y, z) whose rotation
matrix maps local axes to world axes. ``f_rest`` is channel-major: the K-1 higher-order
coefficients of red, then those of green, then of blue (K = (degree+1)²; 45 fields for
degree 3). SH colour = Σ_k Y_k(d) · c_k + 0.5 with ``c_0 = f_dc``.

Extra per-Gaussian float fields (e.g. materials) follow ``rot_3``: a k-channel extra ``name``
is written as ``name_0 .. name_{k-1}`` (k = 1: just ``name``) and regrouped on reading.
Files with extras still open in splat viewers (they look fields up by name), but Mitsuba's
own ``filename`` loader needs ``rot_3`` last, so write extras only where they are wanted.

Reading also accepts fewer ``f_rest`` fields (any SH degree), missing normals, other scalar
property types, ASCII and big-endian files, and the **2DGS variant** with only
``scale_0, scale_1``: a 2DGS surfel is flat along its local z axis, so the third standard
deviation is set to ``FLAT_RATIO`` times the smaller in-plane one (a thin, renderable
ellipsoid; the file then round-trips as a standard 3-scale 3DGS file).

Round trip: ``load_gaussians(save_gaussians(g))`` returns ``g`` rounded to float32, and
saving that again writes byte-identical data; a foreign file is rewritten byte-identically
too, except opacity logits above about 16 (opacities within 1e-7 of 1, where float64 cannot
hold the activated value exactly; they come back within a few float32 ulps). Quaternions
that are unit to float32 precision are kept as stored; others are normalized on reading.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..geometry import matrix_to_quat, quat_to_matrix
from .ply import PlyList, read_ply, write_ply

#: SH band-0 constant Y_0^0 = 1 / (2 sqrt(pi)); colour = SH_C0 * f_dc + 0.5.
SH_C0 = 0.28209479177387814
#: Third/in-plane standard-deviation ratio given to 2DGS surfels on reading.
FLAT_RATIO = 1e-3
#: Opacities are clipped to [tiny, 1 - OPACITY_EPS] before taking the logit (0 and 1 would
#: give infinite logits; 0 becomes a logit of about -708).
OPACITY_EPS = 1e-12

_POSITION = ("x", "y", "z")
_NORMAL = ("nx", "ny", "nz")
_DC = ("f_dc_0", "f_dc_1", "f_dc_2")
_ROT = ("rot_0", "rot_1", "rot_2", "rot_3")
_REST = re.compile(r"f_rest_(\d+)$")
_SCALE = re.compile(r"scale_(\d+)$")


@dataclass
class Gaussians:
    """A set of N 3D Gaussians with spherical-harmonic colour (activated values).

    Attributes:
        means: (N, 3) centres.
        scales: (N, 3) standard deviations along the local axes (linear, > 0).
        quats: (N, 4) unit quaternions (w, x, y, z); local axis i of Gaussian n is column
            i of its rotation matrix.
        opacities: (N,) opacities in [0, 1].
        sh: (N, K, 3) SH coefficients, K = (degree + 1)², coefficient 0 = DC; a (N, 3)
            input is taken as (N, 1, 3).
        extra: name -> (N, k) float per-Gaussian columns written after ``rot_3``.
        normals: (N, 3) values of the ``nx ny nz`` fields, or None (written as zeros).
    """

    means: np.ndarray
    scales: np.ndarray
    quats: np.ndarray
    opacities: np.ndarray
    sh: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    normals: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.means = _array("means", self.means, (3,))
        n = self.means.shape[0]
        self.scales = _array("scales", self.scales, (3,), n)
        self.quats = _array("quats", self.quats, (4,), n)
        self.opacities = _array("opacities", np.reshape(self.opacities, -1), (), n)
        sh = np.asarray(self.sh, dtype=np.float64)
        if sh.ndim == 2 and sh.shape[1:] == (3,):
            sh = sh[:, None, :]
        self.sh = _array("sh", sh, (None, 3), n)
        k = self.sh.shape[1]
        if k < 1 or round(np.sqrt(k)) ** 2 != k:
            raise ValueError(f"Gaussians.sh: K={k} coefficients is not (degree + 1)^2")
        if n and ((self.opacities < 0) | (self.opacities > 1)).any():
            raise ValueError("Gaussians.opacities: values must lie in [0, 1]")
        if n and (self.scales < 0).any():
            raise ValueError("Gaussians.scales: standard deviations must be >= 0")
        if self.normals is not None:
            self.normals = _array("normals", self.normals, (3,), n)
        extra = {}
        for name, value in self.extra.items():
            value = np.asarray(value, dtype=np.float64)
            extra[name] = _array(f"extra[{name!r}]", value[:, None] if value.ndim == 1 else value,
                                 (None,), n)  # fmt: skip
        self.extra = extra

    @property
    def N(self) -> int:  # noqa: N802 - shape name
        return int(self.means.shape[0])

    @property
    def sh_degree(self) -> int:
        return int(round(np.sqrt(self.sh.shape[1]))) - 1

    @property
    def colors(self) -> np.ndarray:
        """(N, 3) view-independent (DC) colour ``SH_C0 * f_dc + 0.5``."""
        return SH_C0 * self.sh[:, 0, :] + 0.5

    def rotations(self) -> np.ndarray:
        """(N, 3, 3) rotation matrices of :attr:`quats` (columns = local axes in world)."""
        return quat_to_matrix(self.quats)

    def copy(self) -> Gaussians:
        return Gaussians(
            self.means.copy(), self.scales.copy(), self.quats.copy(), self.opacities.copy(),
            self.sh.copy(), {k: v.copy() for k, v in self.extra.items()},
            None if self.normals is None else self.normals.copy(),
        )  # fmt: skip


def _array(name: str, value, tail: tuple, n: int | None = None) -> np.ndarray:
    a = np.ascontiguousarray(value, dtype=np.float64)
    ok = a.ndim == 1 + len(tail) and all(t is None or s == t for s, t in zip(a.shape[1:], tail))
    if not ok or (n is not None and a.shape[0] != n):
        want = ", ".join(
            ["N" if n is None else f"N={n}"] + ["k" if t is None else str(t) for t in tail]
        )
        raise ValueError(f"Gaussians.{name}: expected shape ({want}), got {a.shape}")
    return a


# -- writing ------------------------------------------------------------------------------
def field_names(sh_coeffs: int, extra: dict[str, np.ndarray] | None = None) -> list[str]:
    """The vertex property names written for K = ``sh_coeffs`` SH coefficients."""
    names = [*_POSITION, *_NORMAL, *_DC]
    names += [f"f_rest_{i}" for i in range(3 * (sh_coeffs - 1))]
    names += ["opacity", "scale_0", "scale_1", "scale_2", *_ROT]
    for name, col in (extra or {}).items():
        k = col.shape[1]
        names += [name] if k == 1 else [f"{name}_{i}" for i in range(k)]
    return names


def encode(g: Gaussians, sh_degree: int | None = None) -> tuple[list[str], np.ndarray]:
    """Stored (activation-inverted) columns of ``g``.

    Args:
        sh_degree: write this SH degree (zero-padding or truncating ``g.sh``); None keeps
            ``g``'s degree.

    Returns:
        names: the property names; table: (N, len(names)) float32 in that order.
    """
    sh = g.sh
    if sh_degree is not None:
        k = (int(sh_degree) + 1) ** 2
        pad = np.zeros((g.N, k, 3))
        m = min(k, sh.shape[1])
        pad[:, :m] = sh[:, :m]
        sh = pad
    k = sh.shape[1]
    for name in g.extra:
        if name in field_names(k) or re.fullmatch(r"(f_rest|scale|rot|f_dc)(_\d+)?", name):
            raise ValueError(f"Gaussians.extra: name {name!r} collides with a standard field")
    p = np.clip(g.opacities, np.finfo(np.float64).tiny, 1 - OPACITY_EPS)
    with np.errstate(divide="ignore"):
        log_scales = np.log(g.scales)  # zero scale -> -inf, as the file format allows
    cols = [
        g.means,
        np.zeros((g.N, 3)) if g.normals is None else g.normals,
        sh[:, 0, :],
        sh[:, 1:, :].transpose(0, 2, 1).reshape(g.N, 3 * (k - 1)),  # channel-major f_rest
        (np.log(p) - np.log1p(-p))[:, None],
        log_scales,
        g.quats,
        *g.extra.values(),
    ]
    table = np.concatenate(cols, axis=1).astype("<f4")
    return field_names(k, g.extra), table


def save_gaussians(path: str | os.PathLike, g: Gaussians, sh_degree: int | None = None) -> None:
    """Write ``g`` as a standard binary little-endian 3DGS PLY (atomically).

    Args:
        path: output ``.ply`` path.
        g: the Gaussians.
        sh_degree: SH degree to write (3 = the reference's 45 ``f_rest`` fields); None
            writes ``g``'s own degree.
    """
    names, table = encode(g, sh_degree)
    write_ply(path, {"vertex": {n: table[:, i] for i, n in enumerate(names)}})


# -- reading ------------------------------------------------------------------------------
def _read_vertices(path: Path) -> dict[str, np.ndarray]:
    """The scalar columns of the file's first element, ``vertex``, as float64 (N,) arrays."""
    elements, _ = read_ply(path)
    if not elements or next(iter(elements)) != "vertex":
        raise FormatError(f"{path}: the first PLY element must be 'vertex' (the Gaussians)")
    cols = {}
    for name, col in elements["vertex"].items():
        if isinstance(col, PlyList):
            raise FormatError(f"{path}: vertex property {name!r} is a list; expected scalars")
        cols[name] = col.astype(np.float64)
    return cols


def _require(path: Path, cols: dict, names) -> np.ndarray:
    missing = [n for n in names if n not in cols]
    if missing:
        raise FormatError(
            f"{path}: missing 3DGS field(s) {', '.join(missing)} (a 3DGS PLY has "
            "x y z [nx ny nz] f_dc_0..2 [f_rest_*] opacity scale_0..2 rot_0..3)"
        )
    return np.stack([cols[n] for n in names], axis=1)


def _finite(path: Path, name: str, a: np.ndarray, allow_neg_inf: bool = False) -> None:
    bad = np.isnan(a) | (np.isposinf(a)) | (np.isneginf(a) & (not allow_neg_inf))
    if bad.any():
        i = int(np.flatnonzero(bad.reshape(len(a), -1).any(axis=1))[0])
        raise FormatError(f"{path}: field {name} has NaN/inf values (first at Gaussian {i})")


def load_gaussians(path: str | os.PathLike) -> Gaussians:
    """Read a 3DGS (or 2DGS) PLY file into activated :class:`Gaussians`.

    Raises:
        FormatError: the file is not a PLY, lacks a required field, has an ``f_rest`` count
            that is not 3·((d+1)² − 1), or holds NaN values; the message names the file
            and the field.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "Gaussian PLY file not found", str(path))
    cols = _read_vertices(path)
    means = _require(path, cols, _POSITION)
    dc = _require(path, cols, _DC)
    opacity_logit = _require(path, cols, ("opacity",))[:, 0]
    quats = _require(path, cols, _ROT)
    scale_ids = sorted(int(m.group(1)) for n in cols if (m := _SCALE.match(n)))
    if scale_ids not in ([0, 1], [0, 1, 2]):
        found = ", ".join(f"scale_{i}" for i in scale_ids) or "none"
        raise FormatError(
            f"{path}: expected fields scale_0, scale_1, scale_2 (3DGS) or scale_0, scale_1 "
            f"(2DGS), found {found}"
        )
    log_scales = _require(path, cols, [f"scale_{i}" for i in scale_ids])
    rest_ids = sorted(int(m.group(1)) for n in cols if (m := _REST.match(n)))
    k = len(rest_ids) // 3 + 1
    if rest_ids != list(range(len(rest_ids))) or len(rest_ids) % 3 or round(np.sqrt(k)) ** 2 != k:
        raise FormatError(
            f"{path}: {len(rest_ids)} f_rest fields; expected f_rest_0..f_rest_{{n-1}} with "
            "n = 3·((degree+1)²−1), e.g. 0, 9, 24 or 45"
        )
    rest = (
        _require(path, cols, [f"f_rest_{i}" for i in rest_ids])
        if rest_ids
        else np.zeros((len(means), 0))
    )
    for name, a in (("x/y/z", means), ("f_dc", dc), ("f_rest", rest), ("rot", quats)):
        _finite(path, name, a)
    _finite(path, "opacity", opacity_logit, allow_neg_inf=True)
    _finite(path, "scale", log_scales, allow_neg_inf=True)

    n = means.shape[0]
    sh = np.concatenate([dc[:, None, :], rest.reshape(n, 3, k - 1).transpose(0, 2, 1)], axis=1)
    scales = np.exp(log_scales)
    if len(scale_ids) == 2:
        scales = np.concatenate([scales, FLAT_RATIO * scales.min(axis=1, keepdims=True)], axis=1)
    norm = np.linalg.norm(quats, axis=1)
    if (norm == 0).any():
        i = int(np.flatnonzero(norm == 0)[0])
        raise FormatError(f"{path}: field rot_0..3 is a zero quaternion at Gaussian {i}")
    fix = np.abs(norm - 1) > 4 * np.finfo(np.float32).eps
    quats[fix] /= norm[fix, None]
    with np.errstate(over="ignore"):
        opacities = 1.0 / (1.0 + np.exp(-opacity_logit))
    normals = _require(path, cols, _NORMAL) if all(c in cols for c in _NORMAL) else None
    if normals is not None and not normals.any():
        normals = None
    standard = set(field_names(k)) | {"scale_2"}
    extra = _group_extras([name for name in cols if name not in standard], cols)
    return Gaussians(means, scales, quats, opacities, sh, extra, normals)


def _group_extras(names: list[str], cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Regroup ``name_0 .. name_{k-1}`` (k >= 2, consecutive) into one (N, k) column."""
    out: dict[str, np.ndarray] = {}
    i = 0
    while i < len(names):
        m = re.fullmatch(r"(.+)_0", names[i])
        j = i + 1
        if m:
            base = m.group(1)
            while j < len(names) and names[j] == f"{base}_{j - i}":
                j += 1
        if m and j - i >= 2:
            out[base] = np.stack([cols[n] for n in names[i:j]], axis=1)
        else:
            j = i + 1
            out[names[i]] = cols[names[i]][:, None]
        i = j
    return out


__all__ = [
    "FLAT_RATIO", "SH_C0", "Gaussians", "encode", "field_names", "load_gaussians",
    "matrix_to_quat", "quat_to_matrix", "save_gaussians",
]  # fmt: skip
