"""DESIGN.md §3: modules import only downward; numpy layers never load mitsuba."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "mitremesh"

# top-level module/package of mitremesh -> layer (DESIGN.md §3; fractions order the
# modules inside one layer so that same-layer imports stay acyclic)
LAYERS = {
    "errors": 0,
    "extras": 0.05,
    "atomic": 0.1,
    "lock": 0.15,
    "config": 0.2,
    "mesh": 1,
    "geometry": 2,
    "io": 3,
    "metrics": 3,
    "remesh": 3.5,
    "density": 3.5,
    "procedural": 3.5,
    "gaussians": 4,
    "backend": 5,
    "render": 6,
    "optimize": 7,
    "init": 8,
    "relight": 8,
    "scenegen": 8,
    "evaluate": 8,
    "bench": 8.2,
    "pipeline": 8.5,
    "asset": 8.7,
    "cli": 9,
    "__main__": 9.5,
}
NUMPY_LAYERS = [m for m, layer in LAYERS.items() if layer <= 4]
HEAVY = {"mitsuba", "drjit"}


def _top(path: Path) -> str:
    rel = path.relative_to(PKG)
    return rel.parts[0].removesuffix(".py")


def _string_import(node: ast.AST) -> str | None:
    """The module named by ``import_module("...")``/``importlib.import_module``/``__import__``
    with a constant string (an f-string's constant head counts too), else None."""
    if not isinstance(node, ast.Call) or not node.args:
        return None
    f = node.func
    name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)
    if name not in ("import_module", "__import__"):
        return None
    arg = node.args[0]
    if isinstance(arg, ast.JoinedStr) and arg.values:
        arg = arg.values[0]
    if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
        return arg.value
    return None


def _imports(path: Path) -> list[tuple[str, int]]:
    """(imported mitremesh top-level module or external root, line) for every import,
    including string imports (``importlib.import_module("mitremesh.x")``)."""
    tree = ast.parse(path.read_text())
    rel = path.relative_to(PKG)
    depth = len(rel.parts) - 1  # package depth of the file
    out = []
    for node in ast.walk(tree):
        target = _string_import(node)
        if target is not None:
            parts = target.split(".")
            if parts[0] == "mitremesh" and len(parts) > 1 and parts[1]:
                out.append((parts[1], node.lineno))
            elif parts[0] != "mitremesh" and parts[0]:
                out.append((parts[0], node.lineno))
        elif isinstance(node, ast.Import):
            for a in node.names:
                parts = a.name.split(".")
                out.append(
                    (
                        parts[1] if parts[0] == "mitremesh" and len(parts) > 1 else parts[0],
                        node.lineno,
                    )
                )
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                parts = (node.module or "").split(".")
                if parts[0] == "mitremesh":
                    if len(parts) > 1:
                        out.append((parts[1], node.lineno))
                    else:
                        out.extend((a.name, node.lineno) for a in node.names)
                else:
                    out.append((parts[0], node.lineno))
            else:
                up = node.level - 1
                base = list(rel.parts[:depth])[: max(0, depth - up)]
                mod = base + (node.module.split(".") if node.module else [])
                if mod:
                    out.append((mod[0].removesuffix(".py"), node.lineno))
                else:
                    out.extend((a.name, node.lineno) for a in node.names)
    return out


def test_every_module_has_a_layer():
    for path in PKG.rglob("*.py"):
        if path.name == "__init__.py" and path.parent == PKG:
            continue
        assert _top(path) in LAYERS, f"{path}: module {_top(path)!r} has no layer in LAYERS"


def test_imports_only_go_down():
    bad = []
    for path in PKG.rglob("*.py"):
        if path.name == "__init__.py" and path.parent == PKG:
            continue
        here = _top(path)
        layer = LAYERS[here]
        for mod, line in _imports(path):
            if mod in LAYERS and mod != here and LAYERS[mod] >= layer:
                bad.append(
                    f"{path.relative_to(PKG)}:{line} (layer {layer}) imports {mod} (layer {LAYERS[mod]})"
                )
            if mod in HEAVY and layer < 5:
                bad.append(f"{path.relative_to(PKG)}:{line} (layer {layer}) imports {mod}")
    assert not bad, "\n".join(bad)


def test_string_imports_are_seen():
    """A lazy ``import_module("mitremesh.render...")`` is an import like any other."""
    tree = ast.parse(
        "import importlib\nfrom importlib import import_module\n"
        "importlib.import_module('mitremesh.render.scene_xml')\n"
        "import_module('mitremesh.optimize')\n__import__('mitsuba')\n"
        "importlib.import_module(f'mitremesh.cli.{x}')\nimport_module(name)\n"
    )
    found = [_string_import(n) for n in ast.walk(tree)]
    assert [f for f in found if f] == [
        "mitremesh.render.scene_xml",
        "mitremesh.optimize",
        "mitsuba",
        "mitremesh.cli.",
    ]


@pytest.mark.parametrize("module", ["mitremesh"] + [f"mitremesh.{m}" for m in NUMPY_LAYERS])
def test_numpy_layers_do_not_load_mitsuba(module):
    if (
        not (
            (PKG / module.split(".")[-1]).is_dir() or (PKG / f"{module.split('.')[-1]}.py").exists()
        )
        and module != "mitremesh"
    ):
        pytest.skip(f"{module} does not exist yet")
    code = (
        f"import sys, importlib, pkgutil; m = importlib.import_module({module!r})\n"
        "if hasattr(m, '__path__'):\n"
        "    for i in pkgutil.walk_packages(m.__path__, m.__name__ + '.'): importlib.import_module(i.name)\n"
        "bad = [k for k in ('mitsuba', 'drjit') if k in sys.modules]\n"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, f"importing {module} loaded {r.stdout.strip()}\n{r.stderr}"


#: functions allowed over MAX_FUNCTION_LINES: the two lazy Mitsuba plugin factories (a
#: class body that needs Mitsuba imported first).
LONG_FUNCTIONS = {
    "render/integrator.py:_define_class",
    "render/gaussians.py:_volprim_depth_class",
}
MAX_FUNCTION_LINES = 100


def test_functions_are_short():
    long = []
    for path in PKG.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                where = f"{path.relative_to(PKG).as_posix()}:{node.name}"
                if n > MAX_FUNCTION_LINES and where not in LONG_FUNCTIONS:
                    long.append(f"{where} ({n} lines)")
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines: " + ", ".join(long)
