"""Benchmark of one remesh call (collapse + split + pack + flip) and of a TELC density map.

The remesh input is a noisy torus brought to a steady state by a few remesh passes, then
given what an optimizer step between two remesh calls does: a new smooth ``ref_len``
field (±15%) and small vertex moves. One call on that mesh is timed (median of repeats;
wall and CPU time), its operation counts are reported, and a separate run under
tracemalloc gives the peak memory of the call. Timings on a shared machine are noisy:
compare numbers from the same run.

Usage:
    python scripts/bench_remesh.py [--quick] [--json PATH]

Keys: ``remesh_ms_10k``, ``remesh_ms_100k``, ``remesh_ms_500k`` (wall, median),
``remesh_min_ms_*`` (fastest run), ``remesh_cpu_ms_*`` (process CPU time, median),
``remesh_peak_mb_*``, ``remesh_counts_*``, ``scaling_500k_vs_100k`` (CPU time per face
at 500k over that at 100k; 1.0 = linear),
``density_ms_1600x1200``, ``density_min_ms_1600x1200``, ``density_cpu_ms_1600x1200``,
``density_peak_mb_1600x1200``. Everything is single-threaded numpy, so the CPU time is
what the wall time would be on an idle core.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time
import tracemalloc

import numpy as np

from mitremesh.atomic import write_text_atomic
from mitremesh.config import RemeshConfig
from mitremesh.density import density_map
from mitremesh.mesh import Mesh
from mitremesh.remesh import build_topology, remesh

SIZES = {"10k": 10_000, "100k": 100_000, "500k": 500_000}


def torus(faces: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A noisy torus with about ``faces`` triangles (n x m quads, aspect ~ 2.5)."""
    m = max(int(np.sqrt(faces / 2 / 2.5)), 3)
    n = max(int(faces / 2 / m), 3)
    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    u, v = 2 * np.pi * i / n, 2 * np.pi * j / m
    R, r = 1.0, 0.4  # noqa: N806
    P = np.stack(  # noqa: N806
        [(R + r * np.cos(v)) * np.cos(u), (R + r * np.cos(v)) * np.sin(u), r * np.sin(v)], -1
    ).reshape(-1, 3)
    a = (i * m + j).ravel()
    b = (((i + 1) % n) * m + j).ravel()
    c = (((i + 1) % n) * m + (j + 1) % m).ravel()
    d = (i * m + (j + 1) % m).ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])  # noqa: N806
    P += np.random.default_rng(seed).normal(0, 0.1 * 2 * np.pi * r / m, P.shape)
    return P, F


def smooth_field(P: np.ndarray, seed: int, amplitude: float) -> np.ndarray:  # noqa: N803
    """(V,) factor 1 ± amplitude varying smoothly over the surface."""
    rng = np.random.default_rng(seed)
    k = rng.normal(size=(3, 3)) * 3
    ph = rng.uniform(0, 2 * np.pi, 3)
    return 1 + amplitude * np.mean(np.sin(P @ k.T + ph), axis=1) * np.sqrt(2)


def mean_edge(P: np.ndarray, F: np.ndarray) -> float:  # noqa: N803
    e = build_topology(F, len(P)).edges
    return float(np.linalg.norm(P[e[:, 0]] - P[e[:, 1]], axis=1).mean())


def steady_mesh(faces: int, seed: int = 0) -> Mesh:
    """A mesh as the remesher sees it mid-run (see the module docstring)."""
    P, F = torus(faces, seed)  # noqa: N806
    V = len(P)  # noqa: N806
    ref = 1.15 * mean_edge(P, F) * smooth_field(P, seed, 0.25)  # about `faces` at rest
    attrs = {
        "ref_len": ref,
        "color": np.clip(0.5 + 0.3 * P, 0, 1),
        "density": np.zeros(V),
        "m1": np.zeros((V, 3)),
        "m2": np.zeros((V, 1)),
        "nu": np.zeros((V, 1)),
    }
    mesh = Mesh(P, F, attrs)
    cfg = RemeshConfig(seed=seed)
    for call in range(4):
        mesh, _ = remesh(mesh, cfg, call)
    rng = np.random.default_rng(seed + 1)
    ref = mesh.attrs["ref_len"] * smooth_field(mesh.positions, seed + 2, 0.15)[:, None]
    mesh.set_attr("ref_len", ref)
    step = 0.05 * mean_edge(mesh.positions, mesh.faces)
    mesh.positions = mesh.positions + rng.normal(0, step, mesh.positions.shape)
    return mesh


