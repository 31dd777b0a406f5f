"""Atomic writers: whole files only, and the permissions a plain open() would give."""

from __future__ import annotations

import errno
import os
import stat

import numpy as np
import pytest

from mitremesh.atomic import write_bytes_atomic, write_json_atomic, write_text_atomic
from mitremesh.io.images import write_image


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_outputs_get_open_permissions(tmp_path, umask):
    old = os.umask(umask)
    try:
        with open(tmp_path / "plain.txt", "w") as fh:
            fh.write("x")
        write_text_atomic(tmp_path / "a.txt", "hello")
        write_bytes_atomic(tmp_path / "b.bin", b"\0\1")
        write_json_atomic(tmp_path / "c.json", {"x": np.float32(1.5)})
        write_image(tmp_path / "d.png", np.zeros((4, 4, 3)))
    finally:
        os.umask(old)
    want = _mode(tmp_path / "plain.txt")
    assert want == 0o666 & ~umask
    for name in ("a.txt", "b.bin", "c.json", "d.png"):
        assert _mode(tmp_path / name) == want, name
    assert (tmp_path / "a.txt").read_text() == "hello"
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_overwrite_keeps_content_and_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        write_text_atomic(tmp_path / "a.txt", "first")
        write_text_atomic(tmp_path / "a.txt", "second")
        assert os.umask(0o027) == 0o027  # the writer restored the umask it read
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").read_text() == "second"
    assert _mode(tmp_path / "a.txt") == 0o640


@pytest.mark.parametrize(
    "err, reason",
    [(errno.ENOSPC, "disk full (no space left on device)"), (errno.EROFS, "read-only file system"),
     (errno.EACCES, "permission denied")],
)  # fmt: skip
def test_failed_write_names_the_file_and_reason_and_removes_its_temp_file(
    tmp_path, monkeypatch, err, reason
):
    from mitremesh.errors import WriteError

    def fail(src, dst):
        raise OSError(err, os.strerror(err))

    write_text_atomic(tmp_path / "a.txt", "old")
    monkeypatch.setattr("mitremesh.atomic.os.replace", fail)
    with pytest.raises(WriteError) as info:
        write_text_atomic(tmp_path / "a.txt", "new")
    assert str(info.value) == f"[Errno {err}] cannot write: {reason}: '{tmp_path / 'a.txt'}'"
    assert info.value.filename == str(tmp_path / "a.txt")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]  # no temp file left
    assert (tmp_path / "a.txt").read_text() == "old"  # the old file is kept whole
