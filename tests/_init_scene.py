"""Small synthetic captures for the initial-mesh tests (analytic and ray-cast ground truth)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import trimesh

from mitremesh.io.camera import Camera, orbit_cameras
from mitremesh.mesh import Mesh

CENTER = np.array([0.1, -0.05, 0.05])


def color_field(points: np.ndarray) -> np.ndarray:
    """(N, 3) smooth colours in [0.1, 0.9] of world points (the test objects' 'texture')."""
    p = np.asarray(points, dtype=np.float64) - CENTER
    return 0.5 + 0.4 * np.tanh(1.5 * p[:, [0, 1, 2]] + np.array([0.0, 0.3, -0.2]))


def sphere_depth(cam: Camera, center: np.ndarray, radius: float) -> np.ndarray:
    """(H, W) analytic camera-space z of a sphere (0 = miss)."""
    o, d = cam.pixel_rays()
    oc = o - center
    b = np.einsum("ij,ij->i", oc, d)
    c = np.einsum("ij,ij->i", oc, oc) - radius**2
    disc = b * b - c
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    z = np.where((disc > 0) & (t > 0), t * (d @ cam.forward), 0.0)
    return z.reshape(cam.height, cam.width)


def gt_mesh(kind: str) -> Mesh:
    """'sphere' (r 0.5) or 'torus' (R 0.45, r 0.18, tilted), both around CENTER."""
    if kind == "sphere":
        m = trimesh.creation.icosphere(subdivisions=4, radius=0.5)
    elif kind == "torus":
        m = trimesh.creation.torus(0.45, 0.18, major_sections=64, minor_sections=32)
        m.apply_transform(trimesh.transformations.rotation_matrix(0.6, [1, 0, 0]))
    else:
        raise ValueError(kind)
    return Mesh(np.asarray(m.vertices) + CENTER, np.asarray(m.faces))


def make_views(mesh: Mesh, n_views: int = 12, res: int = 64, seed: int = 0):
    """Cameras, ray-cast z-depth, masks and images coloured by :func:`color_field`."""
    from mitremesh.render.raycast import MeshRaycaster

    cams = orbit_cameras(n_views, 2.6, res, res, fov_deg=45.0, center=CENTER, seed=seed)
    rc = MeshRaycaster(mesh.positions, mesh.faces)
    views = []
    for cam in cams:
        z = rc.depth(cam)
        o, d = cam.pixel_rays()
        t = z.reshape(-1) / np.maximum(d @ cam.forward, 1e-9)
        img = color_field(o + t[:, None] * d).reshape(cam.height, cam.width, 3)
        img[z == 0] = 0.0
        views.append(SimpleNamespace(name=cam.name, camera=cam, depth=z, mask=z > 0,
                                     image=img.astype(np.float32)))  # fmt: skip
    return views


def capture_of(views, held_out=()):
    """A duck-typed capture (views with name/camera/image/mask; train/test ids)."""
    test = [i for i in held_out]
    train = [i for i in range(len(views)) if i not in test]
    return SimpleNamespace(views=views, train_ids=train, test_ids=test, root=None, meta={})


def surface_distance(points: np.ndarray, mesh: Mesh, samples: int = 60_000) -> np.ndarray:
    """(N,) distance of points to the densely sampled surface of ``mesh``."""
    from scipy.spatial import cKDTree

    from mitremesh.geometry import sample_surface

    ref, _ = sample_surface(mesh.positions, mesh.faces, samples, seed=1)
    ref = np.concatenate([ref, mesh.positions])
    return cKDTree(ref).query(points)[0]


def chamfer_mean(a: Mesh, b: Mesh) -> float:
    """Symmetric Chamfer (mean of both directions) with the project metric when present."""
    try:
        from mitremesh.metrics import chamfer
    except ImportError:  # metrics module not there: the same definition with a KD-tree
        from mitremesh.geometry import sample_surface

        pa, _ = sample_surface(a.positions, a.faces, 30_000, seed=0)
        pb, _ = sample_surface(b.positions, b.faces, 30_000, seed=1)
        return 0.5 * float(surface_distance(pa, b).mean() + surface_distance(pb, a).mean())
    return chamfer(a, b, samples=30_000)["mean"]


def winding_number(points: np.ndarray, mesh: Mesh, chunk: int = 16) -> np.ndarray:
    """(N,) generalized winding number of ``mesh`` at each point (~1 inside, ~0 outside).

    Van Oosterom-Strackee solid angles summed over faces; O(N·F), for small test sizes.
    """
    tri = mesh.positions[mesh.faces].transpose(1, 2, 0)  # (3 corners, 3 coords, F)
    out = []
    for s in range(0, len(points), chunk):
        p = np.asarray(points[s : s + chunk])[:, :, None]  # (P, 3, 1)
        a, b, c = tri[0] - p, tri[1] - p, tri[2] - p  # (P, 3, F)
        la, lb, lc = (np.sqrt((x * x).sum(axis=1)) for x in (a, b, c))
        cx = b[:, 1] * c[:, 2] - b[:, 2] * c[:, 1]
        cy = b[:, 2] * c[:, 0] - b[:, 0] * c[:, 2]
        cz = b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0]
        det = a[:, 0] * cx + a[:, 1] * cy + a[:, 2] * cz
        den = (
            la * lb * lc
            + (a * b).sum(axis=1) * lc
            + (b * c).sum(axis=1) * la
            + (c * a).sum(axis=1) * lb
        )
        out.append(np.arctan2(det, den).sum(axis=1) / (2 * np.pi))
    return np.concatenate(out)


def surface_gaussians(mesh: Mesh, count: int, seed: int = 0, opacity: float = 0.95):
    """Flat Gaussians sampled area-uniformly on ``mesh``, coloured by :func:`color_field`.

    Each is a disc in the tangent plane (in-plane sigma = the mean sample spacing, 5% of
    that along the normal), the way a converged 2DGS/3DGS model covers a surface.
    """
    from mitremesh.geometry import face_areas, face_normals, sample_surface
    from mitremesh.io.gaussian_ply import SH_C0, Gaussians, matrix_to_quat

    p, fi = sample_surface(mesh.positions, mesh.faces, count, seed=seed)
    n = face_normals(mesh.positions, mesh.faces)[fi]
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    rot = np.stack([t1, np.cross(n, t1), n], axis=2)  # columns: local axes in world
    spacing = np.sqrt(face_areas(mesh.positions, mesh.faces).sum() / count)
    scales = np.tile([spacing, spacing, 0.05 * spacing], (count, 1))
    sh = ((color_field(p) - 0.5) / SH_C0)[:, None, :]
    return Gaussians(p, scales, matrix_to_quat(rot), np.full(count, opacity), sh)
