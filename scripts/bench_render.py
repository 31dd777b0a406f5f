"""Benchmark of the vcolor_projective renderer (issue 3).

Per-view forward+backward time (all four channels, BVH rebuild excluded, 4 views per mesh
update) for 10k / 100k / 500k faces x 256^2 / 512^2 x 1 / 4 spp, and at 100k faces,
256^2, 1 spp, measured in the same run on the same scene and rays:

- ratio_vs_primal_cast: our forward+backward / a primal ``scene.ray_intersect`` of the
  interior rays (t and primitive id evaluated);
- speedup_vs_direct_projective: Mitsuba's ``direct_projective`` (mesh as an area emitter
  whose radiance is the same vertex colours, rgb only, sppc = sppp = spp, sppi = 0)
  forward+backward time / ours, with the agreement of the two gradients;
- steady_state_compiles_unseen_sizes: kernels compiled (or loaded from the disk cache,
  i.e. not found in memory) during 100 iterations with 20 size changes on mesh sizes the
  warm-up did not visit but that fall into the capacity buckets it did visit (target 0;
  ``--capacity-growth 1`` disables padding and makes it nonzero);
- peak memory per grid point (each point runs in its own process: its max RSS, and that
  minus the RSS with the backend loaded).

Usage: python scripts/bench_render.py [--quick] [--json PATH] [--capacity-growth G]
(--quick: only the 100k / 256^2 point, steady state at 10k faces; under a minute).

--quality (issue 12, only this section): cosine of ours' and direct_projective's position
and colour gradients to a 64-spp direct_projective reference (sppi = 0, rendered with
spp = 0) at equal wall time: ours averaged over the calls that fit in one direct_projective
call at sppc = sppp = 1; one view, an L1 loss against a render of the unperturbed mesh
(its image gradient frozen, so both integrators differentiate the same loss); rows
100k / 256^2 (top-level keys), 10k / 256^2, 100k / 512^2.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import numpy as np

from mitremesh.config import RenderConfig
from mitremesh.io.camera import orbit_cameras
from mitremesh.render.renderer import MeshRenderer
from mitremesh.render.scene import bucket_index

N_VIEWS = 4


def bumpy_sphere(
    n_faces: int, n_lat: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed bumpy UV sphere with about ``n_faces`` faces (exactly ``4 n_lat (n_lat - 1)``
    if ``n_lat`` is given) and a smooth colour field."""
    n_lat = n_lat or max(4, int(round(np.sqrt(n_faces / 4.0))))
    n_lon = 2 * n_lat
    theta = np.pi * np.arange(1, n_lat) / n_lat
    phi = 2 * np.pi * np.arange(n_lon) / n_lon
    t, p = np.meshgrid(theta, phi, indexing="ij")  # (n_lat-1, n_lon)
    r = 0.5 * (1 + 0.06 * np.sin(6 * t) * np.cos(5 * p))
    ring = np.stack([r * np.sin(t) * np.cos(p), r * np.cos(t), r * np.sin(t) * np.sin(p)], -1)
    v = np.concatenate([[[0, 0.5, 0]], ring.reshape(-1, 3), [[0, -0.5, 0]]])
    idx = 1 + np.arange((n_lat - 1) * n_lon).reshape(n_lat - 1, n_lon)
    nxt = np.roll(idx, -1, axis=1)
    a, b, c, d = idx[:-1], nxt[:-1], idx[1:], nxt[1:]
    quads = np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([b, d, c], -1).reshape(-1, 3)]
    )
    top = np.stack([np.zeros(n_lon, int), nxt[0], idx[0]], -1)
    south = len(v) - 1
    bottom = np.stack([np.full(n_lon, south), idx[-1], nxt[-1]], -1)
    f = np.concatenate([top, quads, bottom]).astype(np.int64)
    col = 0.5 + 0.5 * np.stack(
        [np.sin(9 * v[:, 0]), np.cos(7 * v[:, 1] + 1), np.sin(5 * v[:, 2] * v[:, 0] + 2)], -1
    )
    return v, f, col


