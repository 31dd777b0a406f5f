"""COLMAP text models (``cameras.txt``, ``images.txt``) <-> Cameras (layer 3, numpy only).

``images.txt`` holds world-to-camera ``qw qx qy qz tx ty tz`` in OpenCV axes, and COLMAP's
pixel coordinates are corner-origin like ours, so only the pose is inverted. Supported
camera models: SIMPLE_PINHOLE, PINHOLE, and SIMPLE_RADIAL / RADIAL / OPENCV / FULL_OPENCV
with all distortion coefficients zero (undistort with ``colmap image_undistorter`` first).
Binary models (``cameras.bin``) are rejected with the conversion command to run.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..atomic import write_text_atomic
from ..errors import FormatError, InputError
from ..geometry import matrix_to_quat, quat_to_matrix
from .camera import Camera
from .cameras import CameraSet

# -- reading --------------------------------------------------------------------------
_COLMAP_MODELS = {  # model -> (parameter names, number of leading intrinsics)
    "SIMPLE_PINHOLE": ("f cx cy", 3),
    "PINHOLE": ("fx fy cx cy", 4),
    "SIMPLE_RADIAL": ("f cx cy k", 3),
    "RADIAL": ("f cx cy k1 k2", 3),
    "OPENCV": ("fx fy cx cy k1 k2 p1 p2", 4),
    "FULL_OPENCV": ("fx fy cx cy k1 k2 p1 p2 k3 k4 k5 k6", 4),
}


def colmap_dir(path: str | os.PathLike) -> Path:
    """The folder holding ``cameras.txt`` and ``images.txt`` for a COLMAP capture folder."""
    path = Path(path)
    for d in (path / "sparse" / "0", path / "sparse", path):
        if (d / "cameras.txt").is_file():
            return d
        if (d / "cameras.bin").is_file():
            raise InputError(
                f"{d / 'cameras.bin'}: binary COLMAP models are not supported; convert with "
                "'colmap model_converter --output_type TXT'"
            )
    raise FileNotFoundError(2, "no COLMAP cameras.txt (looked in sparse/0, sparse, .)", str(path))


def _data_lines(path: Path) -> list[tuple[int, str]]:
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError as e:
        raise FileNotFoundError(2, "file not found", str(path)) from e
    return [(n + 1, s.strip()) for n, s in enumerate(lines) if not s.lstrip().startswith("#")]


def _read_colmap_cameras(path: Path) -> dict[int, dict]:
    out = {}
    for n, line in _data_lines(path):
        if not line:
            continue
        tok = line.split()
        where = f"{path}:{n}"
        if len(tok) < 4 or tok[1] not in _COLMAP_MODELS:
            raise FormatError(
                f"{where}: expected 'CAMERA_ID MODEL WIDTH HEIGHT PARAMS...' with MODEL one "
                f"of {', '.join(_COLMAP_MODELS)}"
            )
        names, lead = _COLMAP_MODELS[tok[1]]
        names = names.split()
        try:
            cid, w, h = int(tok[0]), int(tok[2]), int(tok[3])
            params = [float(t) for t in tok[4:]]
        except ValueError as e:
            raise FormatError(f"{where}: non-numeric camera field ({e})") from e
        if len(params) != len(names):
            raise FormatError(
                f"{where}: {tok[1]} needs {len(names)} parameters ({' '.join(names)})"
            )
        if any(abs(p) > 1e-12 for p in params[lead:]):
            raise InputError(
                f"{where}: camera {cid} ({tok[1]}) has non-zero distortion; undistort the "
                "images first (colmap image_undistorter)"
            )
        fx = params[0]
        fy = params[1] if lead == 4 else fx
        cx, cy = params[lead - 2], params[lead - 1]
        out[cid] = {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "width": w, "height": h}
    return out


def load_colmap(path: str | os.PathLike) -> CameraSet:
    """Read a COLMAP text model; images are expected in ``<path>/images/<NAME>``.

    Args:
        path: the capture folder (holding ``sparse/0``, ``sparse`` or the txt files itself).
    """
    root = Path(path)
    d = colmap_dir(root)
    intr = _read_colmap_cameras(d / "cameras.txt")
    img_file = d / "images.txt"
    lines = _data_lines(img_file)
    entries = []
    i = 0
    while i < len(lines):
        n, line = lines[i]
        if not line:  # blank lines only occur as empty POINTS2D lines
            i += 1
            continue
        tok = line.split()
        where = f"{img_file}:{n}"
        if len(tok) < 10:
            raise FormatError(f"{where}: expected 'IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME'")
        try:
            q = np.array([float(t) for t in tok[1:5]])
            t = np.array([float(v) for v in tok[5:8]])
            cid = int(tok[8])
        except ValueError as e:
            raise FormatError(f"{where}: non-numeric pose field ({e})") from e
        if cid not in intr:
            raise FormatError(f"{where}: CAMERA_ID {cid} is not in {d / 'cameras.txt'}")
        if not np.isfinite(q).all() or np.linalg.norm(q) < 1e-9 or not np.isfinite(t).all():
            raise FormatError(f"{where}: invalid quaternion or translation")
        name = " ".join(tok[9:])
        w2c = np.eye(4)
        w2c[:3, :3], w2c[:3, 3] = quat_to_matrix(q), t
        entries.append((name, cid, np.linalg.inv(w2c)))
        i += 2  # the POINTS2D line follows every image line
    if not entries:
        raise FormatError(f"{img_file}: no images")
    entries.sort(key=lambda e: e[0])
    image_root = root / "images"
    cams = [Camera(**intr[cid], c2w=c2w, name=Path(name).stem) for name, cid, c2w in entries]
    paths = [(image_root / name).resolve() for name, _, _ in entries]
    return CameraSet(cams, paths, None, {"source": [str(d)], "names": [e[0] for e in entries]})


def save_colmap(folder: str | os.PathLike, cameras: list[Camera], names: list[str]) -> None:
    """Write ``cameras.txt`` (PINHOLE), ``images.txt`` and an empty ``points3D.txt``."""
    folder = Path(folder)
    if len(cameras) != len(names) or not cameras:
        raise InputError(f"{folder}: need one image name per camera (got {len(names)})")
    ids: dict[tuple, int] = {}
    cam_lines, img_lines = [], []
    for k, (c, name) in enumerate(zip(cameras, names)):
        key = (c.width, c.height, c.fx, c.fy, c.cx, c.cy)
        if key not in ids:
            ids[key] = len(ids) + 1
            cam_lines.append(
                f"{ids[key]} PINHOLE {c.width} {c.height} {c.fx!r} {c.fy!r} {c.cx!r} {c.cy!r}"
            )
        w2c = np.linalg.inv(c.c2w)
        q, t = matrix_to_quat(w2c[:3, :3]), w2c[:3, 3]
        vals = " ".join(repr(float(v)) for v in (*q, *t))
        img_lines += [f"{k + 1} {vals} {ids[key]} {name}", ""]
    write_text_atomic(folder / "cameras.txt", "# mitremesh\n" + "\n".join(cam_lines) + "\n")
    write_text_atomic(folder / "images.txt", "# mitremesh\n" + "\n".join(img_lines) + "\n")
    write_text_atomic(folder / "points3D.txt", "# mitremesh: no points\n")
