"""The package as a user installs it: version, metadata, and the built wheel and sdist."""

from __future__ import annotations

import importlib.metadata
import importlib.util
import os
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from pathlib import Path

import pytest

import mitremesh

ROOT = Path(__file__).resolve().parents[1]


def test_the_version_comes_from_the_package_metadata():
    assert mitremesh.__version__ == importlib.metadata.version("mitremesh")
    out = subprocess.run(
        [Path(sys.executable).parent / "mitremesh", "--version"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == f"mitremesh {mitremesh.__version__}"


def test_the_metadata_has_what_a_pypi_page_needs():
    meta = importlib.metadata.metadata("mitremesh")
    assert meta["License-Expression"] == "BSD-3-Clause"
    assert "License-File" in meta and (ROOT / "LICENSE").is_file()
    assert meta["Description-Content-Type"] == "text/markdown"
    assert meta.get_payload().startswith("# mitremesh")  # the README
    urls = dict(u.split(", ", 1) for u in meta.get_all("Project-URL"))
    assert {"Homepage", "Documentation", "Repository", "Issues", "Changelog"} <= set(urls)
    classifiers = meta.get_all("Classifier")
    assert "Programming Language :: Python :: 3" in classifiers and meta["Keywords"]


@pytest.mark.slow
def test_the_wheel_and_sdist_install_and_run_the_demo(tmp_path):
    """``python -m build`` (sdist, then the wheel from the sdist) installs and runs.

    Kept cheap: the fresh venv gets the wheel only (``--no-deps``); the dependencies come
    from this interpreter's site-packages through a plain path entry, which does not
    activate this checkout's editable install, and everything runs outside the checkout,
    so only the installed wheel can provide ``mitremesh``.
    """
    if importlib.util.find_spec("build") is None:
        pytest.skip("the 'build' package is not installed: pip install -e '.[dev]'")
    dist = tmp_path / "dist"
    subprocess.run(
        [sys.executable, "-m", "build", "--outdir", str(dist), str(ROOT)],
        check=True,
        capture_output=True,
        cwd=tmp_path,
    )
    (wheel,) = dist.glob("mitremesh-*.whl")
    (sdist,) = dist.glob("mitremesh-*.tar.gz")
    with tarfile.open(sdist) as tar:
        names = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
    assert {"README.md", "LICENSE", "pyproject.toml", "mitremesh/cli/demo.py"} <= names
    with zipfile.ZipFile(wheel) as zf:
        wheel_names = set(zf.namelist())
    sources = {p.relative_to(ROOT).as_posix() for p in (ROOT / "mitremesh").rglob("*.py")}
    assert sources <= wheel_names, sorted(sources - wheel_names)[:5]
    assert not any(n.startswith(("tests/", "scripts/", "docs/")) for n in wheel_names)

    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    site = subprocess.run(
        [py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    # dependencies from this environment: a path line, so its .pth files (the editable
    # install of this checkout) are not run
    Path(site, "_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps", wheel],
        check=True,
        cwd=tmp_path,
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    exe = venv / "bin" / "mitremesh"
    where = subprocess.run(
        [py, "-c", "import mitremesh; print(mitremesh.__file__)"],
        capture_output=True,
        text=True,
        check=True,
        cwd=tmp_path,
        env=env,
    ).stdout
    assert where.startswith(site), where
    version = subprocess.run(
        [exe, "--version"], capture_output=True, text=True, check=True, cwd=tmp_path, env=env
    )
    assert version.stdout.strip() == f"mitremesh {mitremesh.__version__}"
    demo = subprocess.run(
        [exe, "demo", "--out", "demo", "--views", "8", "--res", "32", "--iterations", "3"]
        + ["--quiet"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=600,
    )
    assert demo.returncode == 0, demo.stdout + demo.stderr
    assert (tmp_path / "demo" / "refine" / "refined.ply").is_file()
