"""COLMAP binary models (``cameras.bin``, ``images.bin``, ``points3D.bin``), numpy/struct only.

The layout is the one of COLMAP's ``scripts/python/read_write_model.py`` (little-endian):

- ``cameras.bin``: uint64 count; per camera int32 id, int32 model id, uint64 width,
  uint64 height, then the model's float64 parameters.
- ``images.bin``: uint64 count; per image int32 id, float64 qw qx qy qz tx ty tz (world to
  camera), int32 camera id, the name as NUL-terminated bytes, uint64 point count, then per
  point float64 x, y and int64 point3D id.
- ``points3D.bin``: uint64 count; per point uint64 id, float64 x y z, uint8 r g b, float64
  error, uint64 track length, then per track element int32 image id, int32 point2D index.

The readers return the same raw records as the text parser of :mod:`mitremesh.io.colmap`,
which turns them into cameras; truncated or inconsistent files raise :class:`FormatError`.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from ..atomic import write_bytes_atomic
from ..errors import FormatError

#: COLMAP model id -> (name, number of parameters), as in COLMAP's CAMERA_MODELS.
MODEL_IDS = {
    0: ("SIMPLE_PINHOLE", 3),
    1: ("PINHOLE", 4),
    2: ("SIMPLE_RADIAL", 4),
    3: ("RADIAL", 5),
    4: ("OPENCV", 8),
    5: ("OPENCV_FISHEYE", 8),
    6: ("FULL_OPENCV", 12),
    7: ("FOV", 5),
    8: ("SIMPLE_RADIAL_FISHEYE", 4),
    9: ("RADIAL_FISHEYE", 5),
    10: ("THIN_PRISM_FISHEYE", 12),
}
MODEL_NAMES = {name: (mid, n) for mid, (name, n) in MODEL_IDS.items()}


class _Reader:
    """Sequential little-endian reads that name the file when it ends too early."""

    def __init__(self, path: Path):
        self.path = path
        try:
            self.data = path.read_bytes()
        except FileNotFoundError as e:
            raise FileNotFoundError(2, "file not found", str(path)) from e
        self.pos = 0

    def read(self, fmt: str) -> tuple:
        size = struct.calcsize("<" + fmt)
        if self.pos + size > len(self.data):
            raise FormatError(
                f"{self.path}: truncated at byte {self.pos} (expected {size} more bytes); "
                "not a COLMAP binary model"
            )
        out = struct.unpack_from("<" + fmt, self.data, self.pos)
        self.pos += size
        return out

    def skip(self, nbytes: int) -> None:
        if self.pos + nbytes > len(self.data):
            raise FormatError(f"{self.path}: truncated at byte {self.pos}")
        self.pos += nbytes

    def name(self) -> str:
        end = self.data.find(b"\0", self.pos)
        if end < 0:
            raise FormatError(f"{self.path}: image name at byte {self.pos} is not terminated")
        raw, self.pos = self.data[self.pos : end], end + 1
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as e:
            raise FormatError(f"{self.path}: image name at byte {end} is not UTF-8") from e

    def done(self) -> None:
        if self.pos != len(self.data):
            raise FormatError(f"{self.path}: {len(self.data) - self.pos} unexpected trailing bytes")


def read_cameras_bin(path: str | Path) -> dict[int, tuple[str, int, int, list[float]]]:
    """``cameras.bin`` -> {camera id: (model name, width, height, parameters)}."""
    r = _Reader(Path(path))
    (count,) = r.read("Q")
    out = {}
    for _ in range(count):
        cid, mid, w, h = r.read("iiQQ")
        if mid not in MODEL_IDS:
            raise FormatError(f"{path}: camera {cid} has unknown model id {mid}")
        name, n = MODEL_IDS[mid]
        out[cid] = (name, int(w), int(h), [float(v) for v in r.read("d" * n)])
    r.done()
    return out


def read_images_bin(path: str | Path) -> list[tuple[int, np.ndarray, np.ndarray, int, str]]:
    """``images.bin`` -> [(image id, q (4,) w-first, t (3,), camera id, name)] (2-D points skipped)."""
    r = _Reader(Path(path))
    (count,) = r.read("Q")
    out = []
    for _ in range(count):
        vals = r.read("idddddddi")
        name = r.name()
        (npts,) = r.read("Q")
        r.skip(24 * npts)  # x, y float64 + point3D id int64
        out.append((vals[0], np.array(vals[1:5]), np.array(vals[5:8]), vals[8], name))
    r.done()
    return out


def read_points3d_bin(path: str | Path) -> np.ndarray:
    """``points3D.bin`` -> (N, 3) float64 point positions (colours and tracks skipped)."""
    r = _Reader(Path(path))
    (count,) = r.read("Q")
    pts = np.empty((count, 3))
    for k in range(count):
        vals = r.read("QdddBBBdQ")
        pts[k] = vals[1:4]
        r.skip(8 * vals[-1])  # track: int32 image id + int32 point2D index
    r.done()
    return pts


def write_model_bin(
    folder: str | Path,
    cameras: dict[int, tuple[str, int, int, list[float]]],
    images: list[tuple[int, np.ndarray, np.ndarray, int, str]],
    points: np.ndarray | None = None,
) -> None:
    """Write ``cameras.bin``, ``images.bin`` and ``points3D.bin`` (atomic each).

    Args:
        folder: output folder (e.g. ``sparse/0``).
        cameras: {camera id: (model name, width, height, parameters)}.
        images: [(image id, q (4,) w first, t (3,) world-to-camera, camera id, name)];
            written without 2-D points.
        points: (N, 3) positions (grey colour, error 0, empty tracks), or None for none.
    """
    folder = Path(folder)
    buf = [struct.pack("<Q", len(cameras))]
    for cid, (model, w, h, params) in cameras.items():
        mid, n = MODEL_NAMES[model]
        if len(params) != n:
            raise ValueError(f"camera {cid}: {model} needs {n} parameters, got {len(params)}")
        buf.append(struct.pack("<iiQQ" + "d" * n, cid, mid, w, h, *params))
    write_bytes_atomic(folder / "cameras.bin", b"".join(buf))
    buf = [struct.pack("<Q", len(images))]
    for iid, q, t, cid, name in images:
        buf.append(struct.pack("<idddddddi", iid, *map(float, q), *map(float, t), cid))
        buf.append(name.encode("utf-8") + b"\0" + struct.pack("<Q", 0))
    write_bytes_atomic(folder / "images.bin", b"".join(buf))
    pts = np.zeros((0, 3)) if points is None else np.asarray(points, dtype=np.float64)
    buf = [struct.pack("<Q", len(pts))]
    for k, p in enumerate(pts):
        buf.append(struct.pack("<QdddBBBdQ", k + 1, *p, 128, 128, 128, 0.0, 0))
    write_bytes_atomic(folder / "points3D.bin", b"".join(buf))
