"""Checkpoints of a refinement run: the whole mesh state and the step, written atomically.

Everything random in a run is derived from (seed, step), so a checkpoint needs only the mesh
state (positions, faces, every attribute column), the step count and the statistics so far
to continue exactly where it left off.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from ..atomic import write_bytes_atomic
from ..errors import InputError
from ..mesh import Mesh

VERSION = 1


def save_checkpoint(path: str | Path, mesh: Mesh, step: int, extra: dict) -> None:
    """Write ``mesh`` (all columns), ``step`` and JSON-serializable ``extra`` to ``path``."""
    arrays = {"positions": mesh.positions, "faces": mesh.faces}
    for k, v in mesh.attrs.items():
        arrays[f"attr.{k}"] = v
    meta = {"version": VERSION, "step": int(step), "rules": mesh.rules, "extra": extra}
    buf = io.BytesIO()
    np.savez(buf, __meta__=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), **arrays)
    write_bytes_atomic(path, buf.getvalue())


def load_checkpoint(path: str | Path) -> tuple[Mesh, int, dict]:
    """Inverse of :func:`save_checkpoint`: (mesh, step, extra)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: checkpoint not found (nothing to resume)")
    try:
        with np.load(path) as z:
            meta = json.loads(bytes(z["__meta__"]).decode())
            attrs = {k[5:]: z[k] for k in z.files if k.startswith("attr.")}
            mesh = Mesh(z["positions"], z["faces"], attrs, meta.get("rules", {}))
    except (OSError, ValueError, KeyError) as e:
        raise InputError(f"{path}: not a readable mitremesh checkpoint ({e})") from None
    if meta.get("version") != VERSION:
        raise InputError(f"{path}: checkpoint version {meta.get('version')} != {VERSION}")
    return mesh, int(meta["step"]), meta.get("extra", {})
