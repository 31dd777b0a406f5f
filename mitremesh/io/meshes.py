"""Mesh files <-> :class:`~mitremesh.mesh.Mesh` (PLY and OBJ; GLB export; layer 3, numpy only).

PLY columns map to the attribute table as follows (reading accepts more spellings):

============================  ====================================================
PLY vertex properties          Mesh attribute
============================  ====================================================
``x y z``                      positions (required)
``red green blue`` (uchar)     ``color`` (V, 3) in [0, 1] (integers / type max)
``alpha``                      ``alpha`` (V, 1) in [0, 1]; written as ``alpha_0`` float
``nx ny nz``                   ``normal`` (V, 3)
``u v`` (or ``s t``)           ``uv`` (V, 2)
``name_0 .. name_{k-1}``       ``name`` (V, k) float
``name``                       ``name`` (V, 1) float
============================  ====================================================

Writing emits uchar ``red green blue`` (what viewers and Mitsuba read; Mitsuba loads them
as 0-255 values) and every other attribute as float32 columns. Alpha is written as
``alpha_0`` because Mitsuba would fold a column called ``alpha`` into a 4-channel
``vertex_color`` that renders black. Faces are ``vertex_indices`` lists (polygons are fan
triangulated on read, which is reported). Face properties other than the indices are
dropped with a report line.

OBJ: ``v x y z [r g b]`` (float colours) and ``f`` lines (``a``, ``a/b``, ``a//c``,
``a/b/c``, negative indices); other attributes cannot be stored in OBJ and are dropped with
a warning on write.

GLB (write only, via trimesh): positions, faces and the ``color`` attribute as glTF
``COLOR_0``. glTF defines vertex colours as **linear**, while our colours are what the photos
hold (sRGB-encoded), so they are converted sRGB -> linear on write; Blender and three.js then
show the photo's colours. Other attributes are dropped with a warning.

Colour spaces: PLY uchar ``red green blue`` and OBJ ``v x y z r g b`` hold the colours as
they are (sRGB-encoded for photos), which is how MeshLab and Blender read them.

Every load is checked by :func:`mitremesh.mesh.validate`: NaN/inf, bad indices and empty
meshes raise; degenerate/duplicate faces and unreferenced vertices are removed (and
reported) when ``repair`` is true; non-manifold edges raise.
"""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path

import numpy as np

from ..atomic import write_text_atomic
from ..errors import FormatError, InputError
from ..mesh import Mesh, validate
from .ply import PlyList, read_ply, write_ply

log = logging.getLogger(__name__)

MESH_SUFFIXES = (".ply", ".obj")
#: suffixes :func:`save_mesh` writes
WRITE_SUFFIXES = (".ply", ".obj", ".glb")
_COLOR_NAMES = (
    ("red", "green", "blue"),
    ("r", "g", "b"),
    ("diffuse_red", "diffuse_green", "diffuse_blue"),
)
_ALPHA_NAMES = ("alpha", "a", "diffuse_alpha")
_UV_NAMES = (("u", "v"), ("s", "t"), ("texture_u", "texture_v"), ("texture_s", "texture_t"))
_FIXED = {"normal": ("nx", "ny", "nz"), "uv": ("u", "v")}
_GROUP_RE = re.compile(r"^(.+)_(\d+)$")


def _unit_range(values: np.ndarray, what: str, source: str, report: list[str]) -> np.ndarray:
    """Integer columns -> [0, 1] by their type maximum; float 0-255 data is detected."""
    if values.dtype.kind in "iu":
        return values.astype(np.float64) / float(np.iinfo(values.dtype).max)
    v = values.astype(np.float64)
    if v.size and np.isfinite(v).all() and v.max() > 1.0 + 1e-6:
        if v.max() <= 255.0 and (v == np.round(v)).all():
            report.append(f"{what}: float values in 0..255 divided by 255")
            return v / 255.0
        log.warning("%s: %s values exceed 1 (max %.3g); kept as stored", source, what, v.max())
    return v


