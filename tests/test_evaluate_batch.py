"""``mitremesh batch``: manifest parsing, skip/resume of jobs, local processes and Ray."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from mitremesh.config import ConfigError
from mitremesh.evaluate import batch

MANIFEST = """
out = "runs"
preset = "fast"
eval_args = ["--spp", "2", "--samples", "4000"]
[overrides]
iterations = {iterations}
checkpoint_every = 2
"render.spp" = 2
[[job]]
name = "full"
capture = "scene"
mesh = "scene/init.ply"
gt = "scene/gt.ply"
[[job]]
name = "no_geo"
capture = "scene"
mesh = "scene/init.ply"
args = ["--no-telc"]
eval = {eval}
[job.overrides]
"loss.w_geo" = 0.0
[job.overrides.remesh]
flip_every = 0
"""


def _write(tmp_path: Path, iterations: int = 4, eval_: bool = True) -> Path:
    p = tmp_path / "jobs.toml"
    p.write_text(MANIFEST.format(iterations=iterations, eval=str(eval_).lower()))
    return p


def test_manifest_paths_defaults_and_overrides(tmp_path):
    jobs = batch.load_manifest(_write(tmp_path))
    assert [j.name for j in jobs] == ["full", "no_geo"]
    full, nogeo = jobs
    assert full.capture == str((tmp_path / "scene").resolve())
    assert full.out == str((tmp_path / "runs" / "full").resolve())
    assert full.gt.endswith("scene/gt.ply") and nogeo.gt is None
    assert full.eval_args == ["--spp", "2", "--samples", "4000"] and nogeo.args == ["--no-telc"]
    c_full, c_nogeo = batch.job_config(full), batch.job_config(nogeo)
    assert c_full.iterations == c_nogeo.iterations == 4 and c_full.render.spp == 2
    assert c_full.loss.w_geo > 0 and c_nogeo.loss.w_geo == 0.0
    assert c_nogeo.remesh.flip_every == 0 and c_full.remesh.flip_every > 0
    assert c_full.remesh_every == 10  # from the "fast" preset


@pytest.mark.parametrize(
    "text, match",
    [
        ('[[job]]\nname = "a"\ncapture = "c"\nmesh = "m"\nspeed = 1\n', "speed"),
        ('[[job]]\nname = "a"\ncapture = "c"\n', "'mesh'"),
        ('[[job]]\nname = "a"\ncapture = "c"\nmesh = "m"\n' * 2, "unique"),
        ('[[job]]\nname = "a"\ncapture = "c"\nmesh = "m"\n[job.overrides]\nitrs = 3\n', "itrs"),
        ('[[job]]\nname = "a"\ncapture = "c"\nmesh = "m"\npreset = "huge"\n', "huge"),
        ("jobs = 1\n", "unknown top-level"),
        ('out = "x"\n', r"\[\[job\]\]"),
    ],
)
def test_manifest_errors_name_the_problem(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        batch.load_manifest(p)


def _fake_finished(job: batch.Job, iterations: int) -> None:
    out = Path(job.out)
    (out / "eval").mkdir(parents=True, exist_ok=True)
    (out / "refined.ply").write_text("ply\n")
    steps = [{"step": i + 1, "total": 1.0} for i in range(iterations)]
    (out / "stats.json").write_text(json.dumps({"steps": steps, "summary": {"cd_refined": 0.1}}))
    (out / "eval" / "metrics.json").write_text(json.dumps({"render": {"evaluated": {"psnr": 30}}}))


def test_finished_jobs_are_skipped_and_bad_jobs_fail(tmp_path):
    jobs = batch.load_manifest(_write(tmp_path))
    for job in jobs:
        _fake_finished(job, 4)
    assert all(batch.is_finished(j) for j in jobs)
    res = batch.run_batch(jobs, workers=2, summary_path=tmp_path / "b.json", progress=False)
    assert [r["status"] for r in res] == ["skipped", "skipped"]
    assert res[0]["cd_refined"] == 0.1 and res[0]["eval"]["psnr"] == 30
    assert json.loads((tmp_path / "b.json").read_text())["jobs"][1]["name"] == "no_geo"
    # more iterations in the manifest: no longer finished
    assert not batch.is_finished(batch.load_manifest(_write(tmp_path, iterations=6))[0])
    # outputs recorded with other settings are stale; the same settings are finished
    spec = batch._spec(jobs[0], batch.job_config(jobs[0]))
    (Path(jobs[0].out) / "job.json").write_text(json.dumps(spec))
    assert batch.is_finished(jobs[0])
    changed = _write(tmp_path).read_text().replace('"render.spp" = 2', '"render.spp" = 3')
    (tmp_path / "jobs.toml").write_text(changed)
    stale = batch.load_manifest(tmp_path / "jobs.toml")[0]
    assert batch.spec_changed(stale) and not batch.is_finished(stale)
    # evaluation missing: not finished
    os.unlink(Path(jobs[0].out) / "eval" / "metrics.json")
    assert not batch.is_finished(jobs[0])
    # a job whose capture does not exist fails with the refine error in its status
    (tmp_path / "runs" / "full" / "stats.json").unlink()
    res = batch.run_batch(jobs[:1], progress=False)
    assert res[0]["status"] == "failed" and res[0]["stage"] == "refine"
    assert "scene" in res[0]["error"] and "not found" in res[0]["error"]


def test_list_says_what_each_job_will_do(tmp_path, capsys):
    from mitremesh.cli import main

    manifest = _write(tmp_path)
    jobs = batch.load_manifest(manifest)
    assert [batch.job_state(j) for j in jobs] == ["todo", "todo"]
    _fake_finished(jobs[0], 4)
    Path(jobs[1].out).mkdir(parents=True)
    (Path(jobs[1].out) / "checkpoint.npz").write_bytes(b"")
    assert main(["batch", str(manifest), "--list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[:2] for line in lines] == [["full", "finished"], ["no_geo", "resume"]]
    os.unlink(Path(jobs[0].out) / "eval" / "metrics.json")
    assert batch.job_state(jobs[0]) == "eval"
    spec = batch._spec(jobs[1], batch.job_config(jobs[1]))
    spec["args"] = ["--no-flips"]
    (Path(jobs[1].out) / "job.json").write_text(json.dumps(spec))
    assert batch.job_state(jobs[1]) == "restart"  # other settings: the checkpoint is not used


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory, mi):
    from mitremesh.scenegen import SceneConfig, make_scene

    root = tmp_path_factory.mktemp("batch")
    make_scene("band", root / "scene", SceneConfig(views=8, resolution=40, spp=2))
    return root


@pytest.mark.slow
def test_two_local_jobs_run_in_parallel_and_resume(scene_dir):
    from mitremesh.cli import main

    manifest = _write(scene_dir, iterations=4, eval_=False)
    assert main(["batch", str(manifest), "--jobs", "2", "--quiet"]) == 0
    status = json.loads((scene_dir / "batch.json").read_text())["jobs"]
    assert [s["status"] for s in status] == ["done", "done"]
    full, nogeo = batch.load_manifest(manifest)
    stats = json.loads((Path(full.out) / "stats.json").read_text())
    assert len(stats["steps"]) == 4 and "cd_refined" in stats["summary"]
    assert (Path(full.out) / "eval" / "report.html").is_file()
    assert not (Path(nogeo.out) / "eval").exists()  # eval = false for that job
    stamp = (Path(full.out) / "refined.ply").stat().st_mtime_ns

    # second run: nothing to do; a job whose stats are gone resumes from its checkpoint
    (Path(nogeo.out) / "stats.json").unlink()
    res = batch.run_batch(batch.load_manifest(manifest), workers=2, progress=False)
    assert [r["status"] for r in res] == ["skipped", "done"]
    assert res[1]["resumed"] is True
    assert (Path(full.out) / "refined.ply").stat().st_mtime_ns == stamp
    # more steps: the jobs continue from their final checkpoints to the new count
    more = _write(scene_dir, iterations=6, eval_=False)
    res = batch.run_batch(batch.load_manifest(more)[1:], progress=False)
    assert res[0]["status"] == "done" and res[0]["resumed"] is True
    stats = json.loads((Path(nogeo.out) / "stats.json").read_text())
    assert [s["step"] for s in stats["steps"]] == [1, 2, 3, 4, 5, 6]


@pytest.mark.slow
def test_jobs_run_as_ray_tasks(scene_dir):
    ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install ray)")
    manifest = scene_dir / "ray.toml"
    manifest.write_text(
        _write(scene_dir, iterations=2, eval_=False).read_text().replace('"runs"', '"ray_runs"')
    )
    jobs = batch.load_manifest(manifest)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        res = batch.run_batch(jobs, ray_address="local", progress=False)
        assert [r["status"] for r in res] == ["done", "done"], res
        # the tasks ran in Ray worker processes, not in this one
        assert all(r["pid"] != os.getpid() for r in res)
        assert all(batch.is_finished(j) for j in jobs)
        again = batch.run_batch(jobs, ray_address="local", progress=False)
        assert [r["status"] for r in again] == ["skipped", "skipped"]
    finally:
        ray.shutdown()
