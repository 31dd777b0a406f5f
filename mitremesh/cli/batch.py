"""``mitremesh batch``: run the refine (+ eval) jobs of a TOML manifest in parallel.

Examples::

    mitremesh batch jobs.toml                  # 2 local processes at a time
    mitremesh batch jobs.toml --jobs 4
    mitremesh batch jobs.toml --ray auto       # on a running Ray cluster (pip install ray)
    mitremesh batch jobs.toml --ray local      # start a local Ray instance for the run

Finished jobs are skipped, interrupted ones resume from their checkpoint; the status of
every job is written to ``batch.json`` next to the manifest (see
:mod:`mitremesh.evaluate.batch` for the manifest format).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

NAME = "batch"
HELP = "run many refine (+ eval) jobs from a TOML manifest (local processes or Ray)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("manifest", type=Path, help="TOML manifest with [[job]] tables")
    p.add_argument(
        "--jobs",
        type=int,
        default=max(1, min(2, os.cpu_count() or 1)),
        help="local jobs in parallel (default: 2, or 1 on one core)",
    )
    p.add_argument("--ray", metavar="ADDRESS", help="run on Ray: 'local', 'auto' or ray://...")
    p.add_argument("--cpus-per-job", type=float, default=1.0, help="Ray CPUs per job (1)")
    p.add_argument("--summary", type=Path, help="status file (default: MANIFEST dir/batch.json)")
    p.add_argument(
        "--list",
        action="store_true",
        help="show each job's state (finished, eval, resume, restart, todo); run none",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    from ..evaluate.batch import job_state, load_manifest, run_batch

    jobs = load_manifest(args.manifest)
    if args.list:
        for job in jobs:
            print(f"{job.name:24s} {job_state(job):9s} {job.out}")
        return 0
    summary = args.summary or args.manifest.parent / "batch.json"
    results = run_batch(
        jobs,
        workers=args.jobs,
        ray_address=args.ray,
        cpus_per_job=args.cpus_per_job,
        summary_path=summary,
        progress=not args.quiet,
    )
    for r in results:
        line = {k: r[k] for k in ("cd_init", "cd_refined", "psnr_refined") if k in r}
        print(f"{r['name']:24s} {r['status']:8s} {json.dumps(line)}")
    failed = [r for r in results if r["status"] == "failed"]
    print(f"wrote {summary}; {len(results) - len(failed)} of {len(results)} jobs ok")
    for r in failed:
        if r.get("stage") == "lock":  # another process runs this job: bad input, not a bug
            print(f"mitremesh batch: error: {r['error']}", file=sys.stderr)
    if failed and all(r.get("stage") == "lock" for r in failed):
        return 2
    return 1 if failed else 0
