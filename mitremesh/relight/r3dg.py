"""Material point clouds: Relightable-3D-Gaussian (R3DG) PLY files and our bound Gaussians.

R3DG stores its per-Gaussian PBR parameters as pre-activation values (DESIGN §10):

- ``base_color_0..2``: base colour = sigmoid(x)·0.77 + 0.03, so in [0.03, 0.80];
- ``roughness``: roughness = sigmoid(x)·0.9 + 0.09, so in [0.09, 0.99];
- ``nx, ny, nz``: the learned normal (normalized on read);
- ``metallic`` (absent in R3DG itself, accepted when present): metallic = sigmoid(x);
  default 0.

Our own bound Gaussians (3DGS PLY written by the binding) may carry the same material
columns as plain values in [0, 1] (no activation); :func:`load_material_gaussians` reads
those. :func:`save_r3dg` writes a cloud in R3DG's layout, which the benchmark uses to make
a synthetic R3DG input from ground-truth materials (:func:`mitremesh.bench.materials.synthetic_cloud`),
since R3DG itself cannot run here.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..io.ply import read_ply, write_ply

log = logging.getLogger(__name__)

BASE_COLOR_SCALE, BASE_COLOR_BIAS = 0.77, 0.03
ROUGHNESS_SCALE, ROUGHNESS_BIAS = 0.9, 0.09
SH_REST = 45  # degree-3 SH without DC, times 3 channels


@dataclass
class MaterialCloud:
    """Activated per-point materials.

    Attributes:
        positions: (N, 3) point positions.
        normals: (N, 3) unit normals, or None when the file has none usable.
        base_color: (N, 3) in [0, 1].
        roughness: (N, 1) in [0, 1].
        metallic: (N, 1) in [0, 1] (zeros when the source has none).
        source: where the cloud came from (file name or description).
    """

    positions: np.ndarray
    normals: np.ndarray | None
    base_color: np.ndarray
    roughness: np.ndarray
    metallic: np.ndarray
    source: str = ""

    def __len__(self) -> int:
        return int(self.positions.shape[0])


def sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-np.asarray(x, dtype=np.float64)))


def logit(p: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    p = np.clip(np.asarray(p, dtype=np.float64), eps, 1 - eps)
    return np.log(p) - np.log1p(-p)


def read_vertex_table(path: Path) -> dict[str, np.ndarray]:
    """The scalar properties of a PLY file's ``vertex`` element."""
    elements, _ = read_ply(path)
    if "vertex" not in elements:
        raise FormatError(f"{path}: PLY file has no 'vertex' element")
    return {k: v for k, v in elements["vertex"].items() if isinstance(v, np.ndarray)}


def _columns(table: dict, names: list[str], path: Path, what: str) -> np.ndarray:
    missing = [n for n in names if n not in table]
    if missing:
        raise FormatError(
            f"{path}: {what} needs vertex properties {names}; missing {missing} "
            f"(file has {list(table)[:12]}...)"
        )
    out = np.stack([table[n].astype(np.float64) for n in names], axis=1)
    if not np.isfinite(out).all():
        raise FormatError(f"{path}: properties {names} contain NaN or inf")
    return out


def _unit_normals(n: np.ndarray | None) -> np.ndarray | None:
    if n is None:
        return None
    length = np.linalg.norm(n, axis=1, keepdims=True)
    if (length > 1e-12).mean() < 0.5:  # 3DGS files often hold all-zero normals
        return None
    return np.where(length > 1e-12, n / np.maximum(length, 1e-12), 0.0)


def load_r3dg(path: str | os.PathLike) -> MaterialCloud:
    """Read an R3DG point cloud and apply R3DG's activations.

    Raises:
        FormatError: a required property (x, y, z, base_color_0..2, roughness) is missing.
    """
    path = Path(path)
    t = read_vertex_table(path)
    pos = _columns(t, ["x", "y", "z"], path, "an R3DG cloud")
    bc = _columns(t, [f"base_color_{i}" for i in range(3)], path, "an R3DG cloud")
    rough = _columns(t, ["roughness"], path, "an R3DG cloud")
    names = t
    normals = None
    if all(n in names for n in ("nx", "ny", "nz")):
        normals = _unit_normals(_columns(t, ["nx", "ny", "nz"], path, "normals"))
    if normals is None:
        log.warning("%s: no usable normals; material transfer skips the normal test", path)
    metallic = (
        sigmoid(_columns(t, ["metallic"], path, "metallic"))
        if "metallic" in names
        else np.zeros((len(pos), 1))
    )
    return cloud_from_logits(pos, normals, bc, rough, metallic, str(path))


def cloud_from_logits(
    positions: np.ndarray,
    normals: np.ndarray | None,
    base_color_logit: np.ndarray,
    roughness_logit: np.ndarray,
    metallic: np.ndarray,
    source: str,
) -> MaterialCloud:
    """A :class:`MaterialCloud` from R3DG's stored (pre-activation) base colour (N, 3) and
    roughness (N, 1); ``metallic`` (N, 1) is already activated."""
    return MaterialCloud(
        positions=positions,
        normals=normals,
        base_color=sigmoid(base_color_logit) * BASE_COLOR_SCALE + BASE_COLOR_BIAS,
        roughness=sigmoid(roughness_logit) * ROUGHNESS_SCALE + ROUGHNESS_BIAS,
        metallic=metallic,
        source=source,
    )


