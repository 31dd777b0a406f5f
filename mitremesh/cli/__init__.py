"""The ``mitremesh`` command (layer 9). Each sub-command is a module of this package.

A sub-command module defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``; modules are discovered automatically, so adding a command is adding
a file. Errors caused by input (:class:`~mitremesh.errors.InputError`, missing files, an
unusable backend) print one line and exit with code 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys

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


def main(argv: list[str] | None = None) -> int:
    from ..backend import BackendError

    parser = build_parser()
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
    except (InputError, FileNotFoundError, BackendError) as e:
        msg = (
            str(e)
            if not isinstance(e, FileNotFoundError) or not e.filename
            else (f"{e.filename}: {e.strerror or 'file not found'}")
        )
        print(f"mitremesh {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mitremesh {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
