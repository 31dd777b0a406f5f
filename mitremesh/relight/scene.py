"""Mitsuba scenes of a mesh with per-vertex PBR materials lit by an environment map.

The mesh carries three Mitsuba mesh attributes, read by a ``principled`` BSDF through
``mesh_attribute`` textures: ``vertex_base_color`` (3 channels), ``vertex_roughness`` and
``vertex_metallic`` (1 channel each). These are also the names Mitsuba's PLY loader gives
the columns ``base_color_0..2``, ``roughness_0`` and ``metallic_0`` (see
:mod:`mitremesh.relight.export`), so an exported scene renders like this one.

Env-map orientation: R3DG looks up its lat-long maps in a z-up world; that matches a
Mitsuba ``envmap`` whose ``to_world`` has rows [[0,0,1],[1,0,0],[0,1,0]] (DESIGN §10).
A rotation option turns the map about the world up axis of the chosen convention.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import backend
from ..backend import keys
from ..errors import FormatError
from ..io.camera import Camera
from ..mesh import Mesh
from ..procedural.sky import sky_envmap
from ..render.raycast import MeshRaycaster
from ..render.sensors import sensor_dict

log = logging.getLogger(__name__)

MI_ATTRS = {
    "base_color": ("vertex_base_color", 3),
    "roughness": ("vertex_roughness", 1),
    "metallic": ("vertex_metallic", 1),
}
DEFAULT_MATERIAL = {"base_color": 0.5, "roughness": 0.5, "metallic": 0.0}
SHAPE_ID = "object"
EMITTER_ID = "light"

#: to_world of the env map per convention (rows); "r3dg" = R3DG's z-up lat-long lookup.
CONVENTIONS = {
    "r3dg": np.array([[0, 0, 1, 0], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=float),
    "mitsuba": np.eye(4),
}


def envmap_to_world(
    convention: str = "r3dg", rotation_deg: float = 0.0, base: np.ndarray | None = None
) -> np.ndarray:
    """(4, 4) ``to_world`` of the env map, turned by ``rotation_deg`` about the world up.

    The world up axis is where the orientation sends the map's own up axis (+y of
    Mitsuba's lat-long parameterization): +z for "r3dg", +y for "mitsuba". Positive angles
    turn the map counter-clockwise seen from above. ``base`` (4, 4), e.g. a scene's stored
    ``envmap_to_world``, replaces the convention's matrix.
    """
    if base is None:
        if convention not in CONVENTIONS:
            raise ValueError(
                f"unknown env-map convention {convention!r}; use {sorted(CONVENTIONS)}"
            )
        base = CONVENTIONS[convention]
    base = np.asarray(base, dtype=np.float64)
    if base.shape != (4, 4) or not np.isfinite(base).all():
        raise ValueError(f"env-map to_world must be a finite 4x4 matrix, got {base.shape}")
    up = base[:3, 1]
    a = np.radians(rotation_deg)
    k = np.array([[0, -up[2], up[1]], [up[2], 0, -up[0]], [-up[1], up[0], 0]])
    rot = np.eye(4)
    rot[:3, :3] = np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * (k @ k)  # Rodrigues
    return rot @ base


def check_envmap_file(path: Path) -> None:
    """Decode ``path`` as Mitsuba's ``envmap`` will (cheap, before any expensive work).

    Raises:
        FormatError: the file is no readable image, is empty, or holds non-finite values.
    """
    mi = backend.ensure()
    try:
        bitmap = mi.Bitmap(str(path))
    except RuntimeError as e:
        cause = " ".join(str(e).split()).replace(f'"{path}": ', "").replace(f"{path}", "")
        raise FormatError(
            f"{path}: not a readable environment map ({cause[:160]}); expected an EXR/HDR "
            "(or PNG/JPG) lat-long image"
        ) from None
    data = np.asarray(bitmap)
    if data.size == 0 or min(data.shape[:2]) < 2:
        raise FormatError(f"{path}: environment map of size {data.shape[:2]}; expected >= 2x2")
    if not np.isfinite(data).all():
        raise FormatError(f"{path}: environment map holds non-finite values (inf/NaN)")


@dataclass
class Envmap:
    """An environment light: a lat-long image file or array, orientation and scale.

    Attributes:
        path: EXR/HDR file, or None when ``data`` is given.
        data: (H, W, 3) float32 lat-long radiance, or None.
        to_world: (4, 4) orientation (see :func:`envmap_to_world`).
        scale: radiance multiplier.
        name: label used in file names and reports.
    """

    path: Path | None = None
    data: np.ndarray | None = None
    to_world: np.ndarray = field(default_factory=lambda: envmap_to_world("r3dg"))
    scale: float = 1.0
    name: str = "envmap"

    @classmethod
    def load(
        cls,
        source: str | os.PathLike,
        convention: str = "r3dg",
        rotation_deg: float = 0.0,
        scale: float = 1.0,
        base: np.ndarray | None = None,
    ) -> Envmap:
        """From a file path, or the word ``"sky"`` for :func:`sky_envmap`.

        Orientation: see :func:`envmap_to_world` (``base`` overrides ``convention``).
        """
        to_world = envmap_to_world(convention, rotation_deg, base)
        if str(source) == "sky":
            return cls(None, sky_envmap(), to_world, scale, "sky")
        path = Path(source)
        if not path.is_file():
            raise FileNotFoundError(2, "environment map not found", str(path))
        check_envmap_file(path)
        return cls(path, None, to_world, scale, path.stem)

    def emitter_dict(self) -> dict:
        mi = backend.ensure()
        d = {
            "type": "envmap",
            "scale": float(self.scale),
            "to_world": mi.ScalarTransform4f(np.asarray(self.to_world).tolist()),
        }
        if self.path is not None:
            d["filename"] = str(self.path)
        else:
            d["bitmap"] = mi.Bitmap(np.ascontiguousarray(self.data, dtype=np.float32))
        return d

    def write(self, path: str | os.PathLike) -> None:
        """Write the radiance image as EXR (copying the file when there is one)."""
        mi = backend.ensure()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
        bitmap = mi.Bitmap(str(self.path)) if self.path is not None else mi.Bitmap(self.data)
        bitmap.write(str(tmp))
        os.replace(tmp, path)


def material_bsdf_dict() -> dict:
    """``principled`` BSDF reading the three material mesh attributes."""
    d = {"type": "principled"}
    for name, (attr, _) in MI_ATTRS.items():
        d[name] = {"type": "mesh_attribute", "name": attr}
    return d


def material_arrays(mesh: Mesh) -> dict[str, np.ndarray]:
    """name -> (V, k) material arrays of ``mesh`` (defaults for missing attributes)."""
    out = {}
    for name, (_, k) in MI_ATTRS.items():
        v = mesh.attrs.get(name)
        if v is None:
            v = np.full((mesh.V, k), DEFAULT_MATERIAL[name])
        if v.shape != (mesh.V, k):
            raise ValueError(
                f"mesh attribute {name!r} must have shape ({mesh.V}, {k}), got {v.shape}"
            )
        out[name] = v
    return out


def build_mi_mesh(mesh: Mesh):
    """A ``mi.Mesh`` with positions, faces and the material attributes.

    Smooth vertex normals are Mitsuba's own (computed by ``params.update()``), the same
    that its PLY loader computes for an exported mesh and that ``scenegen`` renders with.
    """
    mi = backend.ensure()
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(material_bsdf_dict())
    m = mi.Mesh(SHAPE_ID, mesh.V, mesh.F, has_vertex_normals=True, props=props)
    params = mi.traverse(m)
    params[keys.VERTEX_POSITIONS] = mi.Float(mesh.positions.astype(np.float32).ravel())
    params[keys.FACES] = mi.UInt32(mesh.faces.astype(np.uint32).ravel())
    params.update()
    for name, values in material_arrays(mesh).items():
        attr, k = MI_ATTRS[name]
        m.add_attribute(attr, k, mi.Float(values.astype(np.float32).ravel()))
    return m


class MaterialScene:
    """A mesh with per-vertex materials under an environment map, rendered per camera.

    Args:
        mesh: geometry and (optional) ``base_color``/``roughness``/``metallic`` attributes.
        envmap: the light.
        max_depth: path length of the ``path``/``prb`` integrators.
        variant: Mitsuba variant (None = default).
    """

    def __init__(self, mesh: Mesh, envmap: Envmap, max_depth: int = 4, variant: str | None = None):
        self.mi = backend.ensure(variant)
        backend.track(self)
        self.mesh = mesh
        self.max_depth = int(max_depth)
        self._mi_mesh = build_mi_mesh(mesh)
        self._sensors: dict[tuple, object] = {}
        self.set_envmap(envmap)

    def set_envmap(self, envmap: Envmap) -> None:
        self.envmap = envmap
        self.scene = self.mi.load_dict(
            {"type": "scene", SHAPE_ID: self._mi_mesh, EMITTER_ID: envmap.emitter_dict()}
        )
        self.params = self.mi.traverse(self.scene)

    def key(self, name: str) -> str:
        return keys.attribute_key(SHAPE_ID, MI_ATTRS[name][0])

    def set_materials(self, **values: np.ndarray) -> None:
        """Replace material arrays, e.g. ``set_materials(base_color=(V,3) array)``."""
        for name, v in values.items():
            k = MI_ATTRS[name][1]
            v = np.asarray(v, dtype=np.float32).reshape(self.mesh.V, k)
            self.params[self.key(name)] = self.mi.Float(v.ravel())
        self.params.update()

    def integrator(self, kind: str = "path"):
        return self.mi.load_dict({"type": kind, "max_depth": self.max_depth, "hide_emitters": True})

    def sensor(self, cam: Camera, spp: int):
        key = (cam.c2w.tobytes(), cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height,
               cam.near, cam.far, int(spp))  # fmt: skip
        if key not in self._sensors:
            self._sensors[key] = self.mi.load_dict(sensor_dict(cam, spp=spp))
        return self._sensors[key]

    def render(self, cam: Camera, spp: int = 64, seed: int = 0, integrator=None) -> np.ndarray:
        """(H, W, 3) float32 linear radiance (background 0: the env map is hidden)."""
        img = self.mi.render(
            self.scene,
            sensor=self.sensor(cam, spp),
            integrator=integrator or self.integrator("path"),
            seed=seed,
            spp=spp,
        )
        return np.asarray(img, dtype=np.float32)[..., :3]


def attribute_maps(
    mesh: Mesh,
    cam: Camera,
    names: tuple[str, ...] = ("base_color", "roughness"),
    raycaster: MeshRaycaster | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """Ray-cast pixel centres and interpolate per-vertex attributes (no shading).

    Args:
        raycaster: a :class:`~mitremesh.render.raycast.MeshRaycaster` of ``mesh``, to reuse
            one BVH over many cameras (built here when None).

    Returns:
        mask: (H, W) bool, pixels that hit the mesh;
        maps: name -> (H, W, k) barycentric interpolation of ``mesh.attrs[name]``
            (0 where nothing is hit);
        depth: (H, W) camera-space z (0 where nothing is hit).
    """
    rc = raycaster or MeshRaycaster(mesh.positions, mesh.faces)
    prim, uv, depth = rc.pixel_hits(cam)  # (H, W), (H, W, 2), (H, W)
    valid = prim >= 0
    bary = np.stack([1 - uv[..., 0] - uv[..., 1], uv[..., 0], uv[..., 1]], axis=-1)
    corners = mesh.faces[np.maximum(prim, 0)]  # (H, W, 3)
    maps = {}
    for name in names:
        a = mesh.attrs[name]
        v = np.einsum("hwk,hwkc->hwc", bary.astype(np.float64), a[corners])
        maps[name] = np.where(valid[..., None], v, 0.0)
    return valid, maps, depth
