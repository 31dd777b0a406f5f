"""The configuration reference page, generated from the config dataclasses' docstrings.

Every field of every ``…Config`` dataclass in :mod:`mitremesh.config` becomes a row: its
TOML key, type, default, the values the dataclass accepts and the ``Attributes:`` text of
its docstring. The accepted values are not copied from prose: they are the class's
``RANGES`` rule for the field (what ``mitremesh.config.check_ranges`` applies on
construction and load) or the type's choices (``Literal``, booleans). So the page says
what the code checks, and cannot drift from it.

The docs build runs this (``scripts/mkdocs_hooks.py`` adds the page to the site); run it by
hand to print the page: ``python scripts/gen_config_docs.py [--out FILE]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import re
import sys
import typing
from pathlib import Path

from mitremesh import config as cfgmod

# (title, dataclass, TOML location); nested tables of RefineConfig/EvalConfig are named
# after the key that holds them.
SECTIONS = [
    ("Refinement", "RefineConfig", "top level of a refine `config.toml`"),
    ("Rendering", "RenderConfig", "`[render]` table of a refine config"),
    ("Remeshing and TELC", "RemeshConfig", "`[remesh]` table of a refine config"),
    ("Losses", "LossConfig", "`[loss]` table of a refine config"),
    ("Optimizer", "OptimConfig", "`[optim]` table of a refine config"),
    ("Mitsuba's recipe (`--method largesteps`)", "LargeStepsConfig", "a `--config` TOML file"),
    ("Initial meshes (`mitremesh init`)", "InitConfig", "`mitremesh init --config` TOML"),
    ("Relighting (`mitremesh relight`)", "RelightConfig", "`mitremesh relight --config` TOML"),
    ("Evaluation (`mitremesh eval`)", "EvalConfig", "`mitremesh eval --config` TOML"),
    ("Chamfer distance", "ChamferConfig", "`[chamfer]` table of an eval config"),
    ("DTU protocol", "DTUConfig", "`[dtu]` table of an eval config"),
    ("Generated scenes (`mitremesh make-scene`)", "SceneConfig", "`make_scene(config=...)`"),
]


def parse_attributes(doc: str) -> dict[str, str]:
    """``name -> description`` from a Google-style ``Attributes:`` section."""
    lines = inspect.cleandoc(doc or "").splitlines()
    out: dict[str, str] = {}
    try:
        start = next(i for i, line in enumerate(lines) if line.strip() == "Attributes:")
    except StopIteration:
        return out
    body = lines[start + 1 :]
    indent = None
    name = None
    for line in body:
        if not line.strip():
            continue
        width = len(line) - len(line.lstrip())
        if indent is None:
            indent = width
        if width < indent:
            break  # the section ended
        m = re.match(r"(\w+)(?:\s*\([^)]*\))?:\s*(.*)", line.strip())
        if width == indent and m:
            name = m.group(1)
            out[name] = m.group(2)
        elif name is not None:
            out[name] += " " + line.strip()
    return out


def _markdown(text: str) -> str:
    """Docstring prose as table-cell Markdown: reST roles become code, pipes are escaped."""
    text = re.sub(r":\w+:`~?([^`]+)`", r"`\1`", text)
    return text.replace("|", "\\|")


def _default(field: dataclasses.Field):
    if field.default is not dataclasses.MISSING:
        return field.default
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    return dataclasses.MISSING


def _fmt_value(v) -> str:
    if v is None:
        return "None"
    if isinstance(v, tuple):
        return "(" + ", ".join(_fmt_value(x) for x in v) + ")"
    if isinstance(v, str):
        return repr(v)
    if isinstance(v, float):
        return repr(v) if abs(v) >= 1e-3 or v == 0 else f"{v:g}"
    return repr(v)


def _fmt_type(hint) -> str:
    text = getattr(hint, "__name__", None) if not typing.get_args(hint) else None
    text = text or str(hint).replace("typing.", "")
    # a pipe would split the Markdown table cell
    return text.replace("NoneType", "None").replace(" | ", " or ")


def accepted_values(cls, field: dataclasses.Field, hint) -> str:
    """What the field accepts: its ``RANGES`` rule (the one ``check_ranges`` applies on
    construction and load), ``Literal`` choices or booleans; "any" where nothing is checked.
    """
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        return " · ".join(f"`{a!r}`" for a in args)
    if hint is bool:
        return "`true` · `false`"
    rule = getattr(cls, "RANGES", {}).get(field.name)
    if rule is not None:
        each = "each element " if origin is tuple else ""
        none = "`None` or " if type(None) in args else ""
        return f"{none}{each}{_markdown(rule)}, finite"
    return "any"


def render_class(title: str, cls, where: str) -> str:
    docs = parse_attributes(cls.__doc__ or "")
    hints = typing.get_type_hints(cls)
    summary = inspect.cleandoc(cls.__doc__ or "").split("\n\n")[0].replace("\n", " ")
    out = [f"## {title}", "", f"`mitremesh.config.{cls.__name__}`: {summary}", ""]
    out += [f"Where: {where}.", ""]
    out += ["| field | type | default | accepts | description |", "|---|---|---|---|---|"]
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        default = _default(f)
        if dataclasses.is_dataclass(default):
            shown, accepts = f"`[{f.name}]` table", "table"
        else:
            shown, accepts = f"`{_fmt_value(default)}`", accepted_values(cls, f, hint)
        desc = _markdown(docs.get(f.name, ""))
        if not desc and dataclasses.is_dataclass(default):
            desc = f"the `{type(default).__name__}` settings (their own section below)"
        if not desc:
            raise SystemExit(f"{cls.__name__}.{f.name} has no entry in its docstring")
        out.append(f"| `{f.name}` | `{_fmt_type(hint)}` | {shown} | {accepts} | {desc} |")
    return "\n".join(out) + "\n"


def render() -> str:
    """The whole page (Markdown)."""
    head = [
        "# Configuration reference",
        "",
        "Generated by `scripts/gen_config_docs.py` from the docstrings of the dataclasses in",
        "`mitremesh.config` at every docs build: every field, its default, the values its",
        "dataclass accepts and its description. *Accepts* is the rule the code applies when",
        "a config is constructed or loaded (the class's `RANGES`, or the type's choices);",
        "*any* means no check beyond the type.",
        "",
        "A config file is a serialized dataclass: `mitremesh refine` writes the exact settings",
        "of a run to `config.toml`, and `--config FILE` reads one back. Keys left out keep",
        "their defaults, unknown keys are an error that names the key, nested dataclasses",
        "are TOML tables. Lengths are fractions of the scene's bounding-box diagonal unless",
        "a field says otherwise. Presets (`--preset`) change a few fields:",
        "",
        "| preset | changes |",
        "|---|---|",
    ]
    base = cfgmod.RefineConfig()
    for name in cfgmod.PRESETS:
        p = cfgmod.preset(name)
        diff = [
            f"`{f.name} = {_fmt_value(getattr(p, f.name))}`"
            for f in dataclasses.fields(p)
            if getattr(p, f.name) != getattr(base, f.name)
        ]
        head.append(f"| `{name}` | {', '.join(diff) or 'the defaults below'} |")
    head.append("")
    seen = set()
    body = []
    for title, clsname, where in SECTIONS:
        cls = getattr(cfgmod, clsname)
        seen.add(clsname)
        body.append(render_class(title, cls, where))
    missing = [
        n
        for n, obj in vars(cfgmod).items()
        if n.endswith("Config") and dataclasses.is_dataclass(obj) and n not in seen
    ]
    for name in sorted(missing):  # a new config class appears even before it gets a title
        body.append(render_class(name, getattr(cfgmod, name), "see its docstring"))
    return "\n".join(head) + "\n" + "\n".join(body)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="write the page here (default: stdout)")
    args = ap.parse_args(argv)
    text = render()
    if args.out:
        args.out.write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
