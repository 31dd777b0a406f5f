"""Configuration: one dataclass per concern, named presets, TOML load/save (layer 0).

Concern-specific dataclasses live next to this helper code so that every layer can read
them without importing anything heavier than numpy. A config file is a serialized
dataclass: tables map to nested dataclasses, unknown keys are an error naming the key.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import typing
from pathlib import Path
from typing import Any, TypeVar

from .atomic import write_text_atomic
from .errors import InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

T = TypeVar("T")


class ConfigError(InputError):
    """A configuration file or value is invalid (message names the file and key)."""


def to_dict(obj: Any) -> dict:
    """Nested dataclass -> plain dict (tuples become lists, None values are dropped)."""
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            v = to_dict(v)
        elif isinstance(v, tuple):
            v = list(v)
        if v is not None:
            out[f.name] = v
    return out


def from_dict(cls: type[T], data: dict, source: str = "config") -> T:
    """Plain dict -> dataclass ``cls``, recursively; unknown keys raise ConfigError."""
    if not isinstance(data, dict):
        raise ConfigError(
            f"{source}: expected a table for {cls.__name__}, got {type(data).__name__}"
        )
    hints = typing.get_type_hints(cls)
    names = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in data.items():
        if key not in names:
            raise ConfigError(
                f"{source}: unknown key {key!r} in [{cls.__name__}]; known: {sorted(names)}"
            )
        hint = hints[key]
        sub = _dataclass_of(hint)
        if sub is not None:
            kwargs[key] = from_dict(sub, value, f"{source}.{key}")
        else:
            kwargs[key] = _coerce(value, hint, f"{source}.{key}")
    return cls(**kwargs)


def _dataclass_of(hint: Any) -> type | None:
    if dataclasses.is_dataclass(hint):
        return hint
    for arg in typing.get_args(hint):
        if dataclasses.is_dataclass(arg):
            return arg
    return None


def _coerce(value: Any, hint: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    if origin is tuple and isinstance(value, list):
        return tuple(value)
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if hint in (int, float, str, bool) and not isinstance(value, hint):
        raise ConfigError(f"{where}: expected {hint.__name__}, got {value!r}")
    return value


def dumps_toml(data: dict) -> str:
    import tomli_w

    return tomli_w.dumps(data)


def save(obj: Any, path: str | os.PathLike) -> None:
    """Write dataclass ``obj`` as TOML, atomically."""
    write_text_atomic(path, dumps_toml(to_dict(obj)))


def load(cls: type[T], path: str | os.PathLike) -> T:
    """Read a TOML file into dataclass ``cls`` (missing keys keep their defaults)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: invalid TOML: {e}") from None
    return from_dict(cls, data, str(path))


# ---------------------------------------------------------------------------------------
# Concern dataclasses. Lengths are in units of the scene size (bounding-box diagonal)
# unless a field says otherwise, so presets transfer between scenes.
# ---------------------------------------------------------------------------------------


@dataclasses.dataclass
class RenderConfig:
    """Differentiable rendering of vertex-coloured meshes.

    Attributes:
        variant: Mitsuba variant; None = $MITREMESH_VARIANT or llvm_ad_rgb.
        spp: samples per pixel of the interior (primal/colour) pass.
        spp_silhouette: samples per pixel of the projective silhouette pass (0 = no
            visibility gradients, interior terms only).
        background: RGB returned where no surface is hit.
        capacity_growth: vertex/face buffers are padded to the next power of this factor so
            that size changes do not recompile kernels.
    """

    variant: str | None = None
    spp: int = 2
    spp_silhouette: int = 1
    background: tuple[float, float, float] = (0.0, 0.0, 0.0)
    capacity_growth: float = 1.25


@dataclasses.dataclass
class RemeshConfig:
    """Topology updates (DESIGN §5) and texture-based edge length control (§8).

    Attributes:
        epsilon: edge-length tolerance: lo = ref·(1-f)·(1-ε), hi = ref·(1-f)·(1+ε).
        flip_every: run edge flips on every m-th remesh call (0 = never).
        density_floor: lower bound of the factor (1-f), our deviation from the paper that
            stops fully textured regions from splitting forever.
        use_density: TELC on/off (off = f ≡ 0, the ablation).
        max_vertices: hard cap on the vertex count (0 = unlimited).
        shortest_prob: probability that a flagged face nominates its shortest edge.
        seed: RNG seed for nominations.
    """

    epsilon: float = 0.5
    flip_every: int = 2
    density_floor: float = 0.2
    use_density: bool = True
    max_vertices: int = 1_000_000
    shortest_prob: float = 0.8
    seed: int = 0