def grads_for(res: int, channels=("rgb", "depth", "normal", "alpha")) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(1)
    shapes = {
        "rgb": (res, res, 3),
        "depth": (res, res),
        "normal": (res, res, 3),
        "alpha": (res, res),
    }
    return {k: rng.standard_normal(shapes[k]).astype(np.float32) for k in channels}


def peak_rss_mb() -> float:
    """Maximum resident set size of this process so far (MB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def rss_mb() -> float:
    """Current resident set size of this process (MB, Linux /proc)."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * resource.getpagesize() / 2**20


def count_new_kernels(history) -> tuple[int, int]:
    import drjit as dr

    jit = [k for k in history if k["type"] == dr.KernelType.JIT]
    return len(jit), sum(1 for k in jit if not k["cache_hit"] or k["cache_disk"])


def time_ours(r: MeshRenderer, grads, seed: int) -> float:
    """Seconds per view for render + backward of N_VIEWS views and one gradient readout."""
    t0 = time.perf_counter()
    for view in range(N_VIEWS):
        r.render(view, seed=seed)
        r.backward(view, grads, seed=seed)
    r.gradients()
    return (time.perf_counter() - t0) / N_VIEWS


def bench_point(n_faces: int, res: int, spp: int, iters: int) -> dict:
    import drjit as dr

    backend_ensure()
    rss0 = rss_mb()
    v, f, c = bumpy_sphere(n_faces)
    cams = orbit_cameras(N_VIEWS, 2.2, res, res, fov_deg=35.0)
    r = MeshRenderer(cams, RenderConfig(spp=spp))
    t0 = time.perf_counter()
    r.set_mesh(v, f, c)
    t_set = time.perf_counter() - t0
    g = grads_for(res)
    time_ours(r, g, 0)  # warm-up: compiles
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    dr.kernel_history()
    times = [time_ours(r, g, 1 + i) for i in range(iters)]
    kernels, _ = count_new_kernels(dr.kernel_history())
    dr.set_flag(dr.JitFlag.KernelHistory, False)
    return {
        "faces": int(len(f)),
        "vertices": int(len(v)),
        "resolution": res,
        "spp": spp,
        "per_view_fwd_bwd_s": float(np.median(times)),
        "kernels_per_view": kernels / (iters * N_VIEWS),
        "set_mesh_s": t_set,
        "rss_before_mb": rss0,
        "peak_rss_mb": peak_rss_mb(),
        "peak_rss_delta_mb": peak_rss_mb() - rss0,
    }


def backend_ensure() -> None:
    """Load Mitsuba (variant, plugins) so that its memory is not counted to a point."""
    from mitremesh import backend

    backend.ensure(RenderConfig().variant)


def bench_point_subprocess(n_faces: int, res: int, spp: int, iters: int) -> dict:
    """``bench_point`` in a fresh process, so its peak RSS is this point's alone."""
    cmd = [sys.executable, __file__, "--point", f"{n_faces},{res},{spp}", "--iters", str(iters)]
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"grid point {n_faces},{res},{spp} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def primal_cast_time(r: MeshRenderer, view: int, spp: int, seed: int) -> float:
    """``scene.ray_intersect`` of exactly the interior rays of ``view``."""
    import drjit as dr

    integ, sensor, scene = r.integrator, r.sensor(view), r.scene.scene
    with dr.suspend_grad():
        sampler = integ._sampler(sensor, seed, spp)
        ray, _, _ = integ.sample_rays(scene, sensor, sampler)
        dr.eval(ray)
        dr.sync_thread()
        t0 = time.perf_counter()
        si = scene.ray_intersect(ray)
        dr.eval(si.t, si.prim_index)
        dr.sync_thread()
    return time.perf_counter() - t0


