"""Self-contained Mitsuba scene export: ``scene.xml`` + ``mesh.ply`` + the env maps.

The scene renders with plain ``mitsuba scene.xml`` (sensor 0; ``-s i`` picks another) and
with ``mi.load_file``. File names in the XML are relative, so the folder can be moved.
Every env map given is written (``envmap.exr``, the default light, then
``envmap_<name>.exr``); ``mitsuba -D envmap=envmap_<name>.exr scene.xml`` (or
``mi.load_file(path, envmap=...)``) renders under another one, as the XML's header lists.

PLY column names (measured on Mitsuba 3.9.1's PLY loader): a vertex property group
``<name>_<suffix>`` with 3 members becomes the 3-channel mesh attribute
``vertex_<name>``; a group with a single member ``<name>_0`` becomes a 1-channel
attribute. A property without a suffix (plain ``roughness``) is *ignored* with a warning,
and groups of 2 or 4 members are rejected. So the export writes ``base_color_0..2``,
``roughness_0`` and ``metallic_0``, which Mitsuba exposes as ``vertex_base_color``,
``vertex_roughness`` and ``vertex_metallic`` — the names the BSDF reads (this differs from
the project's own PLY convention, where a 1-channel attribute is the plain column name).
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from ..atomic import write_text_atomic
from ..io.camera import Camera
from ..io.ply import write_ply
from ..mesh import Mesh
from ..render.scene_xml import matrix_text, ply_shape_xml, sensor_xml
from .scene import MI_ATTRS, Envmap, material_arrays

MESH_FILE = "mesh.ply"
ENVMAP_FILE = "envmap.exr"
SCENE_FILE = "scene.xml"


def mitsuba_ply_columns(mesh: Mesh) -> dict[str, np.ndarray]:
    """(V,) float32 vertex columns: positions and the material groups named for Mitsuba.

    No normals are written: Mitsuba then computes the smooth normals itself, exactly as
    for the in-memory scenes (:func:`~mitremesh.relight.scene.build_mi_mesh`).
    """
    cols = {c: mesh.positions[:, i].astype(np.float32) for i, c in enumerate("xyz")}
    for name, values in material_arrays(mesh).items():
        for i in range(MI_ATTRS[name][1]):
            cols[f"{name}_{i}"] = values[:, i].astype(np.float32)
    return cols


def write_mitsuba_ply(path: str | os.PathLike, mesh: Mesh) -> None:
    """Binary PLY with positions and material columns named for Mitsuba."""
    faces = {"vertex_indices": mesh.faces.astype(np.int32)}
    write_ply(
        path,
        {"vertex": mitsuba_ply_columns(mesh), "face": faces},
        comments=("mitremesh material mesh: principled base_color/roughness/metallic",),
    )


def envmap_files(envmaps: Sequence[Envmap]) -> list[str]:
    """File names of the env maps: ``envmap.exr`` for the first, ``envmap_<name>.exr`` after."""
    names = [ENVMAP_FILE]
    for env in envmaps[1:]:
        base = re.sub(r"[^A-Za-z0-9_.-]", "_", env.name) or "envmap"
        name, k = f"envmap_{base}.exr", 1
        while name in names:
            name, k = f"envmap_{base}_{k}.exr", k + 1
        names.append(name)
    return names


def _check_orientations(envmaps: Sequence[Envmap]) -> None:
    first = np.asarray(envmaps[0].to_world, dtype=np.float64)
    for env in envmaps[1:]:
        if not np.allclose(np.asarray(env.to_world, dtype=np.float64), first, atol=1e-9):
            raise ValueError(
                f"export_scene: env map {env.name!r} has another orientation than "
                f"{envmaps[0].name!r}; one scene holds env maps of one orientation"
            )


def scene_xml(
    cameras: Sequence[Camera],
    envmaps: Envmap | Sequence[Envmap],
    spp: int = 64,
    max_depth: int = 4,
    hide_emitters: bool = True,
    mesh_file: str = MESH_FILE,
    envmap_files_: Sequence[str] | None = None,
) -> str:
    """The XML text of the scene.

    ``$spp``, ``$max_depth``, ``$hide_emitters``, ``$envmap`` (file) and ``$envmap_scale``
    are defaults that ``mitsuba -D name=value`` or ``mi.load_file(..., name=value)``
    override; the first env map is the default light, the header comment lists the
    command for every other one.
    """
    envmaps = [envmaps] if isinstance(envmaps, Envmap) else list(envmaps)
    _check_orientations(envmaps)
    files = list(envmap_files_ or envmap_files(envmaps))
    textures = "".join(
        f'            <texture type="mesh_attribute" name="{name}">\n'
        f'                <string name="name" value="{attr}"/>\n'
        "            </texture>\n"
        for name, (attr, _) in MI_ATTRS.items()
    )
    sensors = "".join(sensor_xml(cam, cam.name or f"view_{i:03d}") for i, cam in enumerate(cameras))
    hide = "true" if hide_emitters else "false"
    lights = "".join(
        f"\n       {e.name}: mitsuba -D envmap={f} -D envmap_scale={float(e.scale):.9g} "
        f"{SCENE_FILE}"
        for e, f in zip(envmaps, files)
    )
    env = envmaps[0]
    return f"""<?xml version="1.0" encoding="utf-8"?>
