#!/usr/bin/env python
"""Benchmark the initial-mesh step: Gaussian rendering, TSDF fusion, visual hull, extraction.

Measured on one synthetic object (a sphere of radius 0.5 seen by orbit cameras):

- Gaussian render: 100k flat Gaussians on the sphere, one 256² view, ``volprim_depth``
  (build, first render with kernel compilation, then the median of warm renders).
- TSDF: 24 analytic z-depth maps at 256² fused into a 256³ grid (time, ns per voxel-view
  update, tracemalloc peak of the fusion call including the volume it returns), then marching
  cubes + clean-up, and the Chamfer-like radial error of the result.
- Chunking: the same fusion at 128³ with the default slab size vs one slab for the whole
  grid (time and peak-memory ratios measured in this run).
- Visual hull: the 24 silhouettes carved into a 256³ grid, marching cubes.

Usage::

    python scripts/bench_init.py [--json out.json] [--quick]

Timings on shared machines are noisy; the ratios within one run are the comparable part.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import statistics
import time
import tracemalloc

import numpy as np

from mitremesh.config import InitConfig
from mitremesh.geometry import sample_surface
from mitremesh.init import DepthFrame, VoxelGrid, carve, extract_surface, fuse_tsdf
from mitremesh.init.extract import clean_mesh
from mitremesh.io.camera import orbit_cameras
from mitremesh.io.gaussian_ply import SH_C0, Gaussians, matrix_to_quat

CENTER = np.zeros(3)
RADIUS = 0.5


def sphere_depth(cam) -> np.ndarray:
    o, d = cam.pixel_rays()
    oc = o - CENTER
    b = np.einsum("ij,ij->i", oc, d)
    disc = b * b - (np.einsum("ij,ij->i", oc, oc) - RADIUS**2)
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    return np.where(disc > 0, t * (d @ cam.forward), 0.0).reshape(cam.height, cam.width)


def sphere_gaussians(count: int) -> Gaussians:
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=5, radius=RADIUS)
    p, fi = sample_surface(np.asarray(s.vertices), np.asarray(s.faces), count, seed=0)
    n = p / np.linalg.norm(p, axis=1, keepdims=True)
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    rot = np.stack([t1, np.cross(n, t1), n], axis=2)
    spacing = np.sqrt(4 * np.pi * RADIUS**2 / count)
    scales = np.tile([spacing, spacing, 0.05 * spacing], (count, 1))
    color = 0.5 + 0.4 * np.tanh(2 * p)
    return Gaussians(p, scales, matrix_to_quat(rot), np.full(count, 0.9), ((color - 0.5) / SH_C0))


def timed(fn, *args, **kw):
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0


def traced(fn, *args, **kw):
    """(result, seconds, tracemalloc peak bytes) of one call."""
    tracemalloc.start()
    tracemalloc.reset_peak()
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    dt = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return out, dt, peak


def bench_gaussians(count: int, res: int, repeats: int, spps: tuple[int, ...]) -> dict:
    from mitremesh.render.gaussians import GaussianRenderer

    g = sphere_gaussians(count)
    cam = orbit_cameras(1, 2.5, res, res, fov_deg=40.0)[0]
    renderer, t_build = timed(GaussianRenderer, g)
    out = {"gaussians": count, "resolution": res, "build_s": t_build}
    ref = sphere_depth(cam)
    for spp in spps:
        first, t_first = timed(renderer.render, cam, spp=spp, channels=("rgb", "depth", "alpha"))
        warm = [timed(renderer.render, cam, spp=spp, seed=k + 1)[1] for k in range(repeats)]
        both = (first["alpha"] > 0.5) & (ref > 0)
        out[f"spp{spp}"] = {
            "first_s": t_first,
            "median_s": statistics.median(warm),
            "depth_median_abs_err": float(np.median(np.abs(first["depth"] - ref)[both])),
        }
    return out


def bench_tsdf(frames, res: int, chunk: int) -> dict:
    lo, hi = CENTER - 0.55, CENTER + 0.55
    grid = VoxelGrid.from_bounds(lo, hi, (hi - lo).max() / res)
    vol, t_fuse, peak = traced(fuse_tsdf, frames, grid, 4.0, chunk_voxels=chunk)
    observed = vol.weight > 0
    field = np.where(observed, vol.tsdf, np.float32(-1.0))
    mesh, t_mc = timed(extract_surface, field, grid, 0.0, False, observed | vol.in_view)
    (mesh, _), t_clean = timed(clean_mesh, mesh, InitConfig().min_component_fraction)
    r = np.linalg.norm(mesh.positions - CENTER, axis=1)
    return {
        "grid": list(grid.shape),
        "views": len(frames),
        "chunk_voxels": chunk,
        "fuse_s": t_fuse,
        "ns_per_voxel_view": 1e9 * t_fuse / (grid.size * len(frames)),
        "fuse_peak_mb": peak / 2**20,
        "volume_mb": vol.nbytes / 2**20,
        "marching_cubes_s": t_mc,
        "clean_s": t_clean,
        "faces": mesh.F,
        "radial_err_mean": float(np.abs(r - RADIUS).mean()),
        "voxel": grid.voxel_size,
    }


def bench_hull(cams, masks, res: int) -> dict:
    lo, hi = CENTER - 0.55, CENTER + 0.55
    grid = VoxelGrid.from_bounds(lo, hi, (hi - lo).max() / res)
    field, t_carve, peak = traced(carve, cams, masks, grid)
    mesh, t_mc = timed(extract_surface, field, grid, 0.0, True)
    r = np.linalg.norm(mesh.positions - CENTER, axis=1)
    return {
        "grid": list(grid.shape),
        "carve_s": t_carve,
        "ns_per_voxel_view": 1e9 * t_carve / (grid.size * len(cams)),
        "carve_peak_mb": peak / 2**20,
        "marching_cubes_s": t_mc,
        "faces": mesh.F,
        "radial_err_mean": float(np.abs(r - RADIUS).mean()),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--quick", action="store_true", help="small sizes (smoke test)")
    ap.add_argument("--no-gaussians", action="store_true", help="skip the Gaussian render")
    args = ap.parse_args()
    q = args.quick
    res_img, res_vox, n_views = (64, 64, 8) if q else (256, 256, 24)
    n_gauss = 5_000 if q else 100_000
    cams = orbit_cameras(n_views, 2.5, res_img, res_img, fov_deg=40.0)
    depths = [sphere_depth(c) for c in cams]
    frames = [DepthFrame(c, d) for c, d in zip(cams, depths)]
    results = {"machine": platform.machine(), "quick": q}
    if not args.no_gaussians:
        from mitremesh import backend

        backend.ensure()
        results["gaussian_render"] = bench_gaussians(n_gauss, res_img, 2 if q else 3, (1, 4))
    default_chunk = InitConfig().chunk_voxels
    results["tsdf"] = bench_tsdf(frames, res_vox, default_chunk)
    small = res_vox // 2
    chunked = bench_tsdf(frames, small, default_chunk)
    whole = bench_tsdf(frames, small, small**3 * 2)
    results["chunking"] = {
        "grid": chunked["grid"],
        "chunked": chunked,
        "one_slab": whole,
        "time_ratio_one_slab_over_chunked": whole["fuse_s"] / chunked["fuse_s"],
        "peak_ratio_one_slab_over_chunked": whole["fuse_peak_mb"] / chunked["fuse_peak_mb"],
    }
    results["visual_hull"] = bench_hull(cams, [d > 0 for d in depths], res_vox)
    results["max_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    rows = []
    if "gaussian_render" in results:
        gr = results["gaussian_render"]
        for spp in (1, 4):
            r = gr[f"spp{spp}"]
            rows.append((f"gaussians {gr['gaussians']} @ {res_img}² spp {spp}",
                         f"{r['median_s']:.3f} s (first {r['first_s']:.2f} s)",
                         f"depth err {r['depth_median_abs_err']:.4f}"))  # fmt: skip
    t = results["tsdf"]
    rows.append((f"TSDF {'x'.join(map(str, t['grid']))} from {t['views']} views",
                  f"{t['fuse_s']:.2f} s ({t['ns_per_voxel_view']:.1f} ns/voxel-view)",
                  f"peak {t['fuse_peak_mb']:.0f} MB (volume {t['volume_mb']:.0f} MB of it)"))  # fmt: skip
    rows.append(("  marching cubes + clean-up", f"{t['marching_cubes_s'] + t['clean_s']:.2f} s",
                 f"{t['faces']} faces, radial err {t['radial_err_mean']:.4f}"))  # fmt: skip
    c = results["chunking"]
    rows.append((f"one slab vs chunked @ {c['grid'][0]}³",
                 f"time x{c['time_ratio_one_slab_over_chunked']:.2f}",
                 f"peak memory x{c['peak_ratio_one_slab_over_chunked']:.1f}"))  # fmt: skip
    h = results["visual_hull"]
    rows.append((f"visual hull {'x'.join(map(str, h['grid']))}",
                 f"{h['carve_s']:.2f} s ({h['ns_per_voxel_view']:.1f} ns/voxel-view)",
                 f"MC {h['marching_cubes_s']:.2f} s, radial err {h['radial_err_mean']:.4f}"))  # fmt: skip
    w = [max(len(r[i]) for r in rows) for i in range(3)]
    for r in rows:
        print("  ".join(s.ljust(n) for s, n in zip(r, w)))
    print(f"max RSS {results['max_rss_mb']:.0f} MB")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