def direct_projective_setup(r: MeshRenderer, v, f, c):
    """The mesh as an area emitter whose radiance is its vertex colours; (scene, params)."""
    mi = r.mi
    import drjit as dr

    props = mi.Properties()
    props["bsdf"] = mi.load_dict({"type": "diffuse", "reflectance": 0.0})
    props["emitter"] = mi.load_dict(
        {"type": "area", "radiance": {"type": "mesh_attribute", "name": "vertex_color"}}
    )
    # Face normals: the area emitter is one-sided in the *shading* frame, so smooth vertex
    # normals would darken grazing pixels near the silhouette (a discontinuity that no
    # sampler differentiates; measured: 2 % lower silhouette gradient than finite
    # differences and ours). Our integrator is unlit and two-sided.
    mesh = mi.Mesh("mesh", len(v), len(f), props, has_vertex_normals=False)
    mesh.add_attribute("vertex_color", 3, c.astype(np.float32).ravel().tolist())
    p = mi.traverse(mesh)
    p["vertex_positions"] = mi.Float(v.astype(np.float32).ravel())
    p["faces"] = mi.UInt32(f.astype(np.uint32).ravel())
    p.update()
    scene = mi.load_dict({"type": "scene", "mesh": mesh})
    params = mi.traverse(scene)
    params.keep(["mesh.vertex_positions", "mesh.vertex_color"])
    dr.enable_grad(params["mesh.vertex_positions"])
    dr.enable_grad(params["mesh.vertex_color"])
    params.update()
    return scene, params


def direct_projective_integrator(mi, spp: int):
    """``direct_projective`` with sppc = sppp = ``spp`` and sppi = 0 (render it with
    ``spp=0``: a nonzero ``mi.render(spp=N)`` would override these counts, DESIGN §4)."""
    return mi.load_dict(
        {"type": "direct_projective", "sppc": spp, "sppp": spp, "sppi": 0, "guiding": "none"}
    )


def direct_projective_grads(r, dp, integ, view: int, w_rgb: np.ndarray, seed: int):
    """One forward+backward of direct_projective; returns (seconds, dV, dC)."""
    import drjit as dr

    mi = r.mi
    scene, params = dp
    t0 = time.perf_counter()
    img = mi.render(scene, params, sensor=r.sensor(view), integrator=integ, seed=seed, spp=0)
    dr.backward(dr.sum(img * mi.TensorXf(w_rgb)))
    gv = dr.grad(params["mesh.vertex_positions"]).numpy().reshape(-1, 3).astype(np.float64)
    gc = dr.grad(params["mesh.vertex_color"]).numpy().reshape(-1, 3).astype(np.float64)
    dt = time.perf_counter() - t0
    dr.clear_grad(params["mesh.vertex_positions"])
    dr.clear_grad(params["mesh.vertex_color"])
    return dt, gv, gc


