"""MkDocs hooks (``hooks:`` in mkdocs.yml): the generated pages and a tolerant guide nav.

- ``reference/config.md`` is generated from the config dataclasses' docstrings
  (:mod:`gen_config_docs`), and ``reference/api.md`` from the public API table of
  ``mitremesh/__init__.py`` (one mkdocstrings block per public name, grouped as that
  table's comments group them), at every build: neither can drift from the code.
- A page in ``docs/guide/`` that the nav does not list yet is appended to the "User guide"
  section under its first heading, so a new guide page is part of the site (and of the
  strict build's link checks) from the commit that adds it.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from mkdocs.structure.files import File

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import gen_config_docs  # noqa: E402

GUIDE_SECTION = "User guide"


def api_page() -> str:
    """The Python API page: mkdocstrings blocks for every name of ``mitremesh._API``."""
    text = (HERE.parent / "mitremesh" / "__init__.py").read_text(encoding="utf-8")
    table = text[text.index("_API = {") : text.index("\n}", text.index("_API = {"))]
    out = [
        "# Python API",
        "",
        "Everything below is importable from the top-level package (`import mitremesh as mm;",
        "mm.refine(...)`); importing it is cheap and sets no Mitsuba variant. This page is",
        "generated from the public-name table in `mitremesh/__init__.py` at every docs build.",
        "",
    ]
    for line in table.splitlines()[1:]:
        line = line.strip()
        if line.startswith("#"):
            out += ["", f"## {line.lstrip('# ').capitalize()}", ""]
            continue
        m = re.match(r'"(\w+)": "([\w.]+):(\w+)",', line)
        if m:
            name, mod, attr = m.groups()
            alias = "" if name == attr else f"\n\n`mm.{name}` is `{mod}.{attr}`."
            out += [f"::: {mod}.{attr}", "    options:", "      heading_level: 3", alias, ""]
    return "\n".join(out) + "\n"


def cli_page() -> str:
    """The command-line reference: every sub-command's ``--help``, from the parser itself."""
    import os

    os.environ["COLUMNS"] = "96"  # argparse wraps to the terminal width
    from mitremesh.cli import build_parser

    parser = build_parser()
    out = [
        "# Command line",
        "",
        "`mitremesh COMMAND --help` for each command, as printed by the installed version",
        "(generated from the argument parser at every docs build).",
        "",
        "```text",
        parser.format_help().rstrip(),
        "```",
        "",
    ]
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        out += [f"## `mitremesh {name}`", "", "```text", p.format_help().rstrip(), "```", ""]
    return "\n".join(out)


def on_config(config, **kwargs):
    docs = Path(config["docs_dir"])
    nav = config.get("nav") or []
    listed = set()

    def walk(items):
        for item in items:
            value = next(iter(item.values())) if isinstance(item, dict) else item
            if isinstance(value, list):
                walk(value)
            elif isinstance(value, str):
                listed.add(value)

    walk(nav)
    section = next(
        (i for i in nav if isinstance(i, dict) and isinstance(i.get(GUIDE_SECTION), list)), None
    )
    if section is None:
        return config
    for page in sorted((docs / "guide").glob("*.md")):
        rel = page.relative_to(docs).as_posix()
        if rel in listed:
            continue
        m = re.search(r"^#\s+(.+)$", page.read_text(encoding="utf-8"), re.M)
        section[GUIDE_SECTION].append({(m.group(1).strip() if m else page.stem): rel})
    return config


def on_files(files, config, **kwargs):
    for path, content in (
        ("reference/config.md", gen_config_docs.render()),
        ("reference/api.md", api_page()),
        ("reference/cli.md", cli_page()),
    ):
        files.append(File.generated(config, path, content=content))
    return files
