"""Batch runs: many refine (+ eval) jobs from a TOML manifest, in parallel (layer 8).

Manifest (paths relative to the manifest's folder)::

    out = "runs"                 # job outputs go to OUT/<name>/ (default: manifest folder)
    preset = "fast"              # defaults for every job (each key below can be per job)
    eval = true
    [overrides]                  # RefineConfig fields for every job (dotted or nested)
    iterations = 40

    [[job]]
    name = "band"
    capture = "scenes/band"
    mesh = "scenes/band/init.ply"
    gt = "scenes/band/gt.ply"    # optional: Chamfer in stats.json and in the evaluation
    args = ["--no-telc"]         # extra `mitremesh refine` flags
    eval_args = ["--spp", "2"]   # extra `mitremesh eval` flags
    [job.overrides]
    "loss.w_geo" = 0.0

Each job writes ``OUT/<name>/job_config.toml`` (preset or ``config`` file + overrides) and
runs ``mitremesh refine`` and then ``mitremesh eval`` (into ``OUT/<name>/eval``) as child
processes, logging to ``OUT/<name>/job.log``. A job is *finished* when its ``stats.json``
holds a summary for the configured number of steps (and, with eval, ``eval/metrics.json``
exists) and its ``job.json`` records the same settings: re-running the manifest skips it.
An unfinished job with a checkpoint of the same settings continues from it
(``--resume``; raising ``iterations`` continues a finished run); changed settings start
the job over. Jobs run in a local thread pool of child processes, or as Ray tasks
(:func:`run_batch` with ``ray_address``; the ``ray`` extra), which run the same
:func:`run_job` on the cluster's workers; paths must then be visible to every worker.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

from .. import config as config_mod
from ..atomic import write_text_atomic
from ..config import ConfigError, RefineConfig
from ..extras import require_extra
from ..lock import FolderLocked, folder_lock

log = logging.getLogger(__name__)

JOB_KEYS = {"name", "capture", "mesh", "gt", "preset", "config", "overrides", "args"}
JOB_KEYS |= {"eval", "eval_args"}
TOP_KEYS = {"out", "job", "preset", "config", "overrides", "args", "eval", "eval_args"}
JOB_CONFIG = "job_config.toml"
JOB_SPEC = "job.json"
SUMMARY = "batch.json"
_PKG_ROOT = str(Path(__file__).resolve().parents[2])


@dataclass
class Job:
    """One scene: refine ``mesh`` against ``capture`` into ``out`` (+ evaluate it)."""

    name: str
    capture: str
    mesh: str
    out: str
    gt: str | None = None
    preset: str = "synthetic"
    config: str | None = None
    overrides: dict = field(default_factory=dict)
    args: list[str] = field(default_factory=list)
    eval: bool = True
    eval_args: list[str] = field(default_factory=list)


def _nest(flat: dict, where: str) -> dict:
    """``{"loss.w_geo": 0, "remesh": {"flip_every": 0}}`` -> nested tables."""
    out: dict = {}
    for key, value in flat.items():
        parts = str(key).split(".")
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"{where}: override {key!r} conflicts with another key")
        if isinstance(value, dict):
            value = _nest(value, where)
            node.setdefault(parts[-1], {})
            _merge(node[parts[-1]], value)
        else:
            node[parts[-1]] = value
    return out


def _merge(base: dict, extra: dict) -> dict:
    for k, v in extra.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            _merge(base[k], v)
        else:
            base[k] = v
    return base


def job_config(job: Job) -> RefineConfig:
    """The job's RefineConfig: ``config`` file or ``preset``, then ``overrides``."""
    where = f"job {job.name!r}"
    cfg = config_mod.load(RefineConfig, job.config) if job.config else config_mod.preset(job.preset)
    data = _merge(config_mod.to_dict(cfg), _nest(job.overrides, where))
    return config_mod.from_dict(RefineConfig, data, f"{where} overrides")