def _group_columns(cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """name_0..name_{k-1} -> name (V, k); other columns -> (V, 1)."""
    groups: dict[str, dict[int, str]] = {}
    for name in cols:
        m = _GROUP_RE.match(name)
        if m:
            groups.setdefault(m.group(1), {})[int(m.group(2))] = name
    out, used = {}, set()
    for base, idx in groups.items():
        if base in cols or sorted(idx) != list(range(len(idx))):
            continue
        out[base] = np.stack([cols[idx[i]] for i in range(len(idx))], axis=1).astype(np.float64)
        used.update(idx.values())
    for name, col in cols.items():
        if name not in used and name not in out:
            out[name] = col.astype(np.float64)[:, None]
    return out


def triangulate(faces: PlyList | np.ndarray, source: str, report: list[str]) -> np.ndarray:
    """Fan-triangulate polygons given as a PlyList or (F, k) array -> (F', 3) int64."""
    if isinstance(faces, np.ndarray):
        faces = PlyList(np.full(len(faces), faces.shape[1]), faces.ravel())
    counts, vals = faces.counts.astype(np.int64), faces.values.astype(np.int64)
    if (counts < 3).any():
        raise FormatError(f"{source}: {int((counts < 3).sum())} faces have fewer than 3 vertices")
    if (counts == 3).all():
        return vals.reshape(-1, 3)
    ntri = counts - 2
    first = np.repeat(np.cumsum(counts) - counts, ntri)  # polygon start of each triangle
    k = np.arange(ntri.sum()) - np.repeat(np.cumsum(ntri) - ntri, ntri)  # fan index
    tri = np.stack([vals[first], vals[first + k + 1], vals[first + k + 2]], axis=1)
    report.append(f"triangulated {int((counts > 3).sum())} polygons into {int(ntri.sum())} faces")
    return tri


# -- PLY ----------------------------------------------------------------------------------
def _mesh_from_ply(path: Path, report: list[str]) -> Mesh:
    elements, _ = read_ply(path)
    if "vertex" not in elements:
        raise FormatError(f"{path}: no 'vertex' element")
    vert = dict(elements["vertex"])
    missing = [k for k in "xyz" if k not in vert]
    if missing:
        raise FormatError(f"{path}: vertex element lacks properties {missing}")
    lists = [k for k, v in vert.items() if isinstance(v, PlyList)]
    if lists:
        raise FormatError(f"{path}: list properties on vertices are not supported: {lists}")
    positions = np.stack([vert.pop(k) for k in "xyz"], axis=1).astype(np.float64)
    attrs: dict[str, np.ndarray] = {}
    for names in _COLOR_NAMES:
        if all(n in vert for n in names):
            rgb = np.stack([vert.pop(n) for n in names], axis=1)
            attrs["color"] = _unit_range(rgb, "color", str(path), report)
            for a in _ALPHA_NAMES:
                if a in vert:
                    attrs["alpha"] = _unit_range(vert.pop(a), "alpha", str(path), report)[:, None]
            break
    if all(n in vert for n in ("nx", "ny", "nz")):
        attrs["normal"] = np.stack([vert.pop(n) for n in ("nx", "ny", "nz")], axis=1)
    for names in _UV_NAMES:
        if all(n in vert for n in names):
            attrs["uv"] = np.stack([vert.pop(n) for n in names], axis=1)
            break
    for name, col in _group_columns(vert).items():
        if name in attrs:
            report.append(
                f"ignored vertex columns {name!r} (clashes with an attribute read already)"
            )
        else:
            attrs[name] = col
    face = elements.get("face")
    if face is None:
        raise FormatError(f"{path}: no 'face' element (point clouds are not meshes)")
    key = next((k for k in ("vertex_indices", "vertex_index") if k in face), None)
    if key is None or not isinstance(face[key], PlyList):
        raise FormatError(f"{path}: face element needs a 'vertex_indices' list property")
    extra = [k for k in face if k != key]
    if extra:
        report.append(f"ignored face properties {', '.join(extra)}")
    others = [e for e in elements if e not in ("vertex", "face")]
    if others:
        report.append(f"ignored elements {', '.join(others)}")
    faces = triangulate(face[key], str(path), report)
    return Mesh(positions, faces, attrs)


def _ply_columns(
    mesh: Mesh, double: bool, suffix_scalars: bool, float_colors: bool = False
) -> dict[str, np.ndarray]:
    ftype = np.float64 if double else np.float32
    cols: dict[str, np.ndarray] = {
        k: mesh.positions[:, i].astype(ftype) for i, k in enumerate("xyz")
    }
    taken = set(cols)
    for name, col in mesh.attrs.items():
        if name == "color" and col.shape[1] == 3 and float_colors:
            new = dict(zip(("red", "green", "blue"), np.clip(col, 0.0, 1.0).astype(ftype).T))
        elif name == "color" and col.shape[1] == 3:
            rgb = np.round(np.clip(col, 0.0, 1.0) * 255.0).astype(np.uint8)
            new = dict(zip(("red", "green", "blue"), rgb.T))
        elif name in _FIXED and col.shape[1] == len(_FIXED[name]):
            new = {n: c.astype(ftype) for n, c in zip(_FIXED[name], col.T)}
        elif col.shape[1] == 1 and not suffix_scalars and name != "alpha":
            new = {name: col[:, 0].astype(ftype)}
        else:
            new = {f"{name}_{i}": c.astype(ftype) for i, c in enumerate(col.T)}
        clash = taken & set(new)
        if clash:
            raise InputError(f"attribute {name!r} would overwrite PLY columns {sorted(clash)}")
        taken |= set(new)
        cols.update(new)
    return cols


# -- OBJ ----------------------------------------------------------------------------------
def _token_counts(block: bytes, lines: int) -> np.ndarray:
    """(lines,) number of whitespace-separated tokens on each line of ``block``."""
    b = np.frombuffer(block, dtype=np.uint8)
    sep = (b == 32) | (b == 9) | (b == 13) | (b == 10)
    start = np.flatnonzero(~sep & np.concatenate([[True], sep[:-1]]))  # token starts
    line = np.searchsorted(np.flatnonzero(b == 10), start, side="right")
    return np.bincount(line, minlength=lines)


def _mesh_from_obj(path: Path, report: list[str]) -> Mesh:
    lines = [line.lstrip() for line in path.read_bytes().split(b"\n")]
    is_v = [line[:2] in (b"v ", b"v\t") for line in lines]
    is_f = [line[:2] in (b"f ", b"f\t") for line in lines]
    vlines = [line[2:] for line, k in zip(lines, is_v) if k]
    flines = [line[2:] for line, k in zip(lines, is_f) if k]
    nv, nf = len(vlines), len(flines)
    if not nv:
        raise FormatError(f"{path}: no 'v' lines (not an OBJ mesh?)")
    vblock = b"\n".join(vlines)
    widths = _token_counts(vblock, nv)
    if (widths < 3).any():
        n = int(np.flatnonzero(widths < 3)[0])
        raise FormatError(f"{path}: vertex {n + 1} has fewer than 3 coordinates")
    colored = widths >= 6
    if colored.any() and not colored.all():
        raise FormatError(
            f"{path}: {int(colored.sum())} of {nv} vertices have colours; all or none must"
        )
    try:
        flat = np.array(vblock.split(), dtype=np.float64)
    except ValueError as e:
        raise FormatError(f"{path}: non-numeric vertex value ({e})") from e
    k = 6 if colored.all() else 3
    first = np.cumsum(widths) - widths
    vals = flat[first[:, None] + np.arange(k)]  # (V, k); extra tokens (w, alpha) dropped
    attrs = {}
    if k == 6:
        attrs["color"] = _unit_range(vals[:, 3:6], "color", str(path), report)
    if not nf:
        raise FormatError(f"{path}: no 'f' lines (no faces)")
    fblock = b"\n".join(flines)
    fblock = re.sub(rb"/[^\s]*", b"", fblock)  # keep the vertex index of v/vt/vn
    counts = _token_counts(fblock, nf).astype(np.int64)
    try:
        idx = np.array(fblock.split(), dtype=np.int64)
    except ValueError as e:
        raise FormatError(f"{path}: non-integer face index ({e})") from e
    if (idx == 0).any():
        raise FormatError(f"{path}: face index 0 (OBJ indices start at 1)")
    if (idx < 0).any():
        # Negative indices count back from the vertices defined before the face line.
        before = np.cumsum(is_v)[np.flatnonzero(is_f)]
        idx = np.where(idx > 0, idx - 1, np.repeat(before, counts) + idx)
    else:
        idx = idx - 1
    faces = triangulate(PlyList(counts, idx), str(path), report)
    return Mesh(vals[:, :3], faces, attrs)


def _write_obj(path: Path, mesh: Mesh) -> None:
    dropped = [k for k in mesh.attrs if k != "color"]
    if dropped:
        log.warning("%s: OBJ cannot store attributes %s; use PLY to keep them", path, dropped)
    v = mesh.positions
    if mesh.colors is not None:
        v = np.column_stack([v, np.clip(mesh.colors, 0, 1)])
    # One C-level format call per block instead of a Python loop over rows.
    vrow = " ".join(["v"] + ["%.9g"] * v.shape[1]) + "\n"
    text = (vrow * len(v)) % tuple(v.ravel().tolist())
    text += ("f %d %d %d\n" * mesh.F) % tuple((mesh.faces + 1).ravel().tolist())
    write_text_atomic(path, "# mitremesh\n" + text)


def _write_glb(path: Path, mesh: Mesh) -> None:
    import trimesh

    from ..atomic import write_bytes_atomic
    from .images import srgb_to_linear

    dropped = [k for k in mesh.attrs if k != "color"]
    if dropped:
        log.warning("%s: GLB export keeps only the colours; dropped %s (use PLY)", path, dropped)
    colors = None
    if mesh.colors is not None:
        lin = srgb_to_linear(np.clip(mesh.colors, 0, 1))  # glTF COLOR_0 is linear
        colors = np.c_[np.round(lin * 255), np.full(mesh.V, 255)].astype(np.uint8)
    tm = trimesh.Trimesh(mesh.positions, mesh.faces, vertex_colors=colors, process=False)
    write_bytes_atomic(path, tm.export(file_type="glb"))


# -- public -------------------------------------------------------------------------------
def read_mesh(path: str | os.PathLike, repair: bool = True) -> tuple[Mesh, list[str]]:
    """Read and validate a PLY/OBJ mesh.

    Returns:
        (mesh, report): the mesh and one line per clean-up or ignored content.

    Raises:
        FileNotFoundError, FormatError (unreadable file), MeshError (invalid mesh).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise InputError(f"{path}: unsupported mesh format {suffix!r} (supported: .ply, .obj)")
    if not path.is_file():
        raise FileNotFoundError(2, "mesh file not found", str(path))
    report: list[str] = []
    mesh = _mesh_from_ply(path, report) if suffix == ".ply" else _mesh_from_obj(path, report)
    mesh, fixes = validate(mesh, source=str(path), repair=repair)
    return mesh, report + fixes


def load_mesh(path: str | os.PathLike, repair: bool = True) -> Mesh:
    """Read a PLY/OBJ mesh into a validated :class:`Mesh`; clean-ups are logged (INFO)."""
    mesh, report = read_mesh(path, repair=repair)
    for line in report:
        log.info("%s: %s", path, line)
    return mesh


def save_mesh(
    path: str | os.PathLike,
    mesh: Mesh,
    binary: bool = True,
    double: bool = False,
    suffix_scalars: bool = False,
    float_colors: bool = False,
) -> None:
    """Write a mesh atomically as PLY (all attributes), OBJ or GLB (positions and colours).

    Args:
        path: ``.ply``, ``.obj`` or ``.glb`` (see the module doc for colour spaces).
        mesh: the mesh; ``attrs["color"]`` becomes uchar red/green/blue.
        binary: PLY binary little endian (default) or ASCII.
        double: write positions and attributes as float64 instead of float32.
        suffix_scalars: write 1-channel attributes as ``name_0`` (Mitsuba 3.9 ignores
            columns without a ``_<i>`` suffix) instead of ``name``; both read back as ``name``.
        float_colors: write ``red green blue`` as floats in [0, 1] (Mitsuba-ready: its PLY
            loader then gives a [0, 1] ``vertex_color``; most viewers ignore float colours).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".ply":
        faces = mesh.faces.astype(np.int32)
        if mesh.V and mesh.V - 1 > np.iinfo(np.int32).max:  # pragma: no cover
            faces = mesh.faces.astype(np.uint32)
        elements = {
            "vertex": _ply_columns(mesh, double, suffix_scalars, float_colors),
            "face": {"vertex_indices": faces},
        }
        write_ply(path, elements, binary=binary, comments=("written by mitremesh",))
    elif suffix == ".obj":
        _write_obj(path, mesh)
    elif suffix == ".glb":
        _write_glb(path, mesh)
    else:
        raise InputError(
            f"{path}: unsupported mesh format {suffix!r} (supported: {', '.join(WRITE_SUFFIXES)})"
        )
