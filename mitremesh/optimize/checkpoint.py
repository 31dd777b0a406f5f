"""Checkpoints of a refinement run: the whole mesh state and the step, written atomically.

Everything random in a run is derived from (seed, step), so a checkpoint needs only the mesh
state (positions, faces, every attribute column), the step count and the statistics so far
to continue exactly where it left off. It also records what it continues
(:func:`run_identity`: digests of the initial mesh and of the capture, and the settings),
so that a resume with other inputs is refused (:func:`check_resume`) instead of mixing two
runs.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import zipfile
from pathlib import Path

import numpy as np

from .. import config as config_mod
from ..atomic import write_bytes_atomic
from ..errors import InputError
from ..mesh import Mesh

log = logging.getLogger(__name__)

VERSION = 1
#: RefineConfig fields a resumed run may change: they do not alter the steps already taken
#: (a larger ``iterations`` continues a finished run, as ``mitremesh batch`` does).
RESUME_FREE = ("iterations", "checkpoint_every", "deterministic")
_FRESH = "start fresh without --resume (the new run overwrites the checkpoint)"


def save_checkpoint(
    path: str | Path, mesh: Mesh, step: int, extra: dict, arrays: dict | None = None
) -> None:
    """Write ``mesh`` (all columns), ``step``, JSON-serializable ``extra`` and the named
    numpy ``arrays`` (returned as ``extra["arrays"]`` by :func:`load_checkpoint`) to
    ``path``."""
    out = {"positions": mesh.positions, "faces": mesh.faces}
    for k, v in mesh.attrs.items():
        out[f"attr.{k}"] = v
    for k, v in (arrays or {}).items():
        out[f"extra.{k}"] = v
    meta = {"version": VERSION, "step": int(step), "rules": mesh.rules, "extra": extra}
    buf = io.BytesIO()
    np.savez(buf, __meta__=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), **out)
    write_bytes_atomic(path, buf.getvalue())


#: what np.load and the zip reader raise for a damaged (e.g. truncated) .npz
_DAMAGED = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile)


def _damaged(path: Path, e: BaseException) -> InputError:
    return InputError(f"{path}: damaged checkpoint, not readable ({e}); {_FRESH}")


def load_checkpoint(path: str | Path) -> tuple[Mesh, int, dict]:
    """Inverse of :func:`save_checkpoint`: (mesh, step, extra).

    Raises:
        InputError: no checkpoint, a damaged one (truncated, not a checkpoint) or one of
            another version; the message says to start fresh without ``--resume``.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: checkpoint not found (nothing to resume); {_FRESH}")
    try:
        with np.load(path) as z:
            meta = json.loads(bytes(z["__meta__"]).decode())
            attrs = {k[5:]: z[k] for k in z.files if k.startswith("attr.")}
            mesh = Mesh(z["positions"], z["faces"], attrs, meta.get("rules", {}))
            arrays = {k[6:]: z[k] for k in z.files if k.startswith("extra.")}
    except _DAMAGED as e:
        raise _damaged(path, e) from None
    if meta.get("version") != VERSION:
        raise InputError(f"{path}: checkpoint version {meta.get('version')} != {VERSION}; {_FRESH}")
    return mesh, int(meta["step"]), {**meta.get("extra", {}), "arrays": arrays}


def read_checkpoint_meta(path: str | Path) -> dict:
    """The checkpoint's metadata (step, extra) without reading its arrays.

    Raises:
        InputError: as :func:`load_checkpoint`.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: checkpoint not found (nothing to resume); {_FRESH}")
    try:
        with np.load(path) as z:
            meta = json.loads(bytes(z["__meta__"]).decode())
            missing = {"positions", "faces"} - set(z.files)
    except _DAMAGED as e:
        raise _damaged(path, e) from None
    if missing or not isinstance(meta, dict):
        raise _damaged(path, f"no {', '.join(sorted(missing)) or 'metadata'}")
    return meta


def _digest(arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def run_identity(capture, mesh: Mesh, cfg) -> dict:
    """What a run continues: digests of the initial ``mesh`` and ``capture``, the settings.

    The mesh digest covers positions, faces and every attribute column; the capture's each
    view's photo, mask and camera (intrinsics, pose, size) and the train/test split. The
    settings are ``cfg`` as a dict without :data:`RESUME_FREE`.
    """
    mesh_arrays = [mesh.positions, mesh.faces]
    mesh_arrays += [mesh.attrs[k] for k in sorted(mesh.attrs)]
    views = []
    for v in capture.views:
        c = v.camera
        cam = np.array([c.fx, c.fy, c.cx, c.cy, c.width, c.height], dtype=np.float64)
        views += [cam, c.c2w, v.image] + [a for a in (v.mask, v.alpha) if a is not None]
    split = np.array([*capture.train_ids, -1, *capture.test_ids], dtype=np.int64)
    settings = config_mod.to_dict(cfg)
    for key in RESUME_FREE:
        settings.pop(key, None)
    return {
        "mesh": _digest(mesh_arrays),
        "capture": _digest([split, *views]),
        "settings": json.loads(json.dumps(settings)),  # tuples -> lists, as stored
    }


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def identity_differences(saved: dict, current: dict) -> list[str]:
    """What differs between two :func:`run_identity` records, in words."""
    diffs = []
    if saved.get("mesh") != current["mesh"]:
        diffs.append("the initial mesh (--mesh / --init) is another one")
    if saved.get("capture") != current["capture"]:
        diffs.append("the capture (photos, masks, cameras or --downscale) is another one")
    a, b = _flat(saved.get("settings", {})), _flat(current["settings"])
    changed = [
        f"{k} {a.get(k, 'unset')} -> {b.get(k, 'unset')}"
        for k in sorted(a.keys() | b.keys())
        if a.get(k) != b.get(k)
    ]
    if changed:
        diffs.append("settings changed: " + ", ".join(changed))
    return diffs


def check_resume(path: str | Path, identity: dict) -> None:
    """Check that the checkpoint at ``path`` continues a run of the inputs ``identity``.

    Cheap (reads no arrays), so a resume is checked before the run's set-up. A checkpoint
    of an older version without a record is continued with a warning.

    Raises:
        InputError: the checkpoint is missing or damaged, or it continues a run of other
            inputs (the message lists what differs and says to start fresh).
    """
    meta = read_checkpoint_meta(path)
    saved = meta.get("extra", {}).get("identity")
    if saved is None:
        log.warning("%s records no inputs (an older version): cannot check them", path)
        return
    diffs = identity_differences(saved, identity)
    if diffs:
        raise InputError(
            f"--resume: {path} continues another run: {'; '.join(diffs)}; resume with the "
            f"inputs of that run, or {_FRESH}"
        )
