"""Atomic file writes: outputs never appear half-written and inputs are never clobbered.

Files get the permissions a plain ``open(path, "w")`` would give them (``0o666 & ~umask``),
not the owner-only 0600 of :func:`tempfile.mkstemp`, so outputs can be shared. A write that
fails (disk full, read-only file system, no permission) removes its temporary file and
raises :class:`~mitremesh.errors.WriteError` naming the file it was writing and the reason.
"""

from __future__ import annotations

import errno
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import InputError, WriteError

#: errno -> the reason a write failed, in words (:func:`write_error`).
_WRITE_REASONS = {
    errno.ENOSPC: "disk full (no space left on device)",
    errno.EDQUOT: "disk quota exceeded",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.EFBIG: "file too large for this file system",
    errno.EIO: "input/output error",
}


def write_error(exc: OSError, path: str | os.PathLike) -> WriteError:
    """The :class:`WriteError` for ``exc`` raised while writing ``path`` (reason in words)."""
    reason = _WRITE_REASONS.get(exc.errno) or exc.strerror or str(exc)
    return WriteError(exc.errno or errno.EIO, f"cannot write: {reason}", str(path))


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and an atomic rename."""
    write_bytes_atomic(path, text.encode())


def default_file_mode() -> int:
    """``0o666 & ~umask``: the mode ``open(path, "w")`` gives a new file.

    Reading the umask means setting it; it is restored at once.
    """
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    Raises:
        WriteError: the folder or the file could not be written (the temporary file is
            removed; the message names ``path`` and the reason, e.g. disk full).
    """
    path = Path(path)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fchmod(fh.fileno(), default_file_mode())
        os.replace(tmp, path)
    except BaseException as e:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(e, OSError) and not isinstance(e, WriteError):
            raise write_error(e, path) from None
        raise


def jsonable(x):
    """``x`` with numpy scalars/arrays as Python values and inf/nan as strings (JSON has none)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return str(x)
    return x


def write_json_atomic(path: str | os.PathLike, obj, indent: int = 1) -> None:
    """Write ``jsonable(obj)`` as JSON, atomically."""
    write_text_atomic(path, json.dumps(jsonable(obj), indent=indent))


def _nearest_existing(path: Path) -> Path:
    """``path`` or its closest ancestor that exists."""
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _probe_writable(folder: Path, what: str) -> None:
    """Create and delete a temporary file in ``folder``; InputError when that fails."""
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".mitremesh-probe.")
    except OSError as e:
        raise InputError(
            f"{what}: cannot write into {folder} ({e.strerror or e}); expected a writable folder"
        ) from None
    os.close(fd)
    os.unlink(tmp)


def check_output_path(
    out: str | os.PathLike,
    inputs: list[str | os.PathLike | None] = (),
    folder: bool = True,
    flag: str = "--out",
    files: tuple[str, ...] = (),
) -> Path:
    """Check that ``out`` can be written and is none of the ``inputs``; create nothing.

    Cheap, so commands call it before any expensive work. ``out`` is a folder (``folder``)
    or a file. It must not lie under a plain file, must be writable (a probe file is made
    and removed in ``out`` or its nearest existing ancestor) and must not be one of
    ``inputs`` (files, or folders such as a capture folder: pass the folder of a capture
    given as a file); nor may any of the ``files`` that a folder output will hold.

    Returns:
        ``out`` as a Path.

    Raises:
        InputError: naming ``flag``, the path and what was expected.
    """
    out = Path(out)
    where = f"{flag} {out}"
    if out.exists() and out.is_dir() != folder:
        raise InputError(
            f"{where}: exists and is a {'file' if folder else 'folder'}; expected "
            f"{'a folder' if folder else 'a file path'}"
        )
    base = _nearest_existing(out.absolute() if folder else out.absolute().parent)
    if not base.is_dir():
        raise InputError(f"{where}: {base} is a file, not a folder; expected a folder path")
    _probe_writable(base, where)
    res = out.resolve()
    for p in inputs:
        if p is None:
            continue
        q = Path(p).resolve()
        if res == q:
            raise InputError(f"{where}: is also an input; expected a new path (inputs are kept)")
        if q in {(res / f).resolve() for f in files}:
            raise InputError(f"{where}: writing {q.name} there would overwrite the input {p}")
    return out
