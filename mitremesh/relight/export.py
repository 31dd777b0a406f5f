"""Self-contained Mitsuba scene export: ``scene.xml`` + ``mesh.ply`` + ``envmap.exr``.

The scene renders with plain ``mitsuba scene.xml`` (sensor 0; ``-s i`` picks another) and
with ``mi.load_file``. File names in the XML are relative, so the folder can be moved.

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
from collections.abc import Sequence
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from ..atomic import write_text_atomic
from ..io.camera import Camera
from ..io.ply import write_ply
from ..mesh import Mesh
from ..render.scene_xml import matrix_text, sensor_xml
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


def scene_xml(
    cameras: Sequence[Camera],
    envmap: Envmap,
    spp: int = 64,
    max_depth: int = 4,
    hide_emitters: bool = True,
    mesh_file: str = MESH_FILE,
    envmap_file: str = ENVMAP_FILE,
) -> str:
    """The XML text of the scene (``$spp``, ``$max_depth`` and ``$hide_emitters`` are
    defaults that ``mitsuba -D`` or ``mi.load_file(..., spp=...)`` can override)."""
    textures = "".join(
        f'            <texture type="mesh_attribute" name="{name}">\n'
        f'                <string name="name" value="{attr}"/>\n'
        "            </texture>\n"
        for name, (attr, _) in MI_ATTRS.items()
    )
    sensors = "".join(sensor_xml(cam, cam.name or f"view_{i:03d}") for i, cam in enumerate(cameras))
    hide = "true" if hide_emitters else "false"
    return f"""<?xml version="1.0" encoding="utf-8"?>
<!-- Written by mitremesh: per-vertex principled materials under an environment map.
     Render with: mitsuba {SCENE_FILE}   (sensor 0; -s <index> for another view) -->
<scene version="3.0.0">
    <default name="spp" value="{int(spp)}"/>
    <default name="max_depth" value="{int(max_depth)}"/>
    <default name="hide_emitters" value="{hide}"/>

    <integrator type="path">
        <integer name="max_depth" value="$max_depth"/>
        <boolean name="hide_emitters" value="$hide_emitters"/>
    </integrator>

{sensors}
    <shape type="ply" id="object">
        <string name="filename" value={quoteattr(mesh_file)}/>
        <bsdf type="principled">
{textures}        </bsdf>
    </shape>

    <emitter type="envmap" id="light">
        <string name="filename" value={quoteattr(envmap_file)}/>
        <float name="scale" value="{float(envmap.scale):.9g}"/>
        <transform name="to_world">
            <matrix value="{matrix_text(envmap.to_world)}"/>
        </transform>
    </emitter>
</scene>
"""


def export_scene(
    out_dir: str | os.PathLike,
    mesh: Mesh,
    envmap: Envmap,
    cameras: Sequence[Camera],
    spp: int = 64,
    max_depth: int = 4,
    hide_emitters: bool = True,
) -> Path:
    """Write ``scene.xml``, ``mesh.ply`` and ``envmap.exr`` into ``out_dir``.

    Args:
        mesh: geometry with ``base_color``/``roughness``/``metallic`` attributes.
        envmap: the light (its image is written next to the XML).
        cameras: at least one camera; each becomes a sensor in declaration order.

    Returns:
        path of the scene XML.
    """
    if len(cameras) == 0:
        raise ValueError("export_scene: at least one camera is needed for the sensors")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_mitsuba_ply(out / MESH_FILE, mesh)
    envmap.write(out / ENVMAP_FILE)
    xml = scene_xml(cameras, envmap, spp, max_depth, hide_emitters)
    write_text_atomic(out / SCENE_FILE, xml)
    return out / SCENE_FILE