def key_point(quick: bool) -> dict:
    """Ratios and gradient agreement at 100k faces, 256^2, 1 spp."""
    import drjit as dr

    n_faces, res, spp = 100_000, 256, 1
    v, f, c = bumpy_sphere(n_faces)
    cams = orbit_cameras(N_VIEWS, 2.2, res, res, fov_deg=35.0)
    r = MeshRenderer(cams, RenderConfig(spp=spp))
    r.set_mesh(v, f, c)
    g = grads_for(res)
    w_rgb = {"rgb": g["rgb"]}
    dp = direct_projective_setup(r, v, f, c)
    dp_integ = direct_projective_integrator(r.mi, spp)
    # warm-up both
    time_ours(r, g, 0)
    for view in range(N_VIEWS):
        direct_projective_grads(r, dp, dp_integ, view, g["rgb"], 0)
        primal_cast_time(r, view, spp, 0)
    reps = 3 if quick else 6
    ours, cast, dps, ratios, speedups = [], [], [], [], []
    for i in range(reps):
        t_cast = np.mean([primal_cast_time(r, vw, spp, 1 + i) for vw in range(N_VIEWS)])
        t_ours = time_ours(r, g, 1 + i)
        t_dp = np.mean(
            [
                direct_projective_grads(r, dp, dp_integ, vw, g["rgb"], 1 + i)[0]
                for vw in range(N_VIEWS)
            ]
        )
        t_ours_rgb = time_ours(r, w_rgb, 1 + i)
        cast.append(t_cast)
        ours.append(t_ours)
        dps.append(t_dp)
        ratios.append(t_ours / t_cast)
        speedups.append(t_dp / t_ours_rgb)
    # kernel launches per view (all channels)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    dr.kernel_history()
    time_ours(r, g, 99)
    kernels, _ = count_new_kernels(dr.kernel_history())
    dr.set_flag(dr.JitFlag.KernelHistory, False)
    yy, xx = np.mgrid[0:res, 0:res]
    ramp = (xx + 0.5 * yy) / res
    w_smooth = np.stack([ramp, 1 - ramp, ramp**2], -1).astype(np.float32)
    r_agree = MeshRenderer(cams, RenderConfig(spp=4, spp_silhouette=16))
    r_agree.set_mesh(v, f, c)
    agreement = gradient_agreement(r_agree, dp, v, w_smooth, seeds=4 if quick else 8, spp=4)
    if not quick:  # finite-difference reference of the scale direction
        agreement["directional"]["scale"]["finite_difference"] = finite_difference_scale(
            r_agree, v, f, c, w_smooth
        )
    return {
        "point": {"faces": int(len(f)), "resolution": res, "spp": spp},
        "primal_cast_s": float(np.median(cast)),
        "ours_fwd_bwd_s": float(np.median(ours)),
        "direct_projective_fwd_bwd_s": float(np.median(dps)),
        "ratio_vs_primal_cast": float(np.median(ratios)),
        "speedup_vs_direct_projective": float(np.median(speedups)),
        "speedup_note": "direct_projective renders rgb only; compared with ours on rgb only",
        "kernels_per_view": kernels / N_VIEWS,
        "gradient_agreement": agreement,
    }


def gradient_agreement(r: MeshRenderer, dp, v, w_rgb, seeds: int, spp: int) -> dict:
    """Mean gradients of sum(w * rgb) (smooth weights) over seeds, ours (spp_silhouette
    16 per pixel of silhouette length) vs direct_projective (sppp = spp per image pixel),
    view 0, both at ``spp`` interior samples."""
    dp_integ = direct_projective_integrator(r.mi, spp)
    ours_v, ours_c, dp_v, dp_c = 0.0, 0.0, 0.0, 0.0
    dirs = {
        "tx": np.tile([1.0, 0, 0], (len(v), 1)),
        "ty": np.tile([0, 1.0, 0], (len(v), 1)),
        "tz": np.tile([0, 0, 1.0], (len(v), 1)),
        "scale": v,
    }
    per = {k: ([], []) for k in dirs}
    for s in range(seeds):
        r.render(0, channels=("rgb",), spp=spp, seed=100 + s)
        r.backward(0, {"rgb": w_rgb}, seed=100 + s)
        gv, gc = r.gradients()
        _, hv, hc = direct_projective_grads(r, dp, dp_integ, 0, w_rgb, 100 + s)
        ours_v, ours_c, dp_v, dp_c = ours_v + gv, ours_c + gc, dp_v + hv, dp_c + hc
        for k, d in dirs.items():
            per[k][0].append(float((gv * d).sum()))
            per[k][1].append(float((hv * d).sum()))

    def cos(a, b):
        return float((a * b).sum() / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-30))

    out = {"seeds": seeds, "spp": spp, "directional": {}}
    for k, (a, b) in per.items():
        out["directional"][k] = {
            "ours": float(np.mean(a)),
            "ours_stderr": float(np.std(a) / np.sqrt(seeds)),
            "direct_projective": float(np.mean(b)),
            "direct_projective_stderr": float(np.std(b) / np.sqrt(seeds)),
        }
    out["cosine_dC"] = cos(ours_c, dp_c)
    out["cosine_dV"] = cos(ours_v, dp_v)
    return out


