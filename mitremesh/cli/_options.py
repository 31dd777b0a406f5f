"""Command-line overrides of configuration dataclasses, shared by the sub-commands."""

from __future__ import annotations

import argparse


def apply_overrides(cfg, args: argparse.Namespace, table: list[tuple]) -> None:
    """Set fields of ``cfg`` from the options that were given.

    Args:
        cfg: a configuration dataclass (changed in place).
        args: the parsed arguments.
        table: rows ``(option, field)`` copy ``args.<option>`` into ``cfg.<field>`` when it
            is not None; rows ``(flag, field, value)`` set ``value`` when the
            ``store_true`` flag is set. ``field`` may be dotted (``"loss.w_rgb"``).
    """
    for option, path, *value in table:
        given = getattr(args, option)
        if given is None or given is False:
            continue
        *parents, leaf = path.split(".")
        obj = cfg
        for name in parents:
            obj = getattr(obj, name)
        setattr(obj, leaf, value[0] if value else given)
