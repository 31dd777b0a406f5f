"""The documentation site: the generated configuration reference and the strict build."""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from _scripts import load_script

from mitremesh import config as cfgmod

ROOT = Path(__file__).resolve().parents[1]
DOCS_TOOLS = ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python")


def _config_classes():
    return [
        obj
        for name, obj in vars(cfgmod).items()
        if name.endswith("Config") and dataclasses.is_dataclass(obj)
    ]


def test_the_config_reference_lists_every_field_with_its_default_and_rule():
    gen = load_script("gen_config_docs")
    page = gen.render()  # raises when a field has no entry in its class docstring
    for cls in _config_classes():
        assert f"`mitremesh.config.{cls.__name__}`" in page
        rows = {line.split(" | ")[0]: line for line in page.splitlines() if line.startswith("| `")}
        for f in dataclasses.fields(cls):
            assert f"| `{f.name}`" in rows, f"{cls.__name__}.{f.name} missing"
    # a RANGES rule reaches the page; Literal choices are listed
    lr_rule = cfgmod.OptimConfig.RANGES["lr"]
    assert any(r.startswith("| `lr` |") and lr_rule in r for r in page.splitlines()), (
        "OptimConfig.lr's range rule is not on the page"
    )
    assert "`'world'` · `'camera'`" in page


def test_the_attributes_parser_reads_continuation_lines():
    gen = load_script("gen_config_docs")
    doc = """Summary.

    Attributes:
        a: first line
            continued.
        b (int): second.

    Returns:
        nothing.
    """
    assert gen.parse_attributes(doc) == {"a": "first line continued.", "b": "second."}


def test_the_docs_build_strictly(tmp_path):
    missing = [m for m in DOCS_TOOLS if importlib.util.find_spec(m.split(".")[0]) is None]
    if missing:
        pytest.skip(f"docs extra not installed ({', '.join(missing)}): pip install -e '.[docs]'")
    site = tmp_path / "site"
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(site)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stdout}\n{proc.stderr}"
    config_page = (site / "reference" / "config" / "index.html").read_text(encoding="utf-8")
    assert "coarse_min_error_px" in config_page
    api_page = (site / "reference" / "api" / "index.html").read_text(encoding="utf-8")
    assert "load_capture" in api_page and "refine_largesteps" in api_page
    assert (site / "img" / "dtu65_before_after.png").is_file()


def test_the_readme_links_point_at_files_of_the_repository():
    """The README is read on the repository's page too, where generated pages do not exist."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    local = [t for t in targets if not re.match(r"[a-z]+://", t)]
    assert "docs/img/dtu65_before_after.png" in local
    missing = [t for t in local if not (ROOT / t).exists()]
    assert not missing, f"README links to files that do not exist: {missing}"
    size = (ROOT / "docs/img/dtu65_before_after.png").stat().st_size
    assert size < 500_000, f"the README picture is {size} bytes"