def finite_difference_scale(r: MeshRenderer, v, f, c, w_rgb, h=2e-3, spp=256) -> float:
    """Central difference of sum(w * rgb) (view 0) along v -> (1 + t) v, same seed."""
    vals = []
    for sgn in (1.0, -1.0):
        r.set_mesh(v * (1 + sgn * h), f, c, requires_grad=False)
        vals.append(float((r.render(0, channels=("rgb",), spp=spp, seed=7)["rgb"] * w_rgb).sum()))
    r.set_mesh(v, f, c)
    return (vals[0] - vals[1]) / (2 * h)


def size_groups(n_faces: int, growth: float, span: int = 12) -> list[list[int]]:
    """``bumpy_sphere`` n_lat values near ``n_faces`` grouped by their capacity buckets.

    Members of one group have the same (vertex, face, silhouette edge) bucket indices, so
    with padding they share every buffer size; only groups of two or more are returned.
    """
    n_lat0 = int(round(np.sqrt(n_faces / 4.0)))
    groups: dict[tuple, list[int]] = {}
    for n in range(max(4, n_lat0 - span), n_lat0 + span + 1):
        n_f = 4 * n * (n - 1)
        n_v = 2 * n * (n - 1) + 2
        key = (
            bucket_index(n_v + 1, growth),
            bucket_index(n_f, growth),
            bucket_index(n_f * 3 // 2, growth),
        )
        groups.setdefault(key, []).append(n)
    return [g for g in groups.values() if len(g) >= 2]


def faces_of(n_lat: int) -> int:
    return 4 * n_lat * (n_lat - 1)


def steady_state(
    n_faces: int, res: int, growth: float, iters: int = 100, changes: int = 20
) -> dict:
    """Kernels compiled on mesh sizes not seen during the warm-up.

    The warm-up and the measurement visit the same sequence of capacity buckets (so the
    bucket hysteresis gives the same capacities), the warm-up with the first size of each
    bucket group and the measurement with the other sizes of the same groups. With working
    padding nothing compiles; with ``growth == 1`` (no padding) every size change does.
    """
    import drjit as dr

    rng = np.random.default_rng(0)
    groups = size_groups(n_faces, RenderConfig().capacity_growth)
    schedule = [int(i) for i in rng.integers(0, len(groups), changes)]
    cams = orbit_cameras(N_VIEWS, 2.2, res, res, fov_deg=35.0)
    r = MeshRenderer(cams, RenderConfig(spp=1, capacity_growth=growth))
    g = grads_for(res)

    def iteration(mesh, it):
        v, f, c = mesh
        r.set_mesh(v * (1 + 1e-3 * np.sin(it)), f, c)
        view = it % N_VIEWS
        r.render(view, seed=it)
        r.backward(view, g, seed=it)
        r.gradients()

    def run(pick) -> tuple[set[int], set[tuple]]:
        seen, caps, every = set(), set(), iters // changes
        for it in range(iters):
            if it % every == 0:
                members = groups[schedule[it // every]]
                n_lat = pick(members)
                mesh = bumpy_sphere(faces_of(n_lat), n_lat)
                seen.add(len(mesh[1]))
            iteration(mesh, it)
            sc = r.scene
            caps.add((sc.vertex_capacity, sc.face_capacity, sc.edge_capacity))
        return seen, caps

    # Two warm-up passes: the second starts from the capacities the first leaves (bucket
    # hysteresis), which is where the measurement starts too.
    warm, warm_caps = run(lambda m: m[0])
    warm2, warm_caps2 = run(lambda m: m[0])
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    dr.kernel_history()
    measured, caps = run(lambda m: int(rng.choice(m[1:])))
    total, new = count_new_kernels(dr.kernel_history())
    dr.set_flag(dr.JitFlag.KernelHistory, False)
    return {
        "steady_state_compiles_unseen_sizes": new,
        "kernels_launched": total,
        "iterations": iters,
        "size_changes": changes,
        "capacity_growth": growth,
        "warmup_face_counts": sorted(warm),
        "measured_face_counts": sorted(measured),
        "capacities_unseen_in_warmup": len(caps - warm_caps - warm_caps2),
        "faces": n_faces,
        "resolution": res,
    }


# ------------------------------------------------------------------ --quality (issue 12)
#: (faces, resolution) of the --quality rows; the first is the headline row.
QUALITY_POINTS = ((100_000, 256), (10_000, 256), (100_000, 512))
#: Reference: QUALITY_REF_CALLS direct_projective calls at QUALITY_REF_SPP (sppc = sppp)
#: each, averaged (64 spp in all; several calls keep the memory of one call small).
QUALITY_REF_SPP, QUALITY_REF_CALLS = 16, 4
QUALITY_TRIALS = 3


def cosine(a: np.ndarray, b: np.ndarray) -> float:
    """Cosine of two gradient arrays (flattened)."""
    return float((a * b).sum() / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-30))


def quality_scene(n_faces: int):
    """(GT mesh, current mesh): the current one is the GT with a low-frequency radial
    displacement (about 2 % of the radius) and shifted colours."""
    v, f, c = bumpy_sphere(n_faces)
    x, y, z = v.T
    bump = 1.0 + 0.02 * np.sin(3 * x + 1) * np.cos(2 * y - 0.5) + 0.01 * np.sin(4 * z)
    c_cur = np.clip(0.8 * c + 0.1 * np.sin(3 * v[:, [1, 2, 0]]) + 0.1, 0.0, 1.0)
    return (v, f, c), (v * bump[:, None], f, c_cur)


def quality_weights(r: MeshRenderer, gt, cur, spp: int = 64) -> np.ndarray:
    """(H, W, 3) image gradient of an L1 loss, sign(I - T), frozen at a 64-spp render of
    the current mesh I and of the GT T (view 0), so both integrators get the same loss."""
    r.set_mesh(*gt, requires_grad=False)
    target = r.render(0, channels=("rgb",), spp=spp, seed=11)["rgb"]
    r.set_mesh(*cur)
    img = r.render(0, channels=("rgb",), spp=spp, seed=12)["rgb"]
    diff = img - target
    return np.where(np.abs(diff) > 1e-4, np.sign(diff), 0.0).astype(np.float32)


def ours_call(r: MeshRenderer, w: np.ndarray, seed: int) -> tuple[float, np.ndarray, np.ndarray]:
    """One forward+backward of ours on view 0 (rgb only); (seconds, dV, dC)."""
    t0 = time.perf_counter()
    r.render(0, channels=("rgb",), seed=seed)
    r.backward(0, {"rgb": w}, seed=seed)
    gv, gc = r.gradients()
    return time.perf_counter() - t0, gv.astype(np.float64), gc.astype(np.float64)


def dp_reference(r: MeshRenderer, cur, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """direct_projective gradient at QUALITY_REF_SPP x QUALITY_REF_CALLS spp, sppi = 0."""
    dp = direct_projective_setup(r, *cur)
    integ = direct_projective_integrator(r.mi, QUALITY_REF_SPP)
    gv, gc = 0.0, 0.0
    for k in range(QUALITY_REF_CALLS):
        _, hv, hc = direct_projective_grads(r, dp, integ, 0, w, 1000 + k)
        gv, gc = gv + hv, gc + hc
    return gv / QUALITY_REF_CALLS, gc / QUALITY_REF_CALLS


def quality_point(n_faces: int, res: int, cfg: RenderConfig) -> dict:
    """Cosines to the reference, one call and equal time, ours (``cfg``) vs
    direct_projective (sppc = sppp = 1, sppi = 0, rendered with spp = 0)."""
    gt, cur = quality_scene(n_faces)
    cams = orbit_cameras(1, 2.2, res, res, fov_deg=35.0)
    r = MeshRenderer(cams, cfg)
    w = quality_weights(r, gt, cur)
    ref_v, ref_c = dp_reference(r, cur, w)
    dp = direct_projective_setup(r, *cur)
    integ = direct_projective_integrator(r.mi, 1)
    direct_projective_grads(r, dp, integ, 0, w, 0)  # warm-up: compiles
    ours_call(r, w, 0)
    t_dp, t_ours = [], []
    for i in range(3):  # interleaved, so that both see the same machine load
        t_dp.append(direct_projective_grads(r, dp, integ, 0, w, 1 + i)[0])
        t_ours += [ours_call(r, w, 1 + 3 * i + k)[0] for k in range(3)]
    t_dp_s, t_ours_s = float(np.median(t_dp)), float(np.median(t_ours))
    n_calls = max(1, int(t_dp_s // t_ours_s))
    rows = {k: [] for k in ("pos_dp", "col_dp", "pos_ours", "col_ours", "pos_1", "col_1")}
    for trial in range(QUALITY_TRIALS):
        _, hv, hc = direct_projective_grads(r, dp, integ, 0, w, 100 + trial)
        rows["pos_dp"].append(cosine(hv, ref_v))
        rows["col_dp"].append(cosine(hc, ref_c))
        calls = [ours_call(r, w, 100 + trial * n_calls + k) for k in range(n_calls)]
        rows["pos_1"].append(cosine(calls[0][1], ref_v))
        rows["col_1"].append(cosine(calls[0][2], ref_c))
        rows["pos_ours"].append(cosine(sum(c[1] for c in calls), ref_v))
        rows["col_ours"].append(cosine(sum(c[2] for c in calls), ref_c))
    mean = {k: float(np.mean(x)) for k, x in rows.items()}
    return {
        "faces": int(len(cur[1])),
        "resolution": res,
        "ours_samples": {
            "spp": cfg.spp,
            "spp_silhouette_per_px_length": cfg.spp_silhouette,
            "silhouette_sampling": cfg.silhouette_sampling,
        },
        "dp_samples": {"sppc": 1, "sppp": 1, "sppi": 0},
        "reference": {
            "integrator": "direct_projective",
            "sppc": QUALITY_REF_SPP * QUALITY_REF_CALLS,
            "sppp": QUALITY_REF_SPP * QUALITY_REF_CALLS,
            "sppi": 0,
            "calls": QUALITY_REF_CALLS,
        },
        "ours_call_s": t_ours_s,
        "dp_call_s": t_dp_s,
        "ours_calls_equal_time": n_calls,
        "trials": QUALITY_TRIALS,
        "pos_cos_one_call_ours": mean["pos_1"],
        "col_cos_one_call_ours": mean["col_1"],
        "pos_cos_equal_time_ours": mean["pos_ours"],
        "pos_cos_equal_time_dp": mean["pos_dp"],
        "col_cos_equal_time_ours": mean["col_ours"],
        "col_cos_equal_time_dp": mean["col_dp"],
    }


def quality_section(cfg: RenderConfig, points=QUALITY_POINTS) -> dict:
    """--quality: gradient cosines at equal wall time; the first point's keys go top level."""
    out: dict = {"quality": []}
    for n_faces, res in points:
        pt = quality_point(n_faces, res, cfg)
        out["quality"].append(pt)
        print(
            f"quality {pt['faces']:>6} faces {res}^2: ours {pt['ours_call_s'] * 1e3:.0f} ms x "
            f"{pt['ours_calls_equal_time']} vs dp {pt['dp_call_s'] * 1e3:.0f} ms; pos cos "
            f"{pt['pos_cos_equal_time_ours']:.4f} vs {pt['pos_cos_equal_time_dp']:.4f} "
            f"(one call {pt['pos_cos_one_call_ours']:.4f}); col cos "
            f"{pt['col_cos_equal_time_ours']:.4f} vs {pt['col_cos_equal_time_dp']:.4f}",
            flush=True,
        )
    for k in (
        "pos_cos_equal_time_ours",
        "pos_cos_equal_time_dp",
        "col_cos_equal_time_ours",
        "col_cos_equal_time_dp",
    ):
        out[k] = out["quality"][0][k]
    return out


def add_quality_args(ap: argparse.ArgumentParser) -> None:
    ap.add_argument(
        "--quality", action="store_true", help="only the gradient-quality section (issue 12)"
    )
    d = RenderConfig()
    ap.add_argument(
        "--spp-silhouette",
        type=int,
        default=d.spp_silhouette,
        help=f"--quality: ours' RenderConfig.spp_silhouette ({d.spp_silhouette})",
    )
    ap.add_argument("--spp", type=int, default=d.spp, help=f"--quality: ours' spp ({d.spp})")
    ap.add_argument(
        "--silhouette-sampling",
        default=d.silhouette_sampling,
        help=f"--quality: ours' RenderConfig.silhouette_sampling ({d.silhouette_sampling})",
    )


def run_quality(args) -> int:
    t0 = time.perf_counter()
    cfg = RenderConfig(
        spp=args.spp,
        spp_silhouette=args.spp_silhouette,
        silhouette_sampling=args.silhouette_sampling,
    )
    res = quality_section(cfg)
    res["wall_s"] = time.perf_counter() - t0
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="only the 100k / 256^2 point")
    ap.add_argument("--json", metavar="PATH", help="write the results as JSON")
    ap.add_argument("--iters", type=int, default=3, help="timed iterations per grid point")
    ap.add_argument(
        "--capacity-growth",
        type=float,
        default=RenderConfig().capacity_growth,
        help="bucket growth of the steady-state run; 1.0 disables padding (shows the count fail)",
    )
    ap.add_argument("--point", metavar="F,RES,SPP", help=argparse.SUPPRESS)  # child process
    add_quality_args(ap)
    args = ap.parse_args(argv)
    if args.quality:
        return run_quality(args)
    if args.point:
        nf, rs, sp = (int(x) for x in args.point.split(","))
        print(json.dumps(bench_point(nf, rs, sp, args.iters)))
        return 0

    import os

    res: dict = {"cpu_count": os.cpu_count(), "views_per_update": N_VIEWS}
    t0 = time.perf_counter()
    res.update(key_point(args.quick))
    print(
        f"100k/256^2/1spp: ours {res['ours_fwd_bwd_s'] * 1e3:.1f} ms, primal cast "
        f"{res['primal_cast_s'] * 1e3:.1f} ms -> ratio {res['ratio_vs_primal_cast']:.2f}; "
        f"direct_projective {res['direct_projective_fwd_bwd_s'] * 1e3:.1f} ms -> speedup "
        f"{res['speedup_vs_direct_projective']:.2f}",
        flush=True,
    )
    res.update(
        steady_state(
            10_000 if args.quick else 100_000, 128 if args.quick else 256, args.capacity_growth
        )
    )
    print(
        f"steady-state compiles on unseen sizes (capacity growth {args.capacity_growth}): "
        f"{res['steady_state_compiles_unseen_sizes']}",
        flush=True,
    )
    grid = [(100_000, 256, 1)]
    if not args.quick:
        grid = [
            (nf, rs, sp) for nf in (10_000, 100_000, 500_000) for rs in (256, 512) for sp in (1, 4)
        ]
    res["grid"] = []
    for nf, rs, sp in grid:
        pt = bench_point_subprocess(nf, rs, sp, args.iters)
        res["grid"].append(pt)
        print(
            f"{nf:>7} faces {rs}^2 {sp} spp: {pt['per_view_fwd_bwd_s'] * 1e3:8.1f} ms/view "
            f"({pt['kernels_per_view']:.0f} kernels/view), set_mesh {pt['set_mesh_s']:.2f} s, "
            f"peak RSS {pt['peak_rss_mb']:.0f} MB (+{pt['peak_rss_delta_mb']:.0f} MB over "
            "the loaded backend)",
            flush=True,
        )
    res["wall_s"] = time.perf_counter() - t0
    print(f"{res['wall_s']:.0f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
