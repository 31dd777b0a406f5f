"""Mitsuba scene XML as input: its perspective sensors as Cameras, its first mesh as a Mesh.

The scene is loaded with ``mi.load_file`` (after :func:`mitremesh.backend.ensure`), so every
transform form, default and include Mitsuba accepts works. Each ``perspective`` sensor
becomes a :class:`~mitremesh.io.camera.Camera`, converted exactly inversely to
:func:`mitremesh.render.sensors.sensor_dict`:

- ``fx = fy = W / (2 tan(x_fov / 2))`` (square pixels; ``x_fov`` as Mitsuba resolves it from
  ``fov``/``fov_axis``/``focal_length``), ``cx = W (1/2 - principal_point_offset_x)``,
  ``cy = H (1/2 - principal_point_offset_y)``, W, H = the film's full size (a crop window
  is ignored), ``near_clip``/``far_clip`` -> near/far;
- ``c2w = to_world @ diag(-1, -1, 1, 1)`` (Mitsuba: +x left, +y up; OpenCV: +x right, +y down).

Other sensor types are skipped with a warning.

**Images convention.** A sensor cannot carry a file name, so photos sit next to the XML:
``<xml folder>/images/`` holds one image per sensor, matched by the sensor's ``id``
(``<sensor id="view_003">`` <-> ``images/view_003.png``/``.jpg``/``.exr``) or, when a
sensor has no id or no such file, by sorted file order (then the image count must equal
the sensor count). Masks likewise from ``<xml folder>/masks/``, else the images' alpha.
This is what :func:`mitremesh.load_capture` uses for a ``.xml`` path (:func:`index_scene`).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import backend
from ..errors import FormatError, InputError
from ..io import capture as capmod
from ..io.camera import Camera
from ..io.cameras import check_rigid
from ..io.images import IMAGE_SUFFIXES
from ..mesh import Mesh, validate

log = logging.getLogger(__name__)

_MI_TO_CV = np.diag([-1.0, -1.0, 1.0, 1.0])  # its own inverse (see render/sensors.py)


@dataclass
class SceneInput:
    """What a scene XML provides.

    Attributes:
        cameras: one Camera per perspective sensor, in scene order.
        mesh: the first mesh shape (positions after ``to_world``, faces, ``color`` from a
            ``vertex_color`` attribute when present), or None.
        image_paths, mask_paths: per camera, following the images convention (None when
            there is no file).
        meta: ``sensor_ids``, ``shapes`` (id and class of every shape), ``mesh_report``.
    """

    cameras: list[Camera]
    mesh: Mesh | None
    image_paths: list[Path | None]
    mask_paths: list[Path | None]
    meta: dict = field(default_factory=dict)


def _scalar(v) -> float:
    return float(np.asarray(v).ravel()[0])


def sensor_camera(sensor, name: str = "") -> Camera:
    """A loaded Mitsuba perspective sensor -> Camera (see the module doc for the mapping)."""
    import mitsuba as mi

    p = mi.traverse(sensor)
    w, h = (int(v) for v in p["film.size"])
    fx = 0.5 * w / np.tan(0.5 * np.radians(_scalar(p["x_fov"])))
    to_world = np.asarray(p["to_world"].matrix, dtype=np.float64).reshape(4, 4)
    c2w = check_rigid(to_world, f"sensor {name!r} to_world") @ _MI_TO_CV
    return Camera(
        fx=fx,
        fy=fx,
        cx=w * (0.5 - _scalar(p["principal_point_offset_x"])),
        cy=h * (0.5 - _scalar(p["principal_point_offset_y"])),
        width=w,
        height=h,
        c2w=c2w,
        near=_scalar(p["near_clip"]),
        far=_scalar(p["far_clip"]),
        name=name,
    )


def mesh_from_shape(shape, source: str, report: list[str]) -> Mesh:
    """A loaded Mitsuba mesh shape -> Mesh (``vertex_color`` -> ``color`` in [0, 1])."""
    import mitsuba as mi

    p = mi.traverse(shape)
    pos = np.asarray(p["vertex_positions"], dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(p["faces"], dtype=np.int64).reshape(-1, 3)
    attrs = {}
    if "vertex_color" in p.keys():
        col = np.asarray(p["vertex_color"], dtype=np.float64)
        k = col.size // max(len(pos), 1)
        col = col.reshape(len(pos), k)[:, :3]
        if col.size and col.max() > 1.0 + 1e-6:
            # Mitsuba keeps uchar PLY colours as 0..255 values.
            report.append("vertex_color in 0..255 divided by 255")
            col = col / 255.0
        if col.shape[1] == 3:
            attrs["color"] = col
    return Mesh(pos, faces, attrs)


def _match_files(folder: Path, ids: list[str], what: str, required: bool) -> list[Path | None]:
    if not folder.is_dir():
        return [None] * len(ids)
    files = sorted(f for f in folder.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
    by_stem = {f.stem: f for f in files}
    if all(i and i in by_stem for i in ids):
        return [by_stem[i] for i in ids]
    if len(files) == len(ids):
        return list(files)
    if required:
        raise InputError(
            f"{folder}: {len(files)} {what} for {len(ids)} sensors; name them after the "
            "sensor ids or provide one per sensor in sorted order"
        )
    return [by_stem.get(i) for i in ids]


def load_scene(path: str | os.PathLike, **params) -> SceneInput:
    """Read sensors, the first mesh and the image/mask files of a Mitsuba scene XML.

    Args:
        path: the ``.xml`` file.
        **params: values for ``$name`` parameters of the XML (passed to ``mi.load_file``).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "scene file not found", str(path))
    mi = backend.ensure()
    try:
        scene = mi.load_file(str(path), **params)
    except RuntimeError as e:
        msg = " ".join(str(e).split())
        if msg.startswith("["):  # drop Mitsuba's "[parser.cpp:123]" source location
            msg = msg.split("]", 1)[-1].strip()
        raise FormatError(f"{path}: Mitsuba cannot load the scene: {msg}") from None
    cams, ids = [], []
    for k, s in enumerate(scene.sensors()):
        if s.class_name() != "PerspectiveCamera":
            log.warning(
                "%s: sensor %d is a %s; only perspective sensors are used", path, k, s.class_name()
            )
            continue
        sid = s.id()
        cams.append(sensor_camera(s, name=sid or f"sensor_{k:03d}"))
        ids.append(sid)
    if not cams:
        raise InputError(f"{path}: the scene has no perspective sensor")
    shapes = [(sh.id(), sh.class_name()) for sh in scene.shapes()]
    meshes = [sh for sh in scene.shapes() if sh.is_mesh()]
    mesh, report = None, []
    if meshes:
        mesh = mesh_from_shape(meshes[0], str(path), report)
        mesh, fixes = validate(mesh, source=f"{path} (shape {meshes[0].id()!r})", repair=True)
        report += fixes
        if len(meshes) > 1:
            report.append(f"used the first of {len(meshes)} mesh shapes ({meshes[0].id()!r})")
    root = path.parent
    images = _match_files(root / "images", ids, "images", required=False)
    masks = _match_files(root / "masks", ids, "masks", required=False)
    meta = {"sensor_ids": ids, "shapes": shapes, "mesh_report": report, "source": [str(path)]}
    return SceneInput(cams, mesh, images, masks, meta)


def index_scene(path: str | os.PathLike, skip_missing: bool = False) -> capmod.CaptureIndex:
    """The :class:`~mitremesh.io.capture.CaptureIndex` of a scene ``.xml`` (read once).

    ``meta["scene_mesh"]`` holds the scene's first mesh (or None), so that a caller that
    wants the mesh too need not load the XML again.
    """
    path = Path(path)
    sc = load_scene(path)
    folder = path.parent / "images"
    if not folder.is_dir():
        raise InputError(f"{path}: no images/ folder next to the scene (see scene_xml docs)")
    _match_files(folder, sc.meta["sensor_ids"], "images", required=not skip_missing)
    paths = [
        p if p is not None else folder / f"{c.name}.png" for p, c in zip(sc.image_paths, sc.cameras)
    ]
    meta = {**sc.meta, "scene_mesh": sc.mesh}
    idx = capmod.CaptureIndex("mitsuba", path.parent, sc.cameras, paths, sc.mask_paths, None, meta)
    return capmod.with_format(capmod.drop_missing(idx, str(path), skip_missing), "mitsuba")
