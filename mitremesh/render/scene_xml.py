"""Mitsuba scene XML both ways: read sensors/mesh/photos of a scene, write one for a capture.

**Reading** (:func:`load_scene`, what ``refine --scene`` and ``load_capture(x.xml)`` use):
its perspective sensors as Cameras, its first mesh as a Mesh.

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
The held-out views are the sensor indices of a top-level ``<default
name="mitremesh_test_views" value="0,8,16"/>`` (Mitsuba ignores an unused default), else
every 8th sensor. ``<default name="mitremesh_color_space" value="linear"/>`` declares what
the photos hold (``meta["color_space"]``, see :mod:`mitremesh.io.capture`; default srgb).

**Mesh colours.** Mitsuba's PLY loader keeps uchar ``red/green/blue`` as 0..255 values, so
a ``mesh_attribute`` texture reading them needs ``<float name="scale" value="1/255"/>``
(written as a decimal); float colour columns load in [0, 1] and need no scale. The mesh's
colours are read as Mitsuba renders them: ``vertex_color`` times the scale of the BSDF's
``mesh_attribute`` reflectance; without such a scale, values above 1 are divided by 255.

**Writing** (:func:`export_capture_scene`, ``mitremesh export-scene``): one sensor per view
(id = the view's name, made XML-safe and unique), its photo as ``images/<id>.png`` (mask in ``masks/<id>.png``; was alpha
= mask), the mesh PLY with a ``diffuse`` BSDF whose reflectance is the ``vertex_color``
``mesh_attribute`` (scaled by 1/255 for uchar colours), and the ``vcolor_projective``
integrator: ``refine --scene`` on the file sees the capture's cameras, photos, masks,
split and mesh exactly.
"""

from __future__ import annotations

import logging
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from .. import backend
from ..atomic import write_text_atomic
from ..errors import FormatError, InputError
from ..io import capture as capmod
from ..io.camera import Camera
from ..io.cameras import check_rigid
from ..io.images import IMAGE_SUFFIXES, write_image, write_mask
from ..io.meshes import save_mesh
from ..mesh import Mesh, validate
from .sensors import sensor_to_world

log = logging.getLogger(__name__)

_MI_TO_CV = np.diag([-1.0, -1.0, 1.0, 1.0])  # its own inverse (see render/sensors.py)
TEST_VIEWS = "mitremesh_test_views"
COLOR_SPACE = "mitremesh_color_space"
UCHAR_SCALE = 1.0 / 255.0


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


def color_scale(shape) -> float | None:
    """The ``scale`` of the shape BSDF's ``mesh_attribute`` reflectance, if it has one."""
    import mitsuba as mi

    bsdf = shape.bsdf()
    if bsdf is None:
        return None
    p = mi.traverse(bsdf)
    for key in ("reflectance.scale", "base_color.scale"):
        if key in p.keys():
            return _scalar(p[key])
    return None


