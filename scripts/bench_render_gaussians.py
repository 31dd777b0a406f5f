#!/usr/bin/env python
"""Benchmark: Mitsuba ``ellipsoids`` rendering of ~100k Gaussians at 256² (JSON on stdout).

Two sets of N Gaussians: ``bound`` (one per vertex of a bumpy UV sphere, our binding) and
``cloud`` (3DGS-like random ellipsoids in a ball). For each it reports the scene build
time (PLY write + Mitsuba load + BVH) and the warm render time per view of our
``volprim_depth`` integrator (colour + depth + opacity) and of Mitsuba's ``volprim_rf_basic``
(colour only; it stops after 64 shells per ray, ours after 256) on the same scene and
camera, as medians over repeats. Timings on a shared CPU are noisy: compare the numbers of
one run.

Usage:
    python scripts/bench_render_gaussians.py [--count 100000] [--res 256] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from mitremesh.gaussians import bind_gaussians
from mitremesh.io.camera import Camera, look_at
from mitremesh.io.gaussian_ply import SH_C0, Gaussians, save_gaussians
from mitremesh.mesh import Mesh


def bound_set(count: int) -> Gaussians:
    side = int(round(np.sqrt(count / 2)))  # a UV sphere has about 2·side² vertices
    s = trimesh.creation.uv_sphere(radius=1.0, count=[side, side])
    p = np.asarray(s.vertices)
    p *= (1 + 0.03 * np.sin(9 * p[:, :1]) * np.cos(7 * p[:, 1:2]))[:, :1]
    mesh = Mesh(p, np.asarray(s.faces), {"color": 0.5 + 0.4 * np.sin(4 * p)})
    return bind_gaussians(mesh)


def cloud_set(count: int, seed: int = 0) -> Gaussians:
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(count, 3))
    means = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.random((count, 1)) ** (1 / 3)
    q = rng.normal(size=(count, 4))
    sh = np.zeros((count, 16, 3))
    sh[:, 0] = (rng.random((count, 3)) - 0.5) / SH_C0
    sh[:, 1:4] = rng.normal(scale=0.05, size=(count, 3, 3))
    return Gaussians(
        means=means,
        scales=np.exp(rng.uniform(np.log(0.004), np.log(0.03), size=(count, 3))),
        quats=q / np.linalg.norm(q, axis=1, keepdims=True),
        opacities=rng.uniform(0.3, 1.0, size=count),
        sh=sh,
    )


def median_time(fn, repeats: int) -> float:
    fn()  # warm-up: kernel compilation
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def bench(g: Gaussians, cam: Camera, repeats: int) -> dict:
    from mitremesh.render.gaussians import GaussianRenderer
    from mitremesh.render.sensors import load_sensor

    t0 = time.perf_counter()
    r = GaussianRenderer(g)
    build = time.perf_counter() - t0
    out = {"count": g.N, "seconds_build": build}
    for spp in (1, 4):
        out[f"volprim_depth_spp{spp}"] = median_time(lambda s=spp: r.render(cam, spp=s), repeats)
    mi = r.mi
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "g.ply"
        save_gaussians(path, Gaussians(g.means, g.scales, g.quats, g.opacities, g.sh))
        scene = mi.load_dict(
            {
                "type": "scene",
                "integrator": {"type": "volprim_rf_basic", "srgb_primitives": False},
                "g": {"type": "ellipsoids", "filename": str(path)},
            }
        )
    sensor = load_sensor(cam, spp=1)
    out["volprim_rf_basic_spp1"] = median_time(
        lambda: np.array(mi.render(scene, sensor=sensor, spp=1)), repeats
    )
    out["ratio_ours_vs_basic_spp1"] = out["volprim_depth_spp1"] / out["volprim_rf_basic_spp1"]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--count", type=int, default=100_000)
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    f = 0.5 * args.res / np.tan(np.radians(20))
    cam = Camera(f, f, args.res / 2, args.res / 2, args.res, args.res,
                 look_at((0.0, 0.6, 3.2), (0.0, 0.0, 0.0)), near=0.1)  # fmt: skip
    import os

    from mitremesh import backend

    backend.ensure()  # import and variant set-up are not part of the timings
    result = {
        "resolution": args.res,
        "cpu_threads": os.cpu_count(),
        "bound": bench(bound_set(args.count), cam, args.repeats),
        "cloud": bench(cloud_set(args.count), cam, args.repeats),
    }
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
