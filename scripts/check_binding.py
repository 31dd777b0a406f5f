#!/usr/bin/env python
"""Check the vertex-Gaussian binding by rendering (issue 7); prints JSON.

Binds one Gaussian per vertex, renders the Gaussians with Mitsuba's ``ellipsoids`` shape
and the mesh with our vertex-colour integrator (``MeshRenderer``) from the same cameras,
both over a black background, and reports per view and on average:

- ``psnr``: PSNR of the Gaussian image against the mesh image over the whole frame;
- ``psnr_inside``: the same over the pixels fully inside the mesh silhouette;
- ``coverage``: mean Gaussian alpha over those pixels (target >= 0.98);
- ``coverage_05``: fraction of them with Gaussian alpha >= 0.5;
- ``leak``: mean Gaussian alpha over pixels the mesh does not touch.

Usage:
    python scripts/check_binding.py --sphere                      # coloured icosphere
    python scripts/check_binding.py --scene scenes/band           # generated scene (gt.ply)
    python scripts/check_binding.py --mesh m.ply --views 8 --res 256
    python scripts/check_binding.py --sphere --normal-scale mean 0.1 --scale-factor 1 0.5
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from mitremesh.gaussians import bind_gaussians
from mitremesh.gaussians.binding import DEFAULT_SCALE_FACTOR
from mitremesh.geometry import bbox_diagonal
from mitremesh.io.camera import Camera, orbit_cameras
from mitremesh.mesh import Mesh


def sphere_mesh(subdivisions: int = 4) -> Mesh:
    """A unit icosphere with a smooth colour pattern (a few stripes per hemisphere)."""
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    p = np.asarray(s.vertices, dtype=np.float64)
    color = np.stack(
        [
            0.5 + 0.35 * np.sin(3.0 * p[:, 0] + 1.0),
            0.5 + 0.35 * np.cos(2.0 * p[:, 1]),
            0.5 + 0.35 * np.sin(2.5 * p[:, 2] + p[:, 0]),
        ],
        axis=1,
    )
    return Mesh(p, np.asarray(s.faces), {"color": color})


def load_inputs(args) -> tuple[Mesh, list[Camera], str]:
    if args.scene:
        from mitremesh.io.meshes import load_mesh
        from mitremesh.pipeline import load_capture

        root = Path(args.scene)
        meta = (
            json.loads((root / "scene.json").read_text()) if (root / "scene.json").is_file() else {}
        )
        mesh = load_mesh(root / meta.get("gt_mesh", "gt.ply"))
        cap = load_capture(root)
        pick = np.unique(np.linspace(0, len(cap.views) - 1, args.views).round().astype(int))
        views = [cap.views[i] for i in pick]  # evenly spread over the orbit
        cams = [v.camera.scaled(args.res / max(v.camera.width, v.camera.height)) for v in views]
        return mesh, cams, str(root)
    if args.mesh:
        from mitremesh.io.meshes import load_mesh

        mesh = load_mesh(args.mesh)
        source = str(args.mesh)
    else:
        mesh = sphere_mesh(args.subdivisions)
        source = f"icosphere({args.subdivisions})"
    lo, hi = mesh.positions.min(0), mesh.positions.max(0)
    radius = 1.6 * bbox_diagonal(mesh.positions)
    cams = orbit_cameras(args.views, radius, args.res, args.res, fov_deg=40.0, center=(lo + hi) / 2)
    return mesh, cams, source


def mesh_renders(mesh: Mesh, cams: list[Camera], spp: int) -> tuple[list[dict], str]:
    """RGB/alpha of the vertex-coloured mesh per camera (our integrator, black background)."""
    colors = mesh.colors if mesh.colors is not None else np.full((mesh.V, 3), 0.5)
    try:
        from mitremesh.config import RenderConfig
        from mitremesh.render.renderer import MeshRenderer
    except ImportError:  # renderer not available: primal ray cast of the same mesh
        return raycast_renders(mesh.positions, mesh.faces, colors, cams, spp), "raycast"
    r = MeshRenderer(cams, RenderConfig(spp=spp, spp_silhouette=0, background=(0.0, 0.0, 0.0)))
    r.set_mesh(mesh.positions, mesh.faces, colors)
    return [r.render(i, channels=("rgb", "alpha")) for i in range(len(cams))], "MeshRenderer"


def raycast_renders(positions, faces, colors, cams, spp: int) -> list[dict]:
    from mitremesh import backend

    mi = backend.ensure()
    m = mi.Mesh("m", len(positions), len(faces), has_vertex_normals=False)
    params = mi.traverse(m)
    params["vertex_positions"] = mi.Float(positions.astype(np.float32).ravel())
    params["faces"] = mi.UInt32(faces.astype(np.uint32).ravel())
    params.update()
    m.add_attribute("vertex_color", 3, mi.Float(colors.astype(np.float32).ravel()))
    scene = mi.load_dict({"type": "scene", "m": m})
    rng = np.random.default_rng(0)
    out = []
    for cam in cams:
        h, w = cam.height, cam.width
        rgb, alpha = np.zeros((h * w, 3)), np.zeros(h * w)
        j, i = np.mgrid[0:h, 0:w]
        for _ in range(spp):
            x = (i.ravel() + rng.random(h * w) - cam.cx) / cam.fx
            y = (j.ravel() + rng.random(h * w) - cam.cy) / cam.fy
            d = np.stack([x, y, np.ones_like(x)], 1) @ cam.c2w[:3, :3].T
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            o = np.broadcast_to(cam.center, d.shape)
            ray = mi.Ray3f(
                mi.Point3f(*o.T.astype(np.float32)), mi.Vector3f(*d.T.astype(np.float32))
            )
            si = scene.ray_intersect(ray)
            c = si.shape.eval_attribute_3("vertex_color", si, si.is_valid())
            hit = np.array(si.is_valid())
            rgb += np.where(hit[:, None], np.array(c).T, 0.0)
            alpha += hit
        out.append({"rgb": (rgb / spp).reshape(h, w, 3), "alpha": (alpha / spp).reshape(h, w)})
    return out


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((np.asarray(a, np.float64) - b) ** 2))
    return float("inf") if mse == 0 else 10.0 * np.log10(1.0 / mse)


def compare(mesh_img: dict, gs_img: dict) -> dict:
    inside = mesh_img["alpha"] >= 0.999
    outside = mesh_img["alpha"] <= 0.0
    a = gs_img["alpha"]
    return {
        "psnr": psnr(gs_img["rgb"], mesh_img["rgb"]),
        "psnr_inside": psnr(gs_img["rgb"][inside], mesh_img["rgb"][inside]),
        "coverage": float(a[inside].mean()),
        "coverage_05": float((a[inside] >= 0.5).mean()),
        "leak": float(a[outside].mean()) if outside.any() else 0.0,
    }


def check(
    mesh: Mesh,
    cams: list[Camera],
    normal_scale,
    scale_factor: float,
    spp: int,
    mesh_imgs: list[dict],
) -> dict:
    from mitremesh.render.gaussians import GaussianRenderer

    g = bind_gaussians(mesh, normal_scale=normal_scale, scale_factor=scale_factor)
    t0 = time.perf_counter()
    renderer = GaussianRenderer(g)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    gs_imgs = [renderer.render(c, spp=spp, channels=("rgb", "alpha")) for c in cams]
    t_render = (time.perf_counter() - t0) / len(cams)
    views = [compare(m, gi) for m, gi in zip(mesh_imgs, gs_imgs)]
    keys = views[0].keys()
    return {
        "normal_scale": normal_scale,
        "scale_factor": scale_factor,
        "mean": {k: float(np.mean([v[k] for v in views])) for k in keys},
        "min": {k: float(np.min([v[k] for v in views])) for k in keys},
        "views": views,
        "seconds_build": t_build,
        "seconds_per_view": t_render,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--sphere", action="store_true", help="coloured icosphere (default)")
    src.add_argument("--mesh", help="a vertex-coloured mesh file")
    src.add_argument("--scene", help="a generated scene folder (gt.ply + transforms.json)")
    ap.add_argument("--subdivisions", type=int, default=4, help="icosphere subdivisions")
    ap.add_argument("--views", type=int, default=6)
    ap.add_argument("--res", type=int, default=256, help="image size (longer side)")
    ap.add_argument("--spp", type=int, default=8)
    ap.add_argument("--normal-scale", nargs="+", default=["0.1"],
                    help="normal-axis conventions: 'mean' or fractions of s3")  # fmt: skip
    ap.add_argument("--scale-factor", nargs="+", type=float, default=[DEFAULT_SCALE_FACTOR],
                    help="std dev / edge length values to check (1 = DESIGN §9 literally)")  # fmt: skip
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args(argv)
    mesh, cams, source = load_inputs(args)
    mesh_imgs, which = mesh_renders(mesh, cams, args.spp)
    conventions = [s if s == "mean" else float(s) for s in args.normal_scale]
    result = {
        "source": source,
        "vertices": mesh.V,
        "faces": mesh.F,
        "views": len(cams),
        "resolution": [cams[0].width, cams[0].height],
        "spp": args.spp,
        "mesh_renderer": which,
        "results": [
            check(mesh, cams, ns, sf, args.spp, mesh_imgs)
            for sf in args.scale_factor
            for ns in conventions
        ],
    }
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
