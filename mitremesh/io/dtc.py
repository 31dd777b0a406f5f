"""Digital Twin Catalog (DTC) object folders -> cameras and per-view files (layer 3).

Layout of one object folder (``--capture OBJECT``)::

    OBJECT/images/CameraRig.json        {"intrinsic": {"width", "height", "fov"}, "to_world": [...]}
    OBJECT/images/rgb/rgbNNNNNNN.png    photo of view N
    OBJECT/images/rgb/maskNNNNNNN.png   16-bit RGBA mask (also accepted in images/mask/)
    OBJECT/images/rgb/depthNNNNNNN.exr  camera-space z, 1e10 = background (or images/depth/)
    OBJECT/images/rgb/normalNNNNNNN.exr normal map (or images/normal/)

``to_world`` is a list of OpenGL camera-to-world 4x4 matrices (x right, y up, looking down
-z), converted like NeRF's (``c2w = M @ diag(1, -1, -1, 1)``). ``intrinsic`` is one dict for
all views or a list of one per view; ``fov`` is the **horizontal** field of view in degrees
(Mitsuba's default ``fov_axis``) with the principal point at the image centre and square
pixels. View ``k`` of ``to_world`` is the ``k``-th photo in number order; the counts must
match.

Masks are read by :func:`mitremesh.io.images.read_mask` (alpha when it varies, else the
colour channels). Depth maps go to :mod:`mitremesh.init.from_depth` (``init --depth
OBJECT/images/rgb``; values >= 1e9 mean no depth) and to ``mitremesh eval`` (depth error and
the Chamfer distance against the back-projected GT depth); ``meta["depth_paths"]`` and
``meta["normal_paths"]`` map each camera name to its file.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import numpy as np

from ..errors import FormatError, InputError
from .camera import Camera
from .cameras import GL_TO_CV, CameraSet, check_rigid
from .units import clip_range, scene_scale

RIG = Path("images") / "CameraRig.json"


def is_dtc(path: str | os.PathLike) -> bool:
    """True when ``path`` is a DTC object folder (holds ``images/CameraRig.json``)."""
    return (Path(path) / RIG).is_file()


def _numbered(folder: Path, prefix: str, suffixes: tuple[str, ...]) -> dict[int, Path]:
    """{number: file} of the files ``<prefix><digits><suffix>`` in ``folder``."""
    if not folder.is_dir():
        return {}
    pat = re.compile(rf"{prefix}(\d+)")
    out = {}
    for f in folder.iterdir():
        m = pat.fullmatch(f.stem)
        if m and f.suffix.lower() in suffixes and f.is_file():
            out[int(m.group(1))] = f
    return out


def _intrinsics(entry, where: str) -> dict:
    if not isinstance(entry, dict) or not {"width", "height", "fov"} <= set(entry):
        raise FormatError(f"{where}: expected an object with 'width', 'height', 'fov' (degrees)")
    try:
        w, h, fov = int(entry["width"]), int(entry["height"]), float(entry["fov"])
    except (TypeError, ValueError) as e:
        raise FormatError(f"{where}: width/height/fov must be numbers ({e})") from None
    if w <= 0 or h <= 0 or not 0 < fov < 180:
        raise FormatError(f"{where}: need width, height > 0 and 0 < fov < 180 degrees")
    f = 0.5 * w / math.tan(math.radians(fov) / 2)
    return {"fx": f, "fy": f, "cx": 0.5 * w, "cy": 0.5 * h, "width": w, "height": h}


def _read_rig(path: Path) -> tuple[list[dict], list[np.ndarray]]:
    try:
        rig = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise FormatError(f"{path}: malformed JSON at line {e.lineno}: {e.msg}") from None
    if not isinstance(rig, dict) or "intrinsic" not in rig or "to_world" not in rig:
        raise FormatError(f"{path}: needs 'intrinsic' and 'to_world'")
    mats = rig["to_world"]
    if not isinstance(mats, list) or not mats:
        raise FormatError(f"{path}: 'to_world' must be a non-empty list of 4x4 matrices")
    intr = rig["intrinsic"]
    if isinstance(intr, list) and len(intr) != len(mats):
        raise FormatError(f"{path}: 'intrinsic' lists {len(intr)} entries for {len(mats)} views")
    intrs = [
        _intrinsics(intr[k] if isinstance(intr, list) else intr, f"{path}: intrinsic")
        for k in range(len(mats))
    ]
    c2ws = []
    for k, m in enumerate(mats):
        try:
            arr = np.asarray(m, dtype=np.float64)
        except (TypeError, ValueError):
            raise FormatError(f"{path}: to_world[{k}] is not a numeric matrix") from None
        c2ws.append(check_rigid(arr, f"{path}: to_world[{k}]") @ GL_TO_CV)
    return intrs, c2ws


def load_dtc(path: str | os.PathLike) -> CameraSet:
    """Read a DTC object folder (see the module doc).

    Returns:
        A CameraSet; ``meta`` holds ``mask_paths``, ``depth_paths`` and ``normal_paths``
        (camera name -> file, views that have one) and ``numbers`` (file number per view).
    """
    root = Path(path)
    rig = root / RIG
    if not rig.is_file():
        raise FileNotFoundError(2, "no DTC images/CameraRig.json", str(root))
    intrs, c2ws = _read_rig(rig)
    rgb_dir = root / "images" / "rgb"
    rgb = _numbered(rgb_dir, "rgb", (".png", ".jpg", ".jpeg", ".exr"))
    if len(rgb) != len(c2ws):
        raise InputError(
            f"{rig}: {len(c2ws)} cameras in 'to_world' but {len(rgb)} rgbNNNNNNN images in "
            f"{rgb_dir}; image count does not match the cameras"
        )
    numbers = sorted(rgb)
    c2w_arr = np.array(c2ws)  # (N, 4, 4)
    _, scale = scene_scale(c2w_arr[:, :3, 3], forwards=c2w_arr[:, :3, 2])
    near, far = clip_range(scale)
    cams, extra = [], {"mask_paths": {}, "depth_paths": {}, "normal_paths": {}}
    found = {
        kind: {**_numbered(root / "images" / kind, kind, sfx), **_numbered(rgb_dir, kind, sfx)}
        for kind, sfx in (("mask", (".png",)), ("depth", (".exr",)), ("normal", (".exr",)))
    }
    for n, intr, c2w in zip(numbers, intrs, c2ws):
        name = rgb[n].stem
        cams.append(Camera(**intr, c2w=c2w, near=near, far=far, name=name))
        for kind, files in found.items():
            if n in files:
                extra[f"{kind}_paths"][name] = files[n]
    meta = {"source": [str(rig)], "numbers": numbers, **extra}
    return CameraSet(cams, [rgb[n] for n in numbers], None, meta)
