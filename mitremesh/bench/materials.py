"""Benchmark fixtures for relighting: reference renders, an analytic lit scene and a
synthetic R3DG cloud made from ground-truth materials (not part of the public API).

:func:`render_views` renders a mesh with materials under an env map for a list of cameras
(the same ``path`` + ``principled`` set-up used for relighting, so ground truth and
prediction differ only in their materials). :func:`analytic_materials` gives smooth but
non-trivial albedo/roughness fields on any shape, and :func:`lit_test_scene` combines both
into a self-made lit scene (used until/unless the generated ``make-scene lit`` exists).
:func:`synthetic_cloud` stands in for an R3DG reconstruction, which cannot run here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..geometry import face_areas, vertex_normals
from ..io.camera import Camera, orbit_cameras
from ..mesh import Mesh
from ..relight.r3dg import (
    BASE_COLOR_BIAS,
    BASE_COLOR_SCALE,
    ROUGHNESS_BIAS,
    ROUGHNESS_SCALE,
    MaterialCloud,
    cloud_from_logits,
    logit,
)
from ..relight.scene import Envmap, MaterialScene, attribute_maps
from ..render.raycast import MeshRaycaster


@dataclass
class PhotoView:
    """A photo with its camera (the fields of ``io.capture.View`` used here).

    Attributes:
        name: identifier.
        camera: the camera.
        image: (H, W, 3) float32 linear radiance.
        mask: (H, W) bool object mask, or None.
    """

    name: str
    camera: Camera
    image: np.ndarray
    mask: np.ndarray | None


def render_views(
    mesh: Mesh,
    cameras: Sequence[Camera],
    envmap: Envmap,
    spp: int = 64,
    max_depth: int = 4,
    seed: int = 0,
    clip: bool = True,
    variant: str | None = None,
) -> list[PhotoView]:
    """Render ``mesh`` (with its material attributes) under ``envmap`` for every camera.

    Returns:
        one :class:`PhotoView` per camera; images clipped to [0, 1] when ``clip``, masks
        from a ray cast of the mesh.
    """
    scene = MaterialScene(mesh, envmap, max_depth, variant)
    rc = MeshRaycaster(mesh.positions, mesh.faces)
    out = []
    for i, cam in enumerate(cameras):
        img = scene.render(cam, spp=spp, seed=seed + 7919 * i)
        if clip:
            img = np.clip(img, 0.0, 1.0)
        mask, _, _ = attribute_maps(mesh, cam, (), rc)
        out.append(PhotoView(cam.name or f"view_{i:03d}", cam, img, mask))
    return out


def analytic_materials(positions: np.ndarray) -> dict[str, np.ndarray]:
    """Smooth per-vertex GT fields on a shape centred near the origin.

    Returns:
        base_color (V, 3) in [0.1, 0.8], roughness (V, 1) in [0.2, 0.8], metallic (V, 1)
        zeros.
    """
    p = np.asarray(positions, dtype=np.float64)
    p = (p - p.mean(0)) / max(np.abs(p - p.mean(0)).max(), 1e-12)
    base = np.stack(
        [
            0.45 + 0.3 * np.sin(2.5 * p[:, 0] + 0.5),
            0.45 + 0.3 * np.sin(2.0 * p[:, 1] + 1.5 * p[:, 2]),
            0.45 + 0.3 * np.cos(3.0 * p[:, 2] - p[:, 0]),
        ],
        axis=1,
    )
    rough = 0.5 + 0.3 * np.tanh(3.0 * p[:, 1:2])
    return {
        "base_color": np.clip(base, 0.1, 0.8),
        "roughness": np.clip(rough, 0.2, 0.8),
        "metallic": np.zeros((len(p), 1)),
    }


def bumpy_sphere(subdivisions: int = 4, bumps: float = 0.08) -> Mesh:
    """An icosphere of radius ~1 with low-frequency radial bumps (no materials)."""
    import trimesh

    t = trimesh.creation.icosphere(subdivisions=subdivisions)
    p = np.asarray(t.vertices, dtype=np.float64)
    r = 1.0 + bumps * np.sin(3 * p[:, 0]) * np.sin(3 * p[:, 1] + 1.0) * np.cos(2 * p[:, 2])
    return Mesh(p * r[:, None], np.asarray(t.faces, dtype=np.int64))


def lit_test_scene(
    subdivisions: int = 3,
    views: int = 12,
    resolution: int = 64,
    envmap: Envmap | None = None,
    spp: int = 64,
    max_depth: int = 4,
) -> tuple[Mesh, list[PhotoView]]:
    """A bumpy sphere with :func:`analytic_materials` and photos under ``envmap``.

    Cameras orbit the object (world up +z, matching the R3DG env-map convention).

    Returns:
        (GT mesh with base_color/roughness/metallic, photos).
    """
    mesh = bumpy_sphere(subdivisions)
    for k, v in analytic_materials(mesh.positions).items():
        mesh.set_attr(k, v)
    envmap = envmap or Envmap.load("sky")
    cams = z_up_orbit(views, resolution)
    return mesh, render_views(mesh, cams, envmap, spp=spp, max_depth=max_depth)


def z_up_orbit(count: int, resolution: int, radius: float = 3.5, seed: int = 0) -> list[Camera]:
    """``orbit_cameras`` turned so that the world up axis is +z."""
    swap = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]])  # y-up -> z-up
    cams = orbit_cameras(count, radius, resolution, resolution, fov_deg=40.0, seed=seed)
    return [c.with_c2w(swap @ c.c2w) for c in cams]


def synthetic_cloud(
    mesh: Mesh,
    count: int | None = None,
    color_noise: float = 0.25,
    roughness_noise: float = 0.3,
    jitter: float = 0.002,
    normal_noise: float = 0.1,
    seed: int = 0,
) -> MaterialCloud:
    """A synthetic R3DG-like cloud sampled from a mesh with ground-truth materials.

    Points are sampled area-uniformly on the surface (so they do not coincide with the
    vertices and transfer must use k-NN), materials are interpolated barycentrically and
    perturbed in R3DG's logit space (Gaussian noise of std ``color_noise`` /
    ``roughness_noise``), positions are jittered by Gaussian noise of std
    ``jitter`` × bounding-box diagonal, and normals by ``normal_noise`` (radians, approx.).

    Args:
        mesh: needs attributes ``base_color`` (V, 3) and ``roughness`` (V, 1);
            ``metallic`` is optional.
        count: number of points (default: the vertex count).
    """
    for name in ("base_color", "roughness"):
        if name not in mesh.attrs:
            raise ValueError(f"synthetic_cloud: mesh has no {name!r} attribute")
    rng = np.random.default_rng(seed)
    count = int(count or mesh.V)
    area = face_areas(mesh.positions, mesh.faces)
    fi = rng.choice(mesh.F, size=count, p=area / area.sum())
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    bary = np.stack([1 - u - v, u, v], axis=1)  # (N, 3)
    corners = mesh.faces[fi]  # (N, 3)

    def interp(values: np.ndarray) -> np.ndarray:
        return np.einsum("nk,nkc->nc", bary, values[corners])

    diag = float(np.linalg.norm(mesh.positions.max(0) - mesh.positions.min(0)))
    pos = interp(mesh.positions) + rng.normal(0, jitter * diag, (count, 3))
    nrm = interp(vertex_normals(mesh.positions, mesh.faces)) + rng.normal(
        0, normal_noise, (count, 3)
    )
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    bc = (interp(mesh.attrs["base_color"]) - BASE_COLOR_BIAS) / BASE_COLOR_SCALE
    bc = logit(np.clip(bc, 1e-4, 1 - 1e-4)) + rng.normal(0, color_noise, (count, 3))
    r = (interp(mesh.attrs["roughness"]) - ROUGHNESS_BIAS) / ROUGHNESS_SCALE
    r = logit(np.clip(r, 1e-4, 1 - 1e-4)) + rng.normal(0, roughness_noise, (count, 1))
    metallic = (
        np.clip(interp(mesh.attrs["metallic"]), 0, 1)
        if "metallic" in mesh.attrs
        else np.zeros((count, 1))
    )
    return cloud_from_logits(pos, nrm, bc, r, metallic, "synthetic R3DG cloud")
