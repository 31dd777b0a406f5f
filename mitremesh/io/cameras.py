"""Camera file formats -> :class:`~mitremesh.io.camera.Camera` (layer 3, numpy only).

Readers: NeRF ``transforms*.json`` and DTU/NeuS ``cameras*.npz`` here, COLMAP text models
(``cameras.txt`` + ``images.txt``) in :mod:`mitremesh.io.colmap`; writers for NeRF and
COLMAP text so round trips can be tested.
Every reader returns cameras in the conventions of :mod:`mitremesh.io.camera` (OpenCV axes,
corner-origin pixel coordinates):

- NeRF ``transform_matrix`` is an OpenGL camera-to-world (x right, y up, z backwards):
  ``c2w = M @ diag(1, -1, -1, 1)``. ``camera_angle_x`` gives ``fx = W / (2 tan(a/2))`` with
  the principal point at the image centre ``(W/2, H/2)``. Explicit ``fl_x, fl_y, cx, cy``
  (instant-ngp / nerfstudio) are read as corner-origin continuous coordinates, i.e. exactly
  ours, so ``cx = W/2`` is the centre. Intrinsics may be top-level or per frame.
- COLMAP ``images.txt`` holds world-to-camera ``qw qx qy qz tx ty tz`` in OpenCV axes with
  corner-origin pixel coordinates (ours). Views are sorted by image name.
- DTU/NeuS: ``P = world_mat_i @ scale_mat_i`` is decomposed into K, R, t; OpenCV matrices use
  pixel-centre origin, so ``cx = K[0, 2] + 0.5``. The cameras live in the normalized
  (``scale_mat``) space; the matrices are returned in ``meta["scale_mats"]``.

Distortion coefficients must be zero (undistort first, e.g. COLMAP's image_undistorter).
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..atomic import write_text_atomic
from ..errors import FormatError, InputError
from .camera import Camera
from .units import clip_range, scene_scale

log = logging.getLogger(__name__)

#: OpenGL <-> OpenCV camera axes (its own inverse).
GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])
_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".exr", ".PNG", ".JPG", ".JPEG")


@dataclass
class CameraSet:
    """Cameras read from a calibration file.

    Attributes:
        cameras: one Camera per view, in file order (NeRF) or name order (COLMAP).
        image_paths: the image file of each view (resolved; may not exist).
        test_ids: view indices held out for testing, or None when the file names none.
        meta: format-specific extras (source file, scale matrices, ...).
    """

    cameras: list[Camera]
    image_paths: list[Path]
    test_ids: list[int] | None = None
    meta: dict = field(default_factory=dict)


def check_rigid(c2w: np.ndarray, where: str) -> np.ndarray:
    """Validate a (4, 4) or (3, 4) camera-to-world matrix; returns it as (4, 4)."""
    m = np.asarray(c2w, dtype=np.float64)
    if m.shape == (3, 4):
        m = np.vstack([m, [0, 0, 0, 1.0]])
    if m.shape != (4, 4) or not np.isfinite(m).all():
        raise FormatError(f"{where}: expected a finite 4x4 matrix, got shape {m.shape}")
    r = m[:3, :3]
    if np.abs(r.T @ r - np.eye(3)).max() > 1e-3 or np.linalg.det(r) < 0:
        raise FormatError(
            f"{where}: the rotation part is not a proper rotation (scaled or mirrored "
            "camera-to-world); remove the scale from the poses first"
        )
    return m


def _read_json(path: Path) -> dict:
    try:
        text = path.read_text()
    except FileNotFoundError as e:
        raise FileNotFoundError(2, "file not found", str(path)) from e
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise FormatError(
            f"{path}: malformed JSON at line {e.lineno} column {e.colno}: {e.msg}"
        ) from None
    if not isinstance(data, dict):
        raise FormatError(f"{path}: expected a JSON object at the top level")
    return data


def _resolve_image(root: Path, file_path: str) -> Path:
    """The image file a NeRF ``file_path`` names (which may lack its suffix)."""
    p = root / file_path
    if p.suffix and p.is_file():
        return p.resolve()
    for s in _IMAGE_SUFFIXES:
        q = p.with_name(p.name + s)
        if q.is_file():
            return q.resolve()
    return p.resolve() if p.suffix else p.with_name(p.name + ".png").resolve()


# -- NeRF ---------------------------------------------------------------------------------
def nerf_files(path: str | os.PathLike) -> list[Path]:
    """The transforms file(s) of a NeRF capture: ``[transforms.json]`` or ``[train, test]``."""
    path = Path(path)
    if path.is_file():
        return [path]
    if (path / "transforms.json").is_file():
        return [path / "transforms.json"]
    files = [path / f"transforms_{s}.json" for s in ("train", "test")]
    if not files[0].is_file():
        raise FileNotFoundError(2, "no transforms.json or transforms_train.json", str(path))
    return [f for f in files if f.is_file()]


def _intrinsics(src: dict, top: dict, where: str, size: tuple[int, int] | None) -> dict:
    """fx, fy, cx, cy, w, h from a frame dict ``src`` with fallback to the top level."""

    def get(key):
        return src.get(key, top.get(key))

    for k in ("k1", "k2", "k3", "k4", "p1", "p2"):
        if get(k) not in (None, 0, 0.0):
            raise InputError(f"{where}: distortion {k}={get(k)} is not supported; undistort first")
    w, h = get("w"), get("h")
    if w is None or h is None:
        if size is None:
            raise FormatError(f"{where}: no 'w'/'h' and no image to read the size from")
        w, h = size
    try:
        w, h = int(w), int(h)
        if get("fl_x") is not None:
            fx = float(get("fl_x"))
            fy = float(get("fl_y") if get("fl_y") is not None else fx)
        elif get("camera_angle_x") is not None:
            fx = 0.5 * w / math.tan(0.5 * float(get("camera_angle_x")))
            ay = get("camera_angle_y")
            fy = 0.5 * h / math.tan(0.5 * float(ay)) if ay is not None else fx
        else:
            raise FormatError(f"{where}: needs 'camera_angle_x' or 'fl_x' (focal length)")
        cx = float(get("cx")) if get("cx") is not None else 0.5 * w
        cy = float(get("cy")) if get("cy") is not None else 0.5 * h
    except (TypeError, ValueError) as e:
        raise FormatError(f"{where}: intrinsics must be numbers ({e})") from e
    return {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "width": w, "height": h}


def load_nerf(path: str | os.PathLike) -> CameraSet:
    """Read a NeRF capture's cameras (``transforms.json`` or ``transforms_{train,test}.json``).

    Args:
        path: the capture folder or one transforms JSON file.

    Returns:
        A CameraSet; ``test_ids`` are the frames of ``transforms_test.json`` or the indices in
        a top-level ``"held_out"`` list, else None. Without top-level ``near``/``far`` the
        clip range follows the scene scale (:func:`mitremesh.io.units.clip_range`). ``meta`` holds the top-level keys that are
        not frames.
    """
    cams: list[Camera] = []
    paths: list[Path] = []
    test_ids: list[int] | None = None
    meta: dict = {}
    files = nerf_files(path)
    for fi, jf in enumerate(files):
        data = _read_json(jf)
        frames = data.get("frames")
        if not isinstance(frames, list) or not frames:
            raise FormatError(f"{jf}: 'frames' must be a non-empty list")
        start = len(cams)
        size = None
        root = jf.parent
        for i, fr in enumerate(frames):
            where = f"{jf}: frames[{i}]"
            if not isinstance(fr, dict) or "file_path" not in fr or "transform_matrix" not in fr:
                raise FormatError(f"{where}: needs 'file_path' and 'transform_matrix'")
            img = _resolve_image(root, str(fr["file_path"]))
            has_size = all(fr.get(k, data.get(k)) is not None for k in ("w", "h"))
            if not has_size and size is None:
                size = _first_size(root, frames)
            intr = _intrinsics(fr, data, where, size)
            try:
                m = np.asarray(fr["transform_matrix"], dtype=np.float64)
            except (TypeError, ValueError) as e:
                raise FormatError(f"{where}.transform_matrix: not a numeric matrix") from e
            c2w = check_rigid(m, f"{where}.transform_matrix") @ GL_TO_CV
            near, far = data.get("near", 0.01), data.get("far", 1000.0)
            cams.append(Camera(**intr, c2w=c2w, near=near, far=far, name=img.stem))
            paths.append(img)
        if fi == 1:  # transforms_test.json
            test_ids = list(range(start, len(cams)))
        meta.update({k: v for k, v in data.items() if k != "frames"})
    if "held_out" in meta:
        held = meta["held_out"]
        if not isinstance(held, list) or not all(
            isinstance(i, int) and 0 <= i < len(cams) for i in held
        ):
            raise FormatError(
                f"{files[0]}: 'held_out' must list frame indices in [0, {len(cams) - 1}]"
            )
        test_ids = sorted(set(held) | set(test_ids or []))
    if "near" not in meta and "far" not in meta:  # clip range from the scene's own units
        c2w = np.array([c.c2w for c in cams])  # (N, 4, 4)
        near, far = clip_range(scene_scale(c2w[:, :3, 3], None, c2w[:, :3, 2])[1])
        cams = [replace(c, near=near, far=far) for c in cams]
    meta["source"] = [str(f) for f in files]
    return CameraSet(cams, paths, test_ids, meta)


def _first_size(root: Path, frames: list) -> tuple[int, int] | None:
    from .images import image_size

    for fr in frames:
        p = _resolve_image(root, str(fr.get("file_path", "")))
        if p.is_file():
            return image_size(p)
    return None


def save_nerf(
    path: str | os.PathLike,
    cameras: list[Camera],
    file_paths: list[str],
    held_out: list[int] | None = None,
    extra: dict | None = None,
) -> None:
    """Write a ``transforms.json`` (atomic).

    Shared intrinsics go to the top level (``w, h, fl_x, fl_y, cx, cy, camera_angle_x``),
    differing ones into each frame. ``file_paths`` are written as given (relative to the
    JSON's folder, with extension). ``extra`` adds top-level keys.
    """
    if len(cameras) != len(file_paths) or not cameras:
        raise InputError(f"{path}: need one file path per camera (got {len(file_paths)})")
    keys = ("w", "h", "fl_x", "fl_y", "cx", "cy")

    def intr(c: Camera) -> dict:
        return dict(zip(keys, (c.width, c.height, c.fx, c.fy, c.cx, c.cy)))

    first = intr(cameras[0])
    shared = all(intr(c) == first for c in cameras)
    out: dict = {}
    if shared:
        out.update(first)
        out["camera_angle_x"] = 2.0 * math.atan(0.5 * first["w"] / first["fl_x"])
    frames = []
    for c, fp in zip(cameras, file_paths):
        fr: dict = {"file_path": str(fp)}
        if not shared:
            fr.update(intr(c))
        fr["transform_matrix"] = (c.c2w @ GL_TO_CV).tolist()
        frames.append(fr)
    if held_out is not None:
        out["held_out"] = [int(i) for i in held_out]
    out.update(extra or {})
    out["frames"] = frames
    write_text_atomic(path, json.dumps(out, indent=2))


# -- DTU / NeuS ---------------------------------------------------------------------------
def dtu_indices(npz_keys: list[str]) -> list[int]:
    """Sorted view indices i with a ``world_mat_i`` key."""
    found = (re.fullmatch(r"world_mat_(\d+)", k) for k in npz_keys)
    return sorted(int(m.group(1)) for m in found if m)


def decompose_projection(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(3, 4) projection -> (K (3, 3) normalized, pixel-centre origin; w2c (4, 4))."""
    import cv2

    k, r, c = cv2.decomposeProjectionMatrix(np.ascontiguousarray(p[:3, :4]))[:3]
    k = k / k[2, 2]
    if k[0, 0] < 0 or k[1, 1] < 0:  # fold a negative focal into the rotation
        s = np.diag(np.sign(np.diag(k)))
        k, r = k @ s, s @ r
    center = (c[:3] / c[3]).ravel()
    w2c = np.eye(4)
    w2c[:3, :3], w2c[:3, 3] = r, -r @ center
    return k, w2c


def _dtu_camera(p: np.ndarray, width: int, height: int, name: str, where: str):
    """(Camera, K) of the (3, 4) projection ``p``; FormatError naming ``where`` when ``p``
    is no camera (singular 3x3 part, e.g. all zeros, or a non-finite decomposition)."""
    m = p[:3, :3]
    scale = float(np.abs(m).max())
    if scale == 0 or abs(np.linalg.det(m / scale)) < 1e-12:
        raise FormatError(
            f"{where}: singular projection matrix (its 3x3 part has rank "
            f"{np.linalg.matrix_rank(m)}); expected a full-rank camera projection"
        )
    k, w2c = decompose_projection(p)
    try:
        cam = Camera(fx=k[0, 0], fy=k[1, 1], cx=k[0, 2] + 0.5, cy=k[1, 2] + 0.5,
                     width=width, height=height, c2w=np.linalg.inv(w2c), name=name)  # fmt: skip
    except (ValueError, np.linalg.LinAlgError) as e:
        raise FormatError(f"{where}: not a valid camera projection ({e})") from None
    return cam, k


def load_dtu(
    path: str | os.PathLike, width: int, height: int, indices: list[int] | None = None
) -> CameraSet:
    """Read DTU/NeuS cameras (``world_mat_i`` and ``scale_mat_i``) from an ``.npz`` file.

    Args:
        path: the ``cameras*.npz`` file.
        width, height: image size in pixels (the npz does not store it).
        indices: view indices to read (default: every ``world_mat_i``, sorted).

    Returns:
        A CameraSet (``image_paths`` empty: DTU images are matched by the capture loader);
        ``meta["scale_mats"]`` holds each view's (4, 4) ``scale_mat`` (normalized ->
        original, millimetres) and ``meta["skew_px"]`` the largest ignored skew term.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "file not found", str(path))
    try:
        data = np.load(path)
        keys = list(data.keys())
    except Exception as e:
        raise FormatError(f"{path}: not a readable .npz file ({e})") from e
    avail = dtu_indices(keys)
    if not avail:
        raise FormatError(f"{path}: no 'world_mat_<i>' arrays (NeuS/DTU camera layout)")
    cams, scales, skew = [], [], 0.0
    for i in indices if indices is not None else avail:
        if i not in avail:
            raise FormatError(f"{path}: no 'world_mat_{i}'")
        wm = np.asarray(data[f"world_mat_{i}"], dtype=np.float64)
        sm = np.asarray(data[f"scale_mat_{i}"] if f"scale_mat_{i}" in keys else np.eye(4))
        if wm.shape not in ((4, 4), (3, 4)) or sm.shape != (4, 4):
            raise FormatError(f"{path}: world_mat_{i}/scale_mat_{i} must be 4x4")
        if not (np.isfinite(wm).all() and np.isfinite(sm).all()):
            raise FormatError(f"{path}: world_mat_{i} or scale_mat_{i} is not finite")
        cam, k = _dtu_camera(wm[:3] @ sm, width, height, f"{i:06d}", f"{path}: world_mat_{i}")
        skew = max(skew, abs(float(k[0, 1])))
        cams.append(cam)
        scales.append(sm.astype(np.float64))
    meta = {"source": [str(path)], "scale_mats": scales, "indices": list(indices or avail)}
    meta["skew_px"] = skew
    return CameraSet(cams, [], None, meta)
