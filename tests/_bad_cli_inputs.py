"""Bad inputs of issues #14 and #30 for ``refine``, ``relight``, ``bind`` and ``init`` (test helper).

:func:`build_cases` writes a tiny generated scene and one bad input per case into a folder
and returns, per case, the command line, the text the one-line error must contain, and the
output paths that must not exist afterwards (nothing that looks like a finished result).
``python tests/_bad_cli_inputs.py DIR`` builds the cases and runs each through the console
entry point, printing a table (the by-hand reproduction of the issue).
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class Case:
    """One bad input: ``argv`` after ``mitremesh``, ``want`` in the error line, and
    ``absent`` paths that must not exist after the run (no half-written result)."""

    argv: list[str]
    want: str
    absent: list[Path] = field(default_factory=list)

    @property
    def command(self) -> str:
        return self.argv[0]


def make_tiny_scene(root: Path) -> Path:
    """The ``band`` scene at 6 views of 32x32 pixels in ``root`` (about 2 s)."""
    from mitremesh.scenegen import SceneConfig, make_scene

    if not (root / "scene.json").is_file():
        make_scene("band", root, SceneConfig(views=6, resolution=32, spp=1, lit_spp=1))
    return root


def write_dtu(scene: Path, out: Path, zero_view: int | None = None) -> Path:
    """The NeRF ``scene`` as a DTU/NeuS folder; ``world_mat_<zero_view>`` all zeros."""
    from mitremesh.io.images import write_image, write_mask
    from mitremesh.pipeline import load_capture

    cap = load_capture(scene)
    arrays = {}
    for i, v in enumerate(cap.views):
        c = v.camera
        k = np.array([[c.fx, 0, c.cx - 0.5], [0, c.fy, c.cy - 0.5], [0, 0, 1.0]])
        wm = np.eye(4)
        wm[:3, :4] = k @ c.w2c[:3, :4]
        arrays[f"world_mat_{i}"] = np.zeros((4, 4)) if i == zero_view else wm
        arrays[f"scale_mat_{i}"] = np.eye(4)
        write_image(out / "image" / f"{i:06d}.png", v.image)
        write_mask(out / "mask" / f"{i:03d}.png", v.mask)
    np.savez(out / "cameras.npz", **arrays)
    return out


def write_empty_masks(scene: Path, out: Path) -> Path:
    """A copy of the NeRF ``scene`` whose alpha channels (the masks) are all zero."""
    import shutil

    from mitremesh.io.images import read_raw, write_image

    shutil.copytree(scene, out)
    for p in sorted((out / "images").glob("*.png")):
        rgba = read_raw(p).astype(np.float64) / 255.0
        rgba[..., 3] = 0.0
        write_image(p, rgba)
    return out


class _FullDisk:
    """A file object whose writes fail as they do on a full disk (ENOSPC)."""

    def __init__(self, fh):
        self._fh = fh

    def write(self, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._fh.close()

    def __getattr__(self, name):
        return getattr(self._fh, name)


def fill_disk(monkeypatch, names: list[str]) -> None:
    """Make writes of files named in ``names`` (a list the caller may change) fail with
    ENOSPC: the atomic writer's temporary file is created, its first write fails."""
    real = os.fdopen

    def fdopen(fd, *args, **kwargs):
        fh = real(fd, *args, **kwargs)
        target = Path(os.readlink(f"/proc/self/fd/{fd}")).name
        return _FullDisk(fh) if any(target.startswith(f".{n}.") for n in names) else fh

    monkeypatch.setattr("mitremesh.atomic.os.fdopen", fdopen)


#: a second process that holds the lock of folder argv[1] until it is killed
HOLD_LOCK = """import sys, time
from mitremesh.lock import folder_lock
with folder_lock(sys.argv[1]):
    print("held", flush=True)
    time.sleep(300)
"""


