"""COLMAP models (text ``cameras.txt``/``images.txt`` or binary ``*.bin``) <-> Cameras (layer 3).

``images.txt``/``images.bin`` hold world-to-camera ``qw qx qy qz tx ty tz`` in OpenCV axes,
and COLMAP's pixel coordinates are corner-origin like ours, so only the pose is inverted.
The model folder is ``sparse/0``, ``sparse`` or the capture folder itself; text is read when
``cameras.txt`` exists, else the binary model (:mod:`mitremesh.io.colmap_binary`).

Camera models: SIMPLE_PINHOLE, PINHOLE, and the distorted SIMPLE_RADIAL, RADIAL, OPENCV and
FULL_OPENCV, whose coefficients are returned in OpenCV order in ``meta["distortion"]``
(camera name -> (k1, k2, p1, p2[, k3..k6])) so that the capture loader undistorts the
images and masks with OpenCV onto the same pinhole camera. Fisheye and other models are
refused (undistort with ``colmap image_undistorter`` first).

``meta["points"]`` holds the sparse points of ``points3D`` ((N, 3), possibly empty); with
them the camera clip range is set relative to the scene size (see :mod:`mitremesh.io.units`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..atomic import write_text_atomic
from ..errors import FormatError, InputError
from ..geometry import matrix_to_quat, quat_to_matrix
from . import colmap_binary
from .camera import Camera
from .cameras import CameraSet
from .units import clip_range, scene_scale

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
    """The folder holding ``cameras.txt``/``images.txt`` or ``cameras.bin``/``images.bin``."""
    path = Path(path)
    for d in (path / "sparse" / "0", path / "sparse", path):
        if (d / "cameras.txt").is_file() or (d / "cameras.bin").is_file():
            return d
    raise FileNotFoundError(
        2, "no COLMAP cameras.txt or cameras.bin (looked in sparse/0, sparse, .)", str(path)
    )


def _data_lines(path: Path) -> list[tuple[int, str]]:
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError as e:
        raise FileNotFoundError(2, "file not found", str(path)) from e
    return [(n + 1, s.strip()) for n, s in enumerate(lines) if not s.lstrip().startswith("#")]


def camera_intrinsics(
    model: str, width: int, height: int, params: list[float], where: str
) -> tuple[dict, np.ndarray | None]:
    """Pinhole intrinsics and OpenCV distortion coefficients of one COLMAP camera.

    Returns:
        (``{fx, fy, cx, cy, width, height}``, (4,) or (8,) coefficients k1 k2 p1 p2 [k3..k6],
        or None when every coefficient is zero).
    """
    if model not in _COLMAP_MODELS:
        raise InputError(
            f"{where}: camera model {model} is not supported (expected one of "
            f"{', '.join(_COLMAP_MODELS)}); undistort with 'colmap image_undistorter' first"
        )
    names, lead = _COLMAP_MODELS[model]
    names = names.split()
    if len(params) != len(names):
        raise FormatError(f"{where}: {model} needs {len(names)} parameters ({' '.join(names)})")
    if not np.isfinite(params).all() or params[0] <= 0 or width <= 0 or height <= 0:
        raise FormatError(f"{where}: camera size and focal length must be finite and > 0")
    fx = params[0]
    fy = params[1] if lead == 4 else fx
    intr = {"fx": fx, "fy": fy, "cx": params[lead - 2], "cy": params[lead - 1]}
    intr.update(width=int(width), height=int(height))
    k = np.asarray(params[lead:], dtype=np.float64)
    if not np.any(np.abs(k) > 1e-12):
        return intr, None
    if len(k) < 4:  # SIMPLE_RADIAL (k) and RADIAL (k1, k2): no tangential terms
        k = np.concatenate([k, np.zeros(4 - len(k))])
    return intr, k


def _read_colmap_cameras(path: Path) -> dict[int, tuple[str, int, int, list[float]]]:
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
        try:
            out[int(tok[0])] = (tok[1], int(tok[2]), int(tok[3]), [float(t) for t in tok[4:]])
        except ValueError as e:
            raise FormatError(f"{where}: non-numeric camera field ({e})") from e
    return out


def _read_colmap_images(path: Path) -> list[tuple[int, np.ndarray, np.ndarray, int, str]]:
    """``images.txt`` -> [(image id, q (4,), t (3,), camera id, name)]."""
    lines = _data_lines(path)
    entries = []
    i = 0
    while i < len(lines):
        n, line = lines[i]
        if not line:  # blank lines only occur as empty POINTS2D lines
            i += 1
            continue
        tok = line.split()
        where = f"{path}:{n}"
        if len(tok) < 10:
            raise FormatError(f"{where}: expected 'IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME'")
        try:
            vals = [float(t) for t in tok[1:8]]
            iid, cid = int(tok[0]), int(tok[8])
        except ValueError as e:
            raise FormatError(f"{where}: non-numeric pose field ({e})") from e
        entries.append((iid, np.array(vals[:4]), np.array(vals[4:]), cid, " ".join(tok[9:])))
        i += 2  # the POINTS2D line follows every image line
    return entries


def _read_points_txt(path: Path) -> np.ndarray:
    """(N, 3) positions of ``points3D.txt`` (empty when the file is absent)."""
    if not path.is_file():
        return np.zeros((0, 3))
    pts = []
    for n, line in _data_lines(path):
        if line:
            try:
                pts.append([float(v) for v in line.split()[1:4]])
            except ValueError as e:
                raise FormatError(f"{path}:{n}: non-numeric point ({e})") from e
    return np.asarray(pts, dtype=np.float64).reshape(-1, 3)


def _read_model(d: Path) -> tuple[dict, list, np.ndarray, Path]:
    """(cameras, images, points, images file) of the text or binary model in ``d``."""
    if (d / "cameras.txt").is_file():
        files = (d / "cameras.txt", d / "images.txt", d / "points3D.txt")
        return (
            _read_colmap_cameras(files[0]),
            _read_colmap_images(files[1]),
            _read_points_txt(files[2]),
            files[1],
        )
    pts = d / "points3D.bin"
    return (
        colmap_binary.read_cameras_bin(d / "cameras.bin"),
        colmap_binary.read_images_bin(d / "images.bin"),
        colmap_binary.read_points3d_bin(pts) if pts.is_file() else np.zeros((0, 3)),
        d / "images.bin",
    )


def load_colmap(path: str | os.PathLike) -> CameraSet:
    """Read a COLMAP text or binary model; images are expected in ``<path>/images/<NAME>``.

    Args:
        path: the capture folder (holding ``sparse/0``, ``sparse`` or the model files).

    Returns:
        A CameraSet sorted by image name; ``meta`` holds ``names`` (image names),
        ``distortion`` (camera name -> OpenCV coefficients, distorted cameras only),
        ``points`` (N, 3) and ``model`` ("text" or "binary").
    """
    root = Path(path)
    d = colmap_dir(root)
    raw_cams, images, points, img_file = _read_model(d)
    intr = {cid: camera_intrinsics(*c, where=f"{d}: camera {cid}") for cid, c in raw_cams.items()}
    entries = []
    for iid, q, t, cid, name in images:
        where = f"{img_file}: image {iid} ({name})"
        if cid not in intr:
            raise FormatError(f"{where}: CAMERA_ID {cid} is not in the cameras file")
        if not np.isfinite(q).all() or np.linalg.norm(q) < 1e-9 or not np.isfinite(t).all():
            raise FormatError(f"{where}: invalid quaternion or translation")
        w2c = np.eye(4)
        w2c[:3, :3], w2c[:3, 3] = quat_to_matrix(q), t
        entries.append((name, cid, np.linalg.inv(w2c)))
    if not entries:
        raise FormatError(f"{img_file}: no images")
    entries.sort(key=lambda e: e[0])
    c2ws = np.array([e[2] for e in entries])  # (N, 4, 4)
    _, scale = scene_scale(c2ws[:, :3, 3], points, c2ws[:, :3, 2])
    near, far = clip_range(scale)
    cams = [
        Camera(**intr[cid][0], c2w=c2w, near=near, far=far, name=Path(name).stem)
        for name, cid, c2w in entries
    ]
    dist = {Path(n).stem: intr[cid][1] for n, cid, _ in entries if intr[cid][1] is not None}
    paths = [(root / "images" / name).resolve() for name, _, _ in entries]
    meta = {"source": [str(d)], "names": [e[0] for e in entries], "distortion": dist}
    meta.update(points=points, model="text" if img_file.suffix == ".txt" else "binary")
    return CameraSet(cams, paths, None, meta)


def save_colmap(
    folder: str | os.PathLike,
    cameras: list[Camera],
    names: list[str],
    binary: bool = False,
    points: np.ndarray | None = None,
) -> None:
    """Write a PINHOLE model: ``cameras``/``images``/``points3D`` as ``.txt`` or ``.bin``.

    Args:
        folder: the model folder (e.g. ``sparse/0``).
        cameras: one camera per image; equal intrinsics share one COLMAP camera.
        names: image file names (relative to ``images/``).
        binary: write COLMAP's binary model instead of text.
        points: (N, 3) sparse points for ``points3D`` (None = none).
    """
    folder = Path(folder)
    if len(cameras) != len(names) or not cameras:
        raise InputError(f"{folder}: need one image name per camera (got {len(names)})")
    intr: dict[int, tuple[str, int, int, list[float]]] = {}
    ids: dict[tuple, int] = {}
    images = []
    for k, (c, name) in enumerate(zip(cameras, names)):
        key = (c.width, c.height, c.fx, c.fy, c.cx, c.cy)
        if key not in ids:
            ids[key] = len(ids) + 1
            intr[ids[key]] = ("PINHOLE", c.width, c.height, [c.fx, c.fy, c.cx, c.cy])
        w2c = np.linalg.inv(c.c2w)
        images.append((k + 1, matrix_to_quat(w2c[:3, :3]), w2c[:3, 3], ids[key], name))
    if binary:
        colmap_binary.write_model_bin(folder, intr, images, points)
        return
    cam_lines = [
        f"{cid} {m} {w} {h} " + " ".join(repr(float(v)) for v in prm)
        for cid, (m, w, h, prm) in intr.items()
    ]
    img_lines = []
    for iid, q, t, cid, name in images:
        img_lines += [f"{iid} " + " ".join(repr(float(v)) for v in (*q, *t)) + f" {cid} {name}", ""]
    pts = np.zeros((0, 3)) if points is None else np.asarray(points, dtype=np.float64)
    pt_lines = [
        f"{k + 1} " + " ".join(repr(float(v)) for v in p) + " 128 128 128 0"
        for k, p in enumerate(pts)
    ]
    write_text_atomic(folder / "cameras.txt", "# mitremesh\n" + "\n".join(cam_lines) + "\n")
    write_text_atomic(folder / "images.txt", "# mitremesh\n" + "\n".join(img_lines) + "\n")
    write_text_atomic(folder / "points3D.txt", "# mitremesh\n" + "\n".join(pt_lines) + "\n")