<!-- Written by mitremesh: per-vertex principled materials under an environment map.
     Render with: mitsuba {SCENE_FILE}   (sensor 0; -s <index> for another view)
     Env maps ({len(envmaps)}; the first is the default):{lights} -->
<scene version="3.0.0">
    <default name="spp" value="{int(spp)}"/>
    <default name="max_depth" value="{int(max_depth)}"/>
    <default name="hide_emitters" value="{hide}"/>
    <default name="envmap" value={quoteattr(files[0])}/>
    <default name="envmap_scale" value="{float(env.scale):.9g}"/>

    <integrator type="path">
        <integer name="max_depth" value="$max_depth"/>
        <boolean name="hide_emitters" value="$hide_emitters"/>
    </integrator>

{sensors}
{ply_shape_xml(mesh_file, "principled", textures)}
    <emitter type="envmap" id="light">
        <string name="filename" value="$envmap"/>
        <float name="scale" value="$envmap_scale"/>
        <transform name="to_world">
            <matrix value="{matrix_text(env.to_world)}"/>
        </transform>
    </emitter>
</scene>
"""


def export_scene(
    out_dir: str | os.PathLike,
    mesh: Mesh,
    envmaps: Envmap | Sequence[Envmap],
    cameras: Sequence[Camera],
    spp: int = 64,
    max_depth: int = 4,
    hide_emitters: bool = True,
) -> Path:
    """Write ``scene.xml``, ``mesh.ply`` and every env map into ``out_dir``.

    Args:
        mesh: geometry with ``base_color``/``roughness``/``metallic`` attributes.
        envmaps: the light(s), one orientation: ``envmap.exr`` (the scene's default) and
            ``envmap_<name>.exr`` for the others (``mitsuba -D envmap=... scene.xml``).
        cameras: at least one camera; each becomes a sensor in declaration order.

    Returns:
        path of the scene XML.
    """
    envmaps = [envmaps] if isinstance(envmaps, Envmap) else list(envmaps)
    if len(cameras) == 0:
        raise ValueError("export_scene: at least one camera is needed for the sensors")
    if not envmaps:
        raise ValueError("export_scene: at least one env map is needed")
    _check_orientations(envmaps)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_mitsuba_ply(out / MESH_FILE, mesh)
    files = envmap_files(envmaps)
    for env, name in zip(envmaps, files):
        env.write(out / name)
    xml = scene_xml(cameras, envmaps, spp, max_depth, hide_emitters, MESH_FILE, files)
    write_text_atomic(out / SCENE_FILE, xml)
    return out / SCENE_FILE