def load_manifest(path: str | os.PathLike) -> list[Job]:
    """Parse a batch manifest (see the module doc); relative paths become absolute."""
    tomllib = config_mod.tomllib

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "manifest not found", str(path))
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: invalid TOML: {e}") from None
    unknown = set(data) - TOP_KEYS
    if unknown:
        raise ConfigError(
            f"{path}: unknown top-level key(s) {sorted(unknown)}; known: {sorted(TOP_KEYS)}"
        )
    root = path.parent.resolve()
    out_root = (root / data.get("out", ".")).resolve()
    entries = data.get("job")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{path}: expected at least one [[job]] table")
    defaults = {k: data[k] for k in ("preset", "config", "args", "eval", "eval_args") if k in data}
    jobs, names = [], set()
    for i, entry in enumerate(entries):
        where = f"{path}: job[{i}]"
        bad = set(entry) - JOB_KEYS
        if bad:
            raise ConfigError(f"{where}: unknown key(s) {sorted(bad)}; known: {sorted(JOB_KEYS)}")
        for key in ("name", "capture", "mesh"):
            if not isinstance(entry.get(key), str) or not entry[key]:
                raise ConfigError(f"{where}: needs a string {key!r}")
        name = entry["name"]
        if "/" in name or name in (".", "..") or name in names:
            raise ConfigError(f"{where}: name {name!r} must be unique and contain no '/'")
        names.add(name)
        merged = {**defaults, **entry}
        overrides = _merge(
            _nest(data.get("overrides", {}), where), _nest(entry.get("overrides", {}), where)
        )

        def resolve(p):
            return str((root / p).resolve()) if p else None

        job = Job(
            name=name,
            capture=resolve(entry["capture"]),
            mesh=resolve(entry["mesh"]),
            out=str(out_root / name),
            gt=resolve(entry.get("gt")),
            preset=merged.get("preset", "synthetic"),
            config=resolve(merged.get("config")),
            overrides=overrides,
            args=[str(a) for a in merged.get("args", [])],
            eval=bool(merged.get("eval", True)),
            eval_args=[str(a) for a in merged.get("eval_args", [])],
        )
        job_config(job)  # fail early on a bad preset, config file or override
        jobs.append(job)
    return jobs


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _spec(job: Job, cfg: RefineConfig) -> dict:
    """What decides a job's result apart from its step count (kept in ``job.json``)."""
    c = config_mod.to_dict(cfg)
    c.pop("iterations")
    spec = {"config": c, "args": list(job.args), "capture": job.capture, "mesh": job.mesh}
    return json.loads(json.dumps({**spec, "gt": job.gt}))  # tuples -> lists, as stored


def spec_changed(job: Job, cfg: RefineConfig | None = None) -> bool:
    """True when ``job.json`` records other settings than the job's (a stale output)."""
    saved = _read_json(Path(job.out) / JOB_SPEC)
    return saved is not None and saved != _spec(job, cfg or job_config(job))


def _refined(out: Path, iterations: int) -> bool:
    stats = _read_json(out / "stats.json")
    if not stats or "summary" not in stats or not (out / "refined.ply").is_file():
        return False
    return len(stats.get("steps", [])) == iterations


def is_finished(job: Job, cfg: RefineConfig | None = None) -> bool:
    """True when the job's outputs are complete and were made with its settings.

    Complete: ``stats.json`` holds a summary of ``iterations`` steps, ``refined.ply``
    exists and, with eval, so does ``eval/metrics.json``. Outputs whose ``job.json``
    records other settings (config, flags, inputs) are not finished; outputs without a
    ``job.json`` (made outside a batch) are taken as they are.
    """
    cfg = cfg or job_config(job)
    out = Path(job.out)
    if spec_changed(job, cfg) or not _refined(out, cfg.iterations):
        return False
    if job.eval:
        metrics = _read_json(out / "eval" / "metrics.json")
        return bool(metrics) and "render" in metrics
    return True


def refine_command(job: Job, resume: bool) -> list[str]:
    cmd = [sys.executable, "-m", "mitremesh", "refine", "--capture", job.capture]
    cmd += ["--mesh", job.mesh, "--out", job.out, "--config", str(Path(job.out) / JOB_CONFIG)]
    cmd += ["--quiet"] + (["--gt", job.gt] if job.gt else []) + (["--resume"] if resume else [])
    return cmd + list(job.args)


def eval_command(job: Job) -> list[str]:
    out = Path(job.out)
    cmd = [sys.executable, "-m", "mitremesh", "eval", "--capture", job.capture]
    cmd += ["--mesh", str(out / "refined.ply"), "--out", str(out / "eval"), "--init", job.mesh]
    cmd += ["--stats", str(out / "stats.json")] + (["--gt", job.gt] if job.gt else [])
    return cmd + list(job.eval_args)


def _run(cmd: list[str], log_path: Path, env: dict) -> int:
    env = dict(env)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (_PKG_ROOT, env.get("PYTHONPATH")) if p)
    with open(log_path, "a") as fh:
        fh.write(f"$ {' '.join(cmd)}\n")
        fh.flush()
        return subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env).returncode


def _tail(path: Path, lines: int = 8) -> str:
    try:
        return "\n".join(path.read_text().splitlines()[-lines:])
    except OSError:
        return ""


def _failed(status: dict, stage: str, rc: int, log_path: Path) -> dict:
    """The status of a job whose ``stage`` exited with ``rc`` (``error``: the log's tail)."""
    return {**status, "status": "failed", "stage": stage, "rc": rc, "error": _tail(log_path)}


def job_state(job: Job, cfg: RefineConfig | None = None) -> str:
    """What running the job will do now.

    Returns:
        ``finished`` (skipped), ``eval`` (refined; only the evaluation runs), ``resume``
        (continues from its checkpoint), ``restart`` (settings changed since the outputs
        were made: starts over; a checkpoint of other settings is never continued) or
        ``todo`` (nothing there yet).
    """
    cfg = cfg or job_config(job)
    if is_finished(job, cfg):
        return "finished"
    out = Path(job.out)
    if spec_changed(job, cfg):
        return "restart"
    if _refined(out, cfg.iterations):
        return "eval"
    return "resume" if (out / "checkpoint.npz").is_file() else "todo"


