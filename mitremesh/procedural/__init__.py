"""Procedural ground-truth objects and their coarse initial meshes (layer 3.5, numpy only).

Each object is a signed distance field with a colour field (see :mod:`.shapes`). Its
ground-truth mesh is marching cubes of the SDF on a fine grid sized for a face budget; its
initial mesh imitates a Gaussian-splatting TSDF extraction (see :mod:`.meshing`) with a
mean Chamfer distance to the ground truth of about 1% (always within 0.5–2%) of the GT
bounding-box diagonal. Rendering the views is :mod:`mitremesh.scenegen`'s job.

Example:
    >>> obj = build_object("band", gt_faces=20_000, seed=0)
    >>> obj.gt.F, obj.init.F, round(obj.init_info["cd_fraction"], 3)  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..mesh import Mesh
from . import shapes
from .meshing import coarse_mesh, eval_chunked, project_to_surface, sdf_mesh_with_faces

__all__ = ["OBJECTS", "ObjectSpec", "ProceduralObject", "build_object", "get_object"]

#: Accepted Chamfer range of an initial mesh, as fractions of the GT diagonal.
CD_RANGE = (0.005, 0.02)


@dataclass(frozen=True)
class ObjectSpec:
    """A procedural object.

    Attributes:
        name: scene name (``mitremesh make-scene NAME``).
        description: one line for ``make-scene --list``.
        sdf: (N, 3) -> (N,) signed distance, negative inside.
        color: (N, 3) -> (N, 3) linear RGB in [0, 1].
        lo, hi: (3,) box containing the object.
        materials: (N, 3) -> {"base_color": (N, 3), "roughness": (N, 1), "metallic":
            (N, 1)} for a lit scene, else None.
        gt_faces: default face budget of the ground-truth mesh.
        init_smooth: Taubin iterations of the initial mesh.
        init_color_blur: colour diffusion steps of the initial mesh.
    """

    name: str
    description: str
    sdf: Callable[[np.ndarray], np.ndarray]
    color: Callable[[np.ndarray], np.ndarray]
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    materials: Callable[[np.ndarray], dict[str, np.ndarray]] | None = None
    gt_faces: int = 40_000
    init_smooth: int = 10
    init_color_blur: int = 8


@dataclass
class ProceduralObject:
    """A built object: GT mesh (``color``, plus materials when lit), initial mesh, metadata.

    Attributes:
        spec: the object's definition.
        gt: ground-truth mesh; attrs ``color`` (V, 3) and, for lit objects, ``base_color``
            (V, 3), ``roughness`` (V, 1), ``metallic`` (V, 1).
        init: coarse initial mesh with attr ``color`` (V, 3).
        init_info: ``chamfer`` (dict of :func:`mitremesh.metrics.chamfer`), ``cd_fraction``
            (mean Chamfer / GT diagonal), ``error_amplitude``, ``cell``.
        seed: the seed of the initial mesh's error field.
    """

    spec: ObjectSpec
    gt: Mesh
    init: Mesh
    init_info: dict = field(default_factory=dict)
    seed: int = 0


OBJECTS: dict[str, ObjectSpec] = {
    spec.name: spec
    for spec in [
        ObjectSpec(
            "band",
            "smooth ellipsoid with a painted band: sharp colour boundaries (the TELC case)",
            shapes.sdf_band,
            shapes.color_band,
            tuple(-shapes.BAND_RADII),
            tuple(shapes.BAND_RADII),
        ),
        ObjectSpec(
            "bumpy",
            "sphere with fine bumps and grooves: geometric detail, smooth colour pattern",
            shapes.sdf_bumpy,
            shapes.color_bumpy,
            (-0.95, -0.95, -0.95),
            (0.95, 0.95, 0.95),
            gt_faces=60_000,
        ),
        ObjectSpec(
            "cup",
            "mug with a handle: concavity, self-occlusion, a handle loop; dotted texture",
            shapes.sdf_cup,
            shapes.color_cup,
            (-0.84, -0.7, -0.64),
            (0.87, 0.7, 0.64),
        ),
        ObjectSpec(
            "lit",
            "the band object under an environment map, with GT albedo/roughness/metallic",
            shapes.sdf_band,
            shapes.color_band,
            tuple(-shapes.BAND_RADII),
            tuple(shapes.BAND_RADII),
            materials=shapes.materials_band,
        ),
    ]
}


def get_object(name: str) -> ObjectSpec:
    """The spec of object ``name``; InputError listing the known names otherwise."""
    try:
        return OBJECTS[name]
    except KeyError:
        raise InputError(f"unknown scene {name!r}; known: {', '.join(OBJECTS)}") from None


def build_object(name: str, gt_faces: int | None = None, seed: int = 0) -> ProceduralObject:
    """Build the GT mesh and the coarse initial mesh of object ``name`` (deterministic).

    Args:
        name: one of :data:`OBJECTS`.
        gt_faces: face budget of the GT mesh (default: the object's, 20k-60k).
        seed: seeds the initial mesh's error field.
    """
    spec = get_object(name)
    lo, hi = np.array(spec.lo), np.array(spec.hi)
    pos, faces = sdf_mesh_with_faces(spec.sdf, lo, hi, gt_faces or spec.gt_faces)
    pos = project_to_surface(spec.sdf, pos, steps=2)  # MC interpolates the SDF linearly
    attrs = {"color": eval_chunked(spec.color, pos)}
    if spec.materials is not None:
        attrs.update(spec.materials(pos))
    gt = Mesh(pos, faces, attrs)
    init, info = coarse_mesh(
        spec.sdf,
        spec.color,
        lo,
        hi,
        gt,
        seed=seed,
        smooth_iterations=spec.init_smooth,
        color_blur=spec.init_color_blur,
        accept=CD_RANGE,
    )
    return ProceduralObject(spec, gt, init, info, seed)
