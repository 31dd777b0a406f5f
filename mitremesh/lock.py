"""One run per output folder: a lock file that names the process writing there (layer 0).

:func:`folder_lock` holds ``FOLDER/.mitremesh.lock`` for the duration of a ``with`` block.
The file is complete before it appears (written to a temporary file, then hard-linked into
place, which fails when the name exists: atomic, as ``O_EXCL`` is) and holds the pid, host,
start time and command line of its owner. A second run into the folder gets an
:class:`~mitremesh.errors.InputError` naming the running one. The lock is released when the
block ends, also by an exception or Ctrl-C; a lock left by a process that no longer runs
(killed, power cut) is taken over with a warning. A lock from another host is never taken
over (its process cannot be checked): the message says to delete the file if that run is
gone.

A child process that works for the lock's owner (``mitremesh batch`` runs ``refine`` in
one) inherits it: the owner passes :attr:`FolderLock.env` to the child, whose own
:func:`folder_lock` of the same folder then takes nothing. Inside one process the lock is
re-entrant (the CLI and :func:`~mitremesh.pipeline.refine_to_folder` both take it).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import secrets
import socket
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from .errors import InputError

log = logging.getLogger(__name__)


class FolderLocked(InputError):
    """The folder is locked by another running process (the message names it)."""


LOCK_NAME = ".mitremesh.lock"
#: environment variable with the tokens of locks held by a parent process (os.pathsep list)
TOKEN_ENV = "MITREMESH_LOCK_TOKENS"
_HELD: dict[Path, str] = {}  # folder -> token of the locks this process holds


@dataclass
class FolderLock:
    """A held lock: the folder, the lock file and its token."""

    folder: Path
    path: Path
    token: str

    @property
    def env(self) -> dict[str, str]:
        """The environment of a child process that works under this lock."""
        tokens = [t for t in os.environ.get(TOKEN_ENV, "").split(os.pathsep) if t]
        return {**os.environ, TOKEN_ENV: os.pathsep.join([*tokens, self.token])}


def _start_time(pid: int) -> str | None:
    """The kernel's start time of process ``pid`` (tells a reused pid apart), or None."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[19]


def _read(path: Path) -> dict | None:
    """The lock file's record; None when it is gone; {} when it is not a lock record."""
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) and isinstance(data.get("pid"), int) else {}


def _running(holder: dict) -> bool:
    """True unless the lock's process is known to have ended."""
    if not holder:
        return False  # not a lock record (damaged): nobody can hold it
    if holder.get("host") != socket.gethostname():
        return True
    pid = holder["pid"]
    if pid == os.getpid():
        return holder.get("token") in _HELD.values()
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # exists, owned by another user
    start = _start_time(pid)
    return start is None or holder.get("start") in (None, start)


def _describe(holder: dict) -> str:
    return (
        f"pid {holder.get('pid')} on {holder.get('host')}, started {holder.get('started')}: "
        f"{holder.get('command')}"
    )


def _link(tmp: Path, path: Path) -> bool:
    """Put ``tmp``'s content at ``path`` unless ``path`` exists; True when it was put."""
    try:
        os.link(tmp, path)
        return True
    except FileExistsError:
        return False
    except OSError:  # a file system without hard links: O_EXCL
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            return False
        with os.fdopen(fd, "wb") as fh:
            fh.write(tmp.read_bytes())
        return True


def _take_over(path: Path, holder: dict) -> None:
    """Move the stale lock ``holder`` at ``path`` aside (only one taker succeeds)."""
    aside = path.with_name(f"{path.name}.stale-{os.getpid()}")
    try:
        os.rename(path, aside)
    except FileNotFoundError:
        return  # another process took it over first
    if _read(aside) != holder:  # a new lock appeared in between: put it back
        with contextlib.suppress(OSError):
            os.link(aside, path)
    aside.unlink(missing_ok=True)


def _acquire(folder: Path, flag: str) -> FolderLock:
    path = folder / LOCK_NAME
    token = secrets.token_hex(8)
    record = {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "start": _start_time(os.getpid()),
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
        "command": " ".join(["mitremesh" if a.endswith("__main__.py") else a for a in sys.argv]),
        "token": token,
    }
    tmp = folder / f"{LOCK_NAME}.{os.getpid()}.{token}.tmp"
    tmp.write_text(json.dumps(record))
    try:
        for _ in range(5):
            if _link(tmp, path):
                return FolderLock(folder, path, token)
            holder = _read(path)
            if holder is None:
                continue  # released just now
            if _running(holder):
                raise FolderLocked(
                    f"{flag} {folder}: in use by another mitremesh run ({_describe(holder)}); "
                    f"wait for it to end or choose another folder (the lock is {path}; delete "
                    "it only if that run is gone)"
                )
            log.warning(
                "%s: taking over the lock of a run that is no longer running (%s)",
                folder,
                _describe(holder) if holder else "unreadable lock file",
            )
            _take_over(path, holder)
        raise InputError(f"{flag} {folder}: could not take the lock {path}; try again")
    finally:
        tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike, flag: str = "--out") -> Iterator[FolderLock]:
    """Hold the lock of output folder ``folder`` (created when missing) in a ``with`` block.

    A folder this call created is removed again at the end when nothing was written into
    it (a run that failed on its inputs leaves no empty output folder).

    Args:
        folder: the output folder.
        flag: how the user named it, for messages (``--out``, ``job 'band'``).

    Raises:
        FolderLocked: another running process holds the lock (the message names it).
    """
    folder = Path(folder)
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    key = folder.resolve()
    path = folder / LOCK_NAME
    inherited = os.environ.get(TOKEN_ENV, "").split(os.pathsep)
    holder = _read(path) or {}
    if key in _HELD or (holder.get("token") and holder["token"] in inherited):
        yield FolderLock(folder, path, _HELD.get(key) or holder["token"])
        return
    lock = _acquire(folder, flag)
    _HELD[key] = lock.token
    try:
        yield lock
    finally:
        del _HELD[key]
        if (_read(path) or {}).get("token") == lock.token:
            path.unlink(missing_ok=True)
        if created:
            with contextlib.suppress(OSError):
                folder.rmdir()  # only when empty