def _quat_first_axis(q: np.ndarray) -> np.ndarray:
    """(N, 3) first column of the rotation of (N, 4) wxyz quaternions."""
    q = q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-12)
    w, x, y, z = q.T
    return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], axis=1)


def load_material_gaussians(path: str | os.PathLike) -> MaterialCloud:
    """Read bound Gaussians (3DGS PLY) carrying plain material columns in [0, 1].

    Normals come from ``nx, ny, nz`` when non-zero, else from the first rotation axis
    (the binding puts the surface normal there, DESIGN §9).

    Raises:
        FormatError: x, y, z, base_color_0..2 or roughness is missing, or values lie
            outside [0, 1] (which suggests R3DG logits: use :func:`load_r3dg`).
    """
    path = Path(path)
    t = read_vertex_table(path)
    names = t
    pos = _columns(t, ["x", "y", "z"], path, "material Gaussians")
    bc = _columns(t, [f"base_color_{i}" for i in range(3)], path, "material Gaussians")
    rough = _columns(t, ["roughness"], path, "material Gaussians")
    metallic = _columns(t, ["metallic"], path, "metallic") if "metallic" in names else None
    for name, v in (("base_color", bc), ("roughness", rough), ("metallic", metallic)):
        if v is not None and (v.min() < -1e-6 or v.max() > 1 + 1e-6):
            raise FormatError(
                f"{path}: {name} values must lie in [0, 1] for bound Gaussians, found "
                f"[{v.min():.3g}, {v.max():.3g}]; an R3DG cloud (logits) goes to --materials"
            )
    normals = None
    if all(n in names for n in ("nx", "ny", "nz")):
        normals = _unit_normals(_columns(t, ["nx", "ny", "nz"], path, "normals"))
    if normals is None and all(f"rot_{i}" in names for i in range(4)):
        normals = _quat_first_axis(_columns(t, [f"rot_{i}" for i in range(4)], path, "rot"))
    return MaterialCloud(
        positions=pos,
        normals=normals,
        base_color=np.clip(bc, 0, 1),
        roughness=np.clip(rough, 0, 1),
        metallic=np.zeros((len(pos), 1)) if metallic is None else np.clip(metallic, 0, 1),
        source=str(path),
    )


def save_r3dg(path: str | os.PathLike, cloud: MaterialCloud, scale: float = 0.005) -> None:
    """Write ``cloud`` in R3DG's PLY layout (materials as logits, inverse activations).

    Values outside R3DG's representable ranges are clipped into them. Geometry fields R3DG
    needs but we do not use get neutral values: SH colour from the base colour, opacity
    0.9, isotropic ``scale``, identity rotation, and zero incident-light/visibility SH.
    Metallic is written only when it is non-zero somewhere.
    """
    n = len(cloud)
    cols: dict[str, np.ndarray] = {}
    for i, c in enumerate("xyz"):
        cols[c] = cloud.positions[:, i]
    normals = cloud.normals if cloud.normals is not None else np.zeros((n, 3))
    for i, c in enumerate(("nx", "ny", "nz")):
        cols[c] = normals[:, i]
    dc = (np.clip(cloud.base_color, 0, 1) - 0.5) / 0.28209479177387814
    for i in range(3):
        cols[f"f_dc_{i}"] = dc[:, i]
    for i in range(SH_REST):
        cols[f"f_rest_{i}"] = np.zeros(n)
    cols["opacity"] = np.full(n, logit(0.9))
    for i in range(3):
        cols[f"scale_{i}"] = np.full(n, np.log(scale))
    cols["rot_0"] = np.ones(n)
    for i in range(1, 4):
        cols[f"rot_{i}"] = np.zeros(n)
    bc = (cloud.base_color - BASE_COLOR_BIAS) / BASE_COLOR_SCALE
    bc_logit = logit(np.clip(bc, 1e-4, 1 - 1e-4))
    for i in range(3):
        cols[f"base_color_{i}"] = bc_logit[:, i]
    r = (cloud.roughness[:, 0] - ROUGHNESS_BIAS) / ROUGHNESS_SCALE
    cols["roughness"] = logit(np.clip(r, 1e-4, 1 - 1e-4))
    if np.any(cloud.metallic > 0):
        cols["metallic"] = logit(np.clip(cloud.metallic[:, 0], 1e-4, 1 - 1e-4))
    for i in range(3):
        cols[f"incidents_dc_{i}"] = np.zeros(n)
    for i in range(SH_REST):
        cols[f"incidents_rest_{i}"] = np.zeros(n)
    cols["visibility_dc_0"] = np.zeros(n)
    for i in range(15):
        cols[f"visibility_rest_{i}"] = np.zeros(n)
    cols = {k: np.asarray(v, dtype=np.float32) for k, v in cols.items()}
    write_ply(path, {"vertex": cols}, comments=("R3DG-layout material cloud (mitremesh)",))
