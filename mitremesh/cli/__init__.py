"""The ``mitremesh`` command (layer 9). Each sub-command is a module of this package.

A sub-command module defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``; modules are discovered automatically, so adding a command is adding
a file. Errors caused by input (:class:`~mitremesh.errors.InputError`, missing files, an
unusable backend, OS errors on a path, errors from deep inside that name a file of the
command line: see :func:`input_error_message`) print one line and exit with code 2; any
other exception is a bug and keeps its traceback (exit code 1).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys
from pathlib import Path

from .. import __version__
from ..errors import InputError


def _commands() -> list:
    mods = []
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(mod, "NAME") and hasattr(mod, "run"):
            mods.append(mod)
    return mods


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mitremesh",
        description="Texture-guided mesh refinement by differentiable rendering (Mitsuba 3).",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    parser.add_argument(
        "--version", action="version", version=f"%(prog)s {__version__}", help="print the version"
    )
    parser.add_argument(
        "--variant",
        default=None,
        help="Mitsuba variant: llvm_ad_rgb (default, CPU) or cuda_ad_rgb (GPU)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for mod in _commands():
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def input_error_message(exc: BaseException, argv: list[str]) -> str | None:
    """The one-line message of ``exc`` when it is caused by input, else None (a bug).

    Input errors: :class:`InputError`, a :class:`BackendError`, an ``OSError`` about a file
    (missing input, unwritable output, a path under a plain file, ...), and an error from
    deep inside (numpy, Mitsuba's ``RuntimeError``) whose message names a file given on
    the command line.
    """
    from ..backend import BackendError

    if isinstance(exc, InputError | BackendError):
        return _one_line(exc)
    if isinstance(exc, OSError) and exc.filename:
        what = exc.strerror or ("file not found" if isinstance(exc, FileNotFoundError) else exc)
        return _one_line(f"{exc.filename}: {what}")
    if isinstance(exc, FileNotFoundError):
        return _one_line(exc)
    if isinstance(exc, ValueError | RuntimeError | OSError):
        text = _one_line(exc)
        for a in _path_args(argv):
            if a in text or str(Path(a).resolve()) in text:
                return text if text.startswith(a) else f"{a}: {text}"
    return None


def _path_args(argv: list[str]) -> list[str]:
    """The arguments that look like file paths (a folder separator or a suffix like .ply)."""
    return [a for a in argv if not a.startswith("-") and ("/" in a or Path(a).suffix[1:].isalpha())]


def main(argv: list[str] | None = None) -> int:
    """Run the ``mitremesh`` command line; returns the exit code.

    Exit codes: 0 success, 2 bad input (one line on stderr naming the file or field and
    what was expected), 130 interrupted; any other exception is a bug and propagates with
    its traceback (exit code 1).
    """
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if not getattr(args, "_run", None):
        parser.print_help()
        return 0
    if args.variant:
        import os

        os.environ["MITREMESH_VARIANT"] = args.variant
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print(f"mitremesh {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as e:
        msg = input_error_message(e, argv)
        if msg is None:
            raise
        print(f"mitremesh {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