def hold_lock(folder: Path) -> subprocess.Popen:
    """Start a process that holds ``folder``'s lock; returns once it holds it."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(folder)],
                            stdout=subprocess.PIPE, text=True, env=env)  # fmt: skip
    assert proc.stdout.readline().strip() == "held"
    return proc


def make_read_only(path: Path) -> None:
    """Make folder ``path`` unwritable, also for root (immutable flag; chmod otherwise)."""
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() == 0:
        subprocess.run(["chattr", "+i", str(path)], check=True)
    else:
        path.chmod(stat.S_IRUSR | stat.S_IXUSR)


def undo_read_only(path: Path) -> None:
    """Undo :func:`make_read_only` (so that the folder can be deleted)."""
    if os.geteuid() == 0:
        with contextlib.suppress(OSError, subprocess.CalledProcessError):
            subprocess.run(["chattr", "-i", str(path)], check=True, capture_output=True)
    path.chmod(stat.S_IRWXU)


def write_cut_photo(scene: Path, out: Path, suffix: str = ".png") -> Path:
    """A copy of the NeRF ``scene`` whose second photo is a ``suffix`` file cut to half."""
    import json
    import shutil

    from mitremesh.io.images import read_raw, write_image

    shutil.copytree(scene, out)
    meta = json.loads((out / "transforms.json").read_text())
    frame = meta["frames"][1]
    old = out / frame["file_path"]
    new = old.with_suffix(suffix)
    if suffix != ".png":
        write_image(new, read_raw(old)[..., :3])  # a JPEG has no alpha: the view has no mask
        old.unlink()
        frame["file_path"] = str(Path(frame["file_path"]).with_suffix(suffix))
        (out / "transforms.json").write_text(json.dumps(meta))
    data = new.read_bytes()
    new.write_bytes(data[: len(data) // 2])
    return out


def write_checkpoint(scene: Path, out: Path, mesh, truncate: bool = False) -> Path:
    """``out/checkpoint.npz`` of a ``--preset fast`` run of ``scene`` from ``mesh`` (as if
    a run had stopped at step 1), cut to half its bytes with ``truncate``."""
    from mitremesh.config import preset
    from mitremesh.optimize.checkpoint import run_identity, save_checkpoint
    from mitremesh.pipeline import load_capture

    identity = run_identity(load_capture(scene), mesh, preset("fast"))
    path = out / "checkpoint.npz"
    save_checkpoint(path, mesh, 1, {"stats": {}, "call_index": 0, "identity": identity})
    if truncate:
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    return out


def _refine(scene: Path, mesh: Path, out: Path, *extra: str) -> list[str]:
    return ["refine", "--capture", str(scene), "--mesh", str(mesh), "--out", str(out),
            "--preset", "fast", "--iterations", "1", "--quiet", *extra]  # fmt: skip


def _results(out: Path) -> list[Path]:
    return [out / n for n in ("refined.ply", "stats.json", "config.toml", "checkpoint.npz")]


def build_cases(tmp: Path) -> dict[str, Case]:
    """Write the inputs of every case into ``tmp``; name -> :class:`Case`."""
    from mitremesh.bench.materials import analytic_materials, bumpy_sphere, synthetic_cloud
    from mitremesh.io.meshes import load_mesh, save_mesh
    from mitremesh.mesh import Mesh
    from mitremesh.relight.r3dg import save_r3dg

    scene = make_tiny_scene(tmp / "scene")
    init = scene / "init.ply"
    mesh = load_mesh(init)
    cases: dict[str, Case] = {}

    dtu = write_dtu(scene, tmp / "dtu", zero_view=1)
    cases["refine_dtu_singular"] = Case(
        _refine(dtu, init, tmp / "o_dtu"), "world_mat_1", _results(tmp / "o_dtu")
    )
    save_mesh(tmp / "far.ply", Mesh(mesh.positions + 1000.0, mesh.faces, dict(mesh.attrs)))
    cases["refine_mesh_outside_views"] = Case(
        _refine(scene, tmp / "far.ply", tmp / "o_far"), "far.ply", _results(tmp / "o_far")
    )
    empty = write_empty_masks(scene, tmp / "empty_masks")
    cases["refine_empty_masks"] = Case(
        _refine(empty, init, tmp / "o_empty"), "mask", _results(tmp / "o_empty")
    )
    cases["refine_out_is_capture"] = Case(_refine(scene, init, scene), "--out", _results(scene))
    cases["refine_out_is_mesh"] = Case(_refine(scene, init, init), "--out", [])
    for name, n in (("refine_iterations_0", "0"), ("refine_iterations_negative", "-5")):
        out = tmp / f"o_{name}"
        argv = _refine(scene, init, out)
        argv[argv.index("--iterations") + 1] = n
        cases[name] = Case(argv, "--iterations", [out])

    sphere = bumpy_sphere(1)
    for k, v in analytic_materials(sphere.positions).items():
        sphere.set_attr(k, v)
    save_r3dg(tmp / "r3dg.ply", synthetic_cloud(sphere, count=2 * sphere.V))
    save_mesh(tmp / "sphere.ply", sphere.with_attrs([]))
    (tmp / "not_image.exr").write_text("this is not an image\n")
    (tmp / "empty.hdr").write_bytes(b"")
    for name, env in (("relight_envmap_not_image", "not_image.exr"),
                      ("relight_envmap_empty_hdr", "empty.hdr")):  # fmt: skip
        out = tmp / f"o_{name}"
        argv = ["relight", "--mesh", str(tmp / "sphere.ply"), "--materials", str(tmp / "r3dg.ply"),
                "--envmap", str(tmp / env), "--out", str(out), "--views", "1", "--res", "8",
                "--spp", "1"]  # fmt: skip
        cases[name] = Case(argv, env, [out])

    (tmp / "plain_file").write_text("a file, not a folder\n")
    make_read_only(tmp / "read_only")
    for where, base in (("under_file", tmp / "plain_file"), ("read_only", tmp / "read_only")):
        cases[f"refine_out_{where}"] = Case(
            _refine(scene, init, base / "out"), str(base), [base / "out"]
        )
        cases[f"bind_out_{where}"] = Case(
            ["bind", "--mesh", str(init), "--out", str(base / "g.ply")], str(base),
            [base / "g.ply"],
        )  # fmt: skip
        cases[f"init_out_{where}"] = Case(
            ["init", "--capture", str(scene), "--masks", "--resolution", "16", "--quiet",
             "--out", str(base / "hull.ply")], str(base), [base / "hull.ply"],
        )  # fmt: skip
    _cases_30(tmp, scene, init, mesh, cases)
    return cases


def _cases_30(tmp: Path, scene: Path, init: Path, mesh, cases: dict[str, Case]) -> None:
    """The bad inputs of issue #30 that need no fault injection (see the test module)."""
    from mitremesh.io.gaussian_ply import Gaussians, save_gaussians
    from mitremesh.mesh import Mesh

    for suffix in (".png", ".jpg"):
        cut = write_cut_photo(scene, tmp / f"cut{suffix}", suffix)
        out = tmp / f"o_cut{suffix}"
        cases[f"refine_photo_cut_short{suffix.replace('.', '_')}"] = Case(
            _refine(cut, init, out), f"view_001{suffix}: truncated", [out]
        )
    for name, text in (("negative", "-0.3"), ("nan", "nan")):
        (tmp / f"lr_{name}.toml").write_text(f"[optim]\nlr = {text}\n")
        out = tmp / f"o_lr_{name}"
        argv = _refine(scene, init, out, "--config", str(tmp / f"lr_{name}.toml"))
        cases[f"refine_config_lr_{name}"] = Case(argv, f"optim.lr: expected > 0, got {text}", [out])
    damaged = write_checkpoint(scene, tmp / "o_damaged", mesh, truncate=True)
    cases["refine_resume_damaged_checkpoint"] = Case(
        _refine(scene, init, damaged, "--resume"), "checkpoint.npz: damaged checkpoint",
        _results(damaged)[:3],
    )  # fmt: skip
    other = Mesh(mesh.positions * 1.01, mesh.faces, dict(mesh.attrs))
    other_run = write_checkpoint(scene, tmp / "o_other", other)
    cases["refine_resume_other_mesh"] = Case(
        _refine(scene, init, other_run, "--resume"), "the initial mesh (--mesh / --init) is another",
        _results(other_run)[:3],
    )  # fmt: skip

    depth = tmp / "depth_mm"
    depth.mkdir()
    for i in range(6):
        np.save(depth / f"depth_{i:03d}.npy", np.full((32, 32), 3000, dtype=np.uint16))
    cases["init_depth_uint16"] = Case(
        ["init", "--capture", str(scene), "--depth", str(depth), "--resolution", "16", "--quiet",
         "--out", str(tmp / "depth.ply")], "integer depth (uint16) has no unit",
        [tmp / "depth.ply"],
    )  # fmt: skip
    z = np.zeros((0, 3))
    empty = Gaussians(z, z, np.zeros((0, 4)), np.zeros(0), np.zeros((0, 1, 3)))
    save_gaussians(tmp / "empty_gs.ply", empty)
    cases["init_gaussians_empty"] = Case(
        ["init", "--capture", str(scene), "--gaussians", str(tmp / "empty_gs.ply"),
         "--resolution", "16", "--quiet", "--out", str(tmp / "gs.ply")],
        "empty_gs.ply: holds 0 Gaussians", [tmp / "gs.ply"],
    )  # fmt: skip


def snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    """(size, mtime_ns) of every file under ``folder`` (to prove inputs are untouched)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            st = p.stat()
            out[str(p.relative_to(folder))] = (st.st_size, st.st_mtime_ns)
    return out


def run_case(case: Case, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run ``python -m mitremesh ARGV`` with this checkout on the path."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "mitremesh", *case.argv],
        capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT,
    )  # fmt: skip


def main(tmp: Path) -> None:  # pragma: no cover - the by-hand reproduction
    tmp.mkdir(parents=True, exist_ok=True)
    cases = build_cases(tmp)
    try:
        for name, case in cases.items():
            before = snapshot(tmp)
            r = run_case(case)
            after = snapshot(tmp)
            lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
            first = next((ln for ln in lines if "Error" in ln or "error" in ln), "")
            changed = sorted(
                k for k in before.keys() | after.keys() if before.get(k) != after.get(k)
            )
            tb = "traceback" if "Traceback" in r.stderr else "-"
            print(f"| {name} | {r.returncode} | {tb} | {len(lines)} | {first[:200]} | "
                  f"{len(changed)}: {' '.join(changed[:4])} |")  # fmt: skip
            if not r.returncode:
                # a run that "succeeded" leaves outputs; remove them so later cases start clean
                for p in case.absent:
                    if p.is_file():
                        p.unlink()
    finally:
        undo_read_only(tmp / "read_only")


if __name__ == "__main__":  # pragma: no cover
    main(Path(sys.argv[1]))
