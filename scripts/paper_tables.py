#!/usr/bin/env python
"""Paper-style tables from the generated scenes, on a small CPU budget.

Four tables, as Markdown (printed and written to OUT/tables.md) and JSON (OUT/tables.json):

1. **Geometry**: Chamfer distance of the initial and the refined mesh per scene.
2. **Rendering**: masked PSNR / SSIM on the held-out views, initial vs refined, per scene.
3. **Ablation** (one scene): full, w/o RGB, w/o GEO, w/o TELC, w/o remeshing, w/o flips.
4. **Edge-length limits** (one scene): vertex count vs Chamfer at three (min, max) limit
   pairs (fractions of the bounding-box diagonal). The pixel-footprint floor is switched
   off and the reference edge length starts at the pair's geometric mean, so that the
   limits alone set the resolution within a short run.

Every run is a job of :mod:`mitremesh.evaluate.batch` (child processes, ``--jobs`` at a
time, finished runs are reused: re-running the script only computes what is missing).

Usage::

    python scripts/paper_tables.py --out out/paper                # ~15 min on 2 cores
    python scripts/paper_tables.py --out out/paper --quick        # ~4 min
    python scripts/paper_tables.py --out out/paper --eval         # + HTML report per run
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from mitremesh.evaluate.batch import Job, run_batch
from mitremesh.scenegen import SceneConfig, make_scene

SCENES = ("band", "bumpy", "cup", "lit")
ABLATIONS = {
    "full": [],
    "w/o RGB": ["--no-rgb"],
    "w/o GEO": ["--no-geo"],
    "w/o TELC": ["--no-telc"],
    "w/o remesh": ["--no-remesh"],
    "w/o flips": ["--no-flips"],
}
LIMITS = ((0.008, 0.08), (0.004, 0.04), (0.002, 0.02))


def scene_dir(root: Path, name: str, views: int, res: int) -> Path:
    out = root / "scenes" / f"{name}_{views}v_{res}px"
    if not (out / "scene.json").is_file():
        print(f"generating {name} ({views} views, {res} px)", flush=True)
        make_scene(name, out, SceneConfig(views=views, resolution=res))
    return out


def build_jobs(args) -> dict[str, dict[str, Job]]:
    """Jobs by table: {"scenes": {scene: job}, "ablation": {...}, "limits": {...}}."""
    base = {"iterations": args.iterations, "checkpoint_every": 0, "seed": args.seed}
    runs = args.out / "runs"

    def job(name: str, scene: str, extra_args=(), **overrides) -> Job:
        d = scene_dir(args.out, scene, args.views, args.res)
        return Job(
            name=name,
            capture=str(d),
            mesh=str(d / "init.ply"),
            gt=str(d / "gt.ply"),
            out=str(runs / name),
            preset="synthetic",
            overrides={**base, **overrides},
            args=list(extra_args),
            eval=args.eval,
            eval_args=["--spp", "4", "--samples", "50000"],
        )

    tables: dict[str, dict[str, Job]] = {"scenes": {}, "ablation": {}, "limits": {}}
    for s in args.scenes:
        tables["scenes"][s] = job(f"{s}_full", s)
    a = args.ablation_scene
    for label, flags in ABLATIONS.items():
        slug = label.replace("w/o ", "no_").replace(" ", "_").lower()
        tables["ablation"][label] = tables["scenes"].get(a) if slug == "full" else None
        if tables["ablation"][label] is None:
            tables["ablation"][label] = job(f"{a}_{slug}", a, flags)
    for lo, hi in LIMITS:
        tables["limits"][f"{lo:g}-{hi:g}"] = job(
            f"{a}_limits_{lo:g}_{hi:g}",
            a,
            edge_limits=[lo, hi],
            min_edge_pixels=0.0,
            init_edge=(lo * hi) ** 0.5,
        )
    return tables


def _summary(job: Job) -> dict:
    s = json.loads((Path(job.out) / "stats.json").read_text())["summary"]
    return s


def markdown(title: str, cols: list[str], rows: list[dict]) -> str:
    def cell(v):
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    lines = [f"### {title}", "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(cell(r.get(c, "")) for c in cols) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def make_tables(tables: dict[str, dict[str, Job]]) -> tuple[dict, str]:
    out: dict = {"geometry": [], "rendering": [], "ablation": [], "limits": []}
    for scene, job in tables["scenes"].items():
        s = _summary(job)
        out["geometry"].append(
            {
                "scene": scene,
                "CD initial": s["cd_init"],
                "CD refined": s["cd_refined"],
                "change %": 100.0 * (s["cd_refined"] / s["cd_init"] - 1.0),
                "V initial": s["vertices_init"],
                "V refined": s["vertices"],
                "seconds": s["seconds"],
            }
        )
        out["rendering"].append(
            {
                "scene": scene,
                "PSNR initial": s["psnr_masked_init"],
                "PSNR refined": s["psnr_masked_refined"],
                "SSIM initial": s["ssim_masked_init"],
                "SSIM refined": s["ssim_masked_refined"],
            }
        )
    for label, job in tables["ablation"].items():
        s = _summary(job)
        out["ablation"].append(
            {
                "variant": label,
                "CD": s["cd_refined"],
                "PSNR": s["psnr_masked_refined"],
                "SSIM": s["ssim_masked_refined"],
                "V": s["vertices"],
                "seconds": s["seconds"],
            }
        )
    for label, job in tables["limits"].items():
        s = _summary(job)
        lo, hi = label.split("-")
        out["limits"].append(
            {
                "min edge": float(lo),
                "max edge": float(hi),
                "V": s["vertices"],
                "CD": s["cd_refined"],
                "PSNR": s["psnr_masked_refined"],
                "seconds": s["seconds"],
            }
        )
    md = markdown(
        "Geometry: Chamfer distance (scene units)", list(out["geometry"][0]), out["geometry"]
    )
    md += "\n" + markdown(
        "Rendering: held-out views, inside the masks", list(out["rendering"][0]), out["rendering"]
    )
    md += "\n" + markdown("Ablation", list(out["ablation"][0]), out["ablation"])
    md += "\n" + markdown(
        "Edge-length limits (fractions of the diagonal)", list(out["limits"][0]), out["limits"]
    )
    return out, md


#: settings of the full and of the --quick run (an explicit option wins over both).
FULL = {"scenes": list(SCENES), "iterations": 120, "res": 64}
QUICK = {"scenes": ["band", "cup"], "iterations": 60, "res": 48}


def parse_args(argv=None) -> argparse.Namespace:
    """Command line -> settings; ``--quick`` only fills what was not given explicitly."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("out/paper"))
    p.add_argument("--scenes", nargs="+", choices=SCENES, help=f"default {FULL['scenes']}")
    p.add_argument("--ablation-scene", default="band", choices=SCENES)
    p.add_argument("--views", type=int, default=16)
    p.add_argument("--res", type=int, help=f"image size (default {FULL['res']})")
    p.add_argument("--iterations", type=int, help=f"steps (default {FULL['iterations']})")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=2, help="runs in parallel")
    p.add_argument("--eval", action="store_true", help="also write an HTML report per run")
    p.add_argument(
        "--quick",
        action="store_true",
        help="defaults 2 scenes, 60 steps, 48 px (explicit --scenes/--iterations/--res win)",
    )
    args = p.parse_args(argv)
    defaults = QUICK if args.quick else FULL
    for key, value in defaults.items():
        if getattr(args, key) is None:
            setattr(args, key, list(value) if isinstance(value, list) else value)
    if args.ablation_scene not in args.scenes:
        args.scenes.append(args.ablation_scene)
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    t0 = time.perf_counter()
    tables = build_jobs(args)
    unique = {j.name: j for t in tables.values() for j in t.values()}
    results = run_batch(
        list(unique.values()), workers=args.jobs, summary_path=args.out / "batch.json"
    )
    failed = [r for r in results if r["status"] == "failed"]
    for r in failed:
        print(f"FAILED {r['name']} ({r['stage']}):\n{r['error']}", file=sys.stderr)
    if failed:
        return 1
    data, md = make_tables(tables)
    data["settings"] = {k: str(v) for k, v in vars(args).items()}
    data["wall_seconds"] = time.perf_counter() - t0
    (args.out / "tables.json").write_text(json.dumps(data, indent=1))
    (args.out / "tables.md").write_text(md)
    print(md)
    print(f"wrote {args.out / 'tables.md'} and tables.json ({data['wall_seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