def mesh_from_shape(shape, source: str, report: list[str]) -> Mesh:
    """A loaded Mitsuba mesh shape -> Mesh (``vertex_color`` -> ``color`` in [0, 1]).

    The colour is what Mitsuba renders: ``vertex_color`` times the reflectance texture's
    ``scale`` (see the module doc); 0..255 data without a scale is divided by 255.
    """
    import mitsuba as mi

    p = mi.traverse(shape)
    pos = np.asarray(p["vertex_positions"], dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(p["faces"], dtype=np.int64).reshape(-1, 3)
    attrs = {}
    if "vertex_color" in p.keys():
        col = np.asarray(p["vertex_color"], dtype=np.float64)
        k = col.size // max(len(pos), 1)
        col = col.reshape(len(pos), k)[:, :3]
        scale = color_scale(shape)
        if scale is not None and scale != 1.0:
            report.append(f"vertex_color times the texture scale {scale:.6g}")
            col = col * scale
        elif col.size and col.max() > 1.0 + 1e-6:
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


def scene_default(path: Path, name: str) -> str | None:
    """The ``value`` of the first top-level ``<default name=...>`` of a scene file, or None.

    Comments are dropped before parsing: Mitsuba's parser accepts ``--`` inside them (our
    own header comments quote command lines), the strict ``ElementTree`` does not.
    """
    try:
        text = re.sub(r"<!--.*?-->", "", Path(path).read_text(), flags=re.S)
        root = ET.fromstring(text)
    except (ET.ParseError, OSError, UnicodeDecodeError):
        return None  # Mitsuba has already accepted the file; includes etc. stay its job
    el = next((el for el in root.findall("default") if el.get("name") == name), None)
    return None if el is None else el.get("value") or ""


def test_views(path: Path, count: int) -> list[int] | None:
    """The held-out sensor indices of ``<default name="mitremesh_test_views">``, or None."""
    value = scene_default(path, TEST_VIEWS)
    if value is None:
        return None
    try:
        ids = sorted({int(t) for t in value.replace(",", " ").split()})
    except ValueError:
        ids = [-1]
    if any(not 0 <= i < count for i in ids):
        raise InputError(
            f"{path}: default {TEST_VIEWS!r} must list sensor indices in [0, {count}), "
            f"got {value!r}"
        )
    return ids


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
    space = scene_default(path, COLOR_SPACE)
    if space is not None:
        meta["color_space"] = space  # checked by io.capture.color_space
    test = test_views(path, len(sc.cameras))
    idx = capmod.CaptureIndex("mitsuba", path.parent, sc.cameras, paths, sc.mask_paths, test, meta)
    return capmod.with_format(capmod.drop_missing(idx, str(path), skip_missing), "mitsuba")


# -- writing ----------------------------------------------------------------------------
def matrix_text(m: np.ndarray) -> str:
    """A 4x4 matrix as the ``value`` of a scene-XML ``<matrix>`` (row-major)."""
    return " ".join(f"{float(x):.9g}" for x in np.asarray(m, dtype=np.float64).ravel())


def sensor_xml(cam: Camera, ident: str, spp: int | str = "$spp", film_extra: str = "") -> str:
    """A ``perspective`` sensor element equal to ``cam`` (as :func:`sensor_dict` builds it).

    Args:
        cam: the camera.
        ident: the sensor id.
        spp: sample count (an int, or a ``$name`` parameter of the scene).
        film_extra: more lines inside the ``hdrfilm`` element.
    """
    fov = float(np.degrees(2.0 * np.arctan(0.5 * cam.width / cam.fx)))
    ppx = (0.5 * cam.width - cam.cx) / cam.width
    ppy = (0.5 * cam.height - cam.cy) / cam.height
    return f"""    <sensor type="perspective" id={quoteattr(ident)}>
        <float name="fov" value="{fov:.9g}"/>
        <string name="fov_axis" value="x"/>
        <float name="principal_point_offset_x" value="{ppx:.9g}"/>
        <float name="principal_point_offset_y" value="{ppy:.9g}"/>
        <float name="near_clip" value="{cam.near:.9g}"/>
        <float name="far_clip" value="{cam.far:.9g}"/>
        <transform name="to_world">
            <matrix value="{matrix_text(sensor_to_world(cam))}"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="{spp}"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="{cam.width}"/>
            <integer name="height" value="{cam.height}"/>
            <string name="pixel_format" value="rgb"/>
            <boolean name="sample_border" value="true"/>
            <rfilter type="box"/>
{film_extra}        </film>
    </sensor>
"""


def ply_shape_xml(mesh_file: str, bsdf: str, body: str) -> str:
    """The scene's ``ply`` shape element (id ``object``) with a ``bsdf`` of that type.

    Args:
        mesh_file: PLY path relative to the XML.
        bsdf: the BSDF plugin name.
        body: the BSDF's inner lines (indented, each ending in a newline).
    """
    return f"""    <shape type="ply" id="object">
        <string name="filename" value={quoteattr(mesh_file)}/>
        <bsdf type="{bsdf}">
{body}        </bsdf>
    </shape>
"""


def sensor_ids(names: Sequence[str]) -> list[str]:
    """XML-safe, unique sensor ids from view names (the image file stems they match)."""
    ids: list[str] = []
    for i, name in enumerate(names):
        base = re.sub(r"[^A-Za-z0-9_.-]", "_", Path(name).stem if name else "") or f"view_{i:03d}"
        if not base[0].isalpha():
            base = f"view_{base}"
        ident, k = base, 1
        while ident in ids:
            ident, k = f"{base}_{k}", k + 1
        ids.append(ident)
    return ids


def vcolor_scene_xml(
    cameras: Sequence[Camera],
    ids: Sequence[str],
    mesh_file: str,
    scale: float,
    test_ids: Sequence[int] = (),
    background: Sequence[float] = (0.0, 0.0, 0.0),
    spp: int = 4,
    name: str = "scene.xml",
    color_space: str = "srgb",
) -> str:
    """XML text of a vertex-coloured mesh seen by ``cameras`` (``vcolor_projective``).

    Args:
        cameras, ids: one sensor per camera with that id.
        mesh_file: PLY path relative to the XML.
        scale: ``scale`` of the ``vertex_color`` texture (1/255 for uchar colours).
        test_ids: held-out sensor indices (the ``mitremesh_test_views`` default).
        background: the integrator's background colour.
        spp: default of the ``$spp`` parameter.
        name: the file name quoted in the header comment.
        color_space: what the photos hold (the ``mitremesh_color_space`` default).
    """
    sensors = "".join(sensor_xml(c, i) for c, i in zip(cameras, ids))
    bg = ", ".join(f"{float(b):.9g}" for b in background)
    tests = ",".join(str(int(i)) for i in test_ids)
    defaults = {"spp": int(spp), TEST_VIEWS: tests, COLOR_SPACE: color_space}
    head = "".join(f'    <default name="{k}" value="{v}"/>\n' for k, v in defaults.items())
    texture = f"""            <texture type="mesh_attribute" name="reflectance">
                <string name="name" value="vertex_color"/>
                <float name="scale" value="{scale:.17g}"/>
            </texture>
"""
    return f"""<?xml version="1.0" encoding="utf-8"?>
<!-- Written by mitremesh export-scene: a vertex-coloured mesh and its calibrated photos.
     Photos: images/<sensor id>.png, masks: masks/<sensor id>.png. Refine with:
         mitremesh refine --scene {name} --out OUT
     Render in Python after mitremesh.backend.ensure() (registers vcolor_projective):
         mi.render(mi.load_file("{name}"), sensor=0) -->
<scene version="3.0.0">
{head}
    <integrator type="vcolor_projective">
        <rgb name="background" value="{bg}"/>
    </integrator>

{sensors}
{ply_shape_xml(mesh_file, "diffuse", texture)}</scene>
"""


def _photo_bits(image: np.ndarray) -> tuple[str, int]:
    """(suffix, bits) that store ``image`` without loss: 8-bit PNG, 16-bit PNG or EXR."""
    if image.size and (image.min() < 0 or image.max() > 1):
        return ".exr", 32
    if np.allclose(image * 255.0, np.round(image * 255.0), atol=1e-3):
        return ".png", 8
    return ".png", 16


def write_photos(folder: Path, views: Sequence, ids: Sequence[str]) -> list[Path]:
    """``folder/<id>.png|.exr`` per view: its image as loaded (RGB; an RGBA photo over
    black, as loaded), and its mask as ``<folder>/../masks/<id>.png``. Masks are not put
    into alpha: alpha is read as straight coverage, which would erase the background."""
    written = []
    for view, ident in zip(views, ids):
        if view.mask is not None:
            write_mask(folder.parent / "masks" / f"{ident}.png", view.mask)
        suffix, bits = _photo_bits(view.image)
        path = folder / f"{ident}{suffix}"
        write_image(path, view.image, bits=bits if suffix == ".png" else 8)
        written.append(path)
    return written


def export_capture_scene(
    capture,
    mesh: Mesh,
    xml_path: str | os.PathLike,
    float_colors: bool = False,
    background: Sequence[float] = (0.0, 0.0, 0.0),
    spp: int = 4,
) -> Path:
    """Write ``xml_path``, ``<its folder>/images/`` and the mesh PLY for a capture.

    Args:
        capture: the loaded capture (cameras, photos, masks, split and colour space are
            written).
        mesh: the mesh; ``color`` (V, 3) in [0, 1] becomes ``vertex_color`` (grey if none).
        xml_path: the scene file; the mesh goes next to it as ``<stem>_mesh.ply``.
        float_colors: float colour columns (scale 1) instead of uchar (scale 1/255).
        background, spp: integrator background and default sample count.

    Returns:
        ``xml_path``.

    A failure part-way (a full disk, an interrupt) removes the photos, masks and mesh file
    this call wrote, so that a scene is either written whole or not at all.
    """
    xml_path = Path(xml_path)
    folder = xml_path.parent
    images = folder / "images"
    photo_dirs = [images]  # the folders write_photos fills, which must be empty
    if any(v.mask is not None for v in capture.views):
        photo_dirs.append(folder / "masks")
    for d in photo_dirs:
        if d.is_dir() and any(d.iterdir()):
            raise InputError(f"{d}: already holds files; export into an empty folder")
    made = [d for d in photo_dirs if not d.exists()]
    mesh_file = f"{xml_path.stem}_mesh.ply"
    new_mesh = None if (folder / mesh_file).exists() else folder / mesh_file
    try:
        ids = sensor_ids([v.name for v in capture.views])
        write_photos(images, capture.views, ids)
        colors = mesh.attrs.get("color")
        if colors is None:
            colors = np.full((mesh.V, 3), 0.5)
        save_mesh(folder / mesh_file, Mesh(mesh.positions, mesh.faces, {"color": colors}),
                  float_colors=float_colors)  # fmt: skip
        xml = vcolor_scene_xml(
            capture.cameras,
            ids,
            mesh_file,
            1.0 if float_colors else UCHAR_SCALE,
            capture.test_ids,
            background,
            spp,
            xml_path.name,
            capture.meta.get("color_space", "srgb"),
        )
        write_text_atomic(xml_path, xml)
    except BaseException:
        _remove_written(photo_dirs, made, new_mesh)
        raise
    return xml_path


def _remove_written(photo_dirs: list[Path], made: list[Path], new_file: Path | None) -> None:
    """Undo a failed export: the photo folders it ``made`` go, the others (empty before
    it) are emptied again, and ``new_file`` (the mesh it wrote, if new) is removed."""
    import shutil

    for d in photo_dirs:
        if d in made:
            shutil.rmtree(d, ignore_errors=True)
        elif d.is_dir():
            for p in d.iterdir():
                p.unlink(missing_ok=True)
    if new_file is not None:
        new_file.unlink(missing_ok=True)