def timed(fn, repeats: int) -> tuple[float, float, float]:
    """Median wall, minimum wall and median CPU milliseconds of ``fn()`` over ``repeats``."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return 1000 * float(np.median(wall)), 1000 * min(wall), 1000 * float(np.median(cpu))


def peak_mb(fn) -> float:
    tracemalloc.start()
    fn()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 2**20


def bench_remesh(sizes: list[str], repeats: int, out: dict) -> None:
    cfg = RemeshConfig(seed=0)
    for name in sizes:
        mesh = steady_mesh(SIZES[name])

        def call(mesh: Mesh = mesh) -> tuple:
            return remesh(mesh, cfg, 1, flip=True)

        call()  # warm-up (allocator, caches)
        wall, best, cpu = timed(call, repeats)
        _, rep = call()
        out[f"remesh_ms_{name}"] = round(wall, 1)
        out[f"remesh_min_ms_{name}"] = round(best, 1)
        out[f"remesh_cpu_ms_{name}"] = round(cpu, 1)
        out[f"remesh_peak_mb_{name}"] = round(peak_mb(call), 1)
        out[f"remesh_counts_{name}"] = rep.counts()
        out[f"remesh_op_ms_{name}"] = {k: round(1000 * v, 1) for k, v in rep.seconds.items()}
        print(
            f"remesh {name}: F={mesh.F} wall {wall:.1f} ms, cpu {cpu:.1f} ms, "
            f"peak {out[f'remesh_peak_mb_{name}']} MB, {rep.counts()}",
            flush=True,
        )
    if "100k" in sizes and "500k" in sizes:
        f1 = out["remesh_counts_100k"]["faces_before"]
        f5 = out["remesh_counts_500k"]["faces_before"]
        per1 = out["remesh_cpu_ms_100k"] / f1
        per5 = out["remesh_cpu_ms_500k"] / f5
        out["scaling_500k_vs_100k"] = round(per5 / per1, 2)


def bench_density(repeats: int, out: dict) -> None:
    rng = np.random.default_rng(0)
    H, W = 1200, 1600  # noqa: N806
    y, x = np.mgrid[0:H, 0:W]
    img = 0.5 + 0.25 * np.sin(x / 7.0) * np.cos(y / 11.0)
    img = np.stack([img, img**2, 1 - img], -1) + rng.normal(0, 0.02, (H, W, 3))
    img = img.astype(np.float32)
    mask = (x - W / 2) ** 2 / (0.45 * W) ** 2 + (y - H / 2) ** 2 / (0.45 * H) ** 2 < 1
    density_map(img, mask)
    wall, best, cpu = timed(lambda: density_map(img, mask), repeats)
    out["density_ms_1600x1200"] = round(wall, 1)
    out["density_min_ms_1600x1200"] = round(best, 1)
    out["density_cpu_ms_1600x1200"] = round(cpu, 1)
    out["density_peak_mb_1600x1200"] = round(peak_mb(lambda: density_map(img, mask)), 1)
    print(f"density 1600x1200 (RGB, masked): wall {wall:.1f} ms, cpu {cpu:.1f} ms", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10k and 100k only, fewer repeats")
    ap.add_argument("--json", metavar="PATH", help="write the results as JSON here")
    ap.add_argument("--repeats", type=int, default=None, help="timed runs per case")
    args = ap.parse_args()
    sizes = ["10k", "100k"] if args.quick else ["10k", "100k", "500k"]
    repeats = args.repeats or (3 if args.quick else 7)
    out: dict = {
        "quick": bool(args.quick),
        "repeats": repeats,
        "cpu_count": os.cpu_count(),
        "load_average_start": [round(v, 2) for v in os.getloadavg()],
        "numpy": np.__version__,
    }
    t0 = time.perf_counter()
    bench_remesh(sizes, repeats, out)
    bench_density(repeats, out)
    out["max_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    out["load_average_end"] = [round(v, 2) for v in os.getloadavg()]
    out["total_s"] = round(time.perf_counter() - t0, 1)
    if args.json:
        write_text_atomic(args.json, json.dumps(out, indent=2) + "\n")
    print(json.dumps({k: v for k, v in out.items() if not isinstance(v, dict)}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