def run_job(job: Job | dict) -> dict:
    """Run one job (skipping it when finished); returns a JSON-ready status dict.

    Status ``skipped`` (already finished), ``done`` or ``failed`` (with ``error``, the
    tail of ``job.log``; stage ``lock`` when another process is running the job: its
    folder is locked for the job, :func:`mitremesh.lock.folder_lock`, and the job's
    ``refine`` inherits the lock). This is also the function Ray workers execute.
    """
    job = Job(**job) if isinstance(job, dict) else job
    status = {"name": job.name, "out": job.out, "pid": os.getpid()}
    cfg = job_config(job)
    try:
        with folder_lock(job.out, flag=f"job {job.name!r}: out") as lock:
            return _run_locked(job, cfg, status, lock.env)
    except FolderLocked as e:
        return {**status, "status": "failed", "stage": "lock", "rc": 2, "error": str(e)}


def _run_locked(job: Job, cfg: RefineConfig, status: dict, env: dict) -> dict:
    """:func:`run_job` while it holds the job folder's lock (``env`` passes it on)."""
    t0 = time.perf_counter()
    out = Path(job.out)
    state = job_state(job, cfg)
    if state == "finished":
        return {**status, "status": "skipped", **_summary(job)}
    log_path = out / "job.log"
    if state == "restart":
        log.info("job %s: settings changed since the last run; starting over", job.name)
    if state != "eval":
        config_mod.save(cfg, out / JOB_CONFIG)
        write_text_atomic(out / JOB_SPEC, json.dumps(_spec(job, cfg), indent=1))
        resume = state == "resume"
        status["resumed"] = resume
        rc = _run(refine_command(job, resume), log_path, env)
        if rc != 0:
            return _failed(status, "refine", rc, log_path)
    if job.eval:
        rc = _run(eval_command(job), log_path, env)
        if rc != 0:
            return _failed(status, "eval", rc, log_path)
    return {**status, "status": "done", "seconds": time.perf_counter() - t0, **_summary(job)}


def _summary(job: Job) -> dict:
    """Headline numbers of a finished job (from stats.json and eval/metrics.json)."""
    out = Path(job.out)
    s = (_read_json(out / "stats.json") or {}).get("summary", {})
    keep = ("vertices_init", "vertices", "cd_init", "cd_refined", "psnr_masked_init")
    keep += ("psnr_masked_refined", "psnr_init", "psnr_refined", "ssim_init", "ssim_refined")
    res = {k: s[k] for k in keep + ("seconds",) if k in s}
    m = _read_json(out / "eval" / "metrics.json") if job.eval else None
    if m:
        r = m["render"]["evaluated"]
        res["eval"] = {k: r[k] for k in ("psnr", "ssim", "psnr_masked", "ssim_masked") if k in r}
    return res


def run_batch(
    jobs: list[Job],
    workers: int = 1,
    ray_address: str | None = None,
    cpus_per_job: float = 1.0,
    summary_path: str | os.PathLike | None = None,
    progress: bool = True,
) -> list[dict]:
    """Run ``jobs`` and return their status dicts (in job order).

    Args:
        jobs: from :func:`load_manifest`.
        workers: local jobs in flight at once (ignored with Ray).
        ray_address: run on Ray: ``"local"`` starts a local instance, anything else is
            passed to ``ray.init(address=...)`` (``"auto"``, ``"ray://host:10001"``); an
            already initialized Ray session is used as it is.
        cpus_per_job: Ray CPUs reserved per task.
        summary_path: where to keep ``batch.json`` (updated as jobs finish).
        progress: tqdm bar over finished jobs.
    """
    from tqdm import tqdm

    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if ray_address is not None:
        require_extra("ray", "--ray")
    results: dict[int, dict] = {}
    bar = tqdm(total=len(jobs), disable=not progress, desc="batch", unit="job")

    def record(i: int, res: dict) -> None:
        results[i] = res
        bar.update(1)
        bar.set_postfix_str(f"{res['name']}: {res['status']}")
        if res["status"] == "failed":
            log.error("job %s failed in %s:\n%s", res["name"], res.get("stage"), res.get("error"))
        if summary_path is not None:
            done = [results[k] for k in sorted(results)]
            write_text_atomic(summary_path, json.dumps({"jobs": done}, indent=1))

    try:
        if ray_address is not None:
            _run_ray(jobs, ray_address, cpus_per_job, record)
        else:
            with ThreadPoolExecutor(max_workers=workers) as pool:
                futures = {pool.submit(run_job, job): i for i, job in enumerate(jobs)}
                for fut in as_completed(futures):
                    record(futures[fut], fut.result())
    finally:
        bar.close()
    return [results[i] for i in sorted(results)]


def _run_ray(jobs: list[Job], address: str, cpus_per_job: float, record) -> None:
    import ray

    started = False
    if not ray.is_initialized():
        ray.init(address=None if address == "local" else address, log_to_driver=False)
        started = True
    try:
        task = ray.remote(num_cpus=cpus_per_job, max_retries=0)(run_job)
        refs = {task.remote(asdict(job)): i for i, job in enumerate(jobs)}
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            record(refs[ready[0]], ray.get(ready[0]))
    finally:
        if started:
            ray.shutdown()
