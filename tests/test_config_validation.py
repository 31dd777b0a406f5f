"""Configuration files are checked when loaded: allowed strings, tuple lengths, types."""

from __future__ import annotations

import dataclasses
import re

import pytest

from mitremesh import config
from mitremesh.config import (
    ConfigError,
    EvalConfig,
    InitConfig,
    LargeStepsConfig,
    RefineConfig,
    RelightConfig,
)

BAD = [
    (RefineConfig, '[render]\nnormal_space = "screen"\n',
     "render.normal_space: expected one of 'world', 'camera', got 'screen'"),
    (RefineConfig, "edge_limits = [0.1]\n", "edge_limits: expected a list of 2 values, got 1"),
    (RefineConfig, '[optim]\nbetas = [0.9, "x"]\n', "optim.betas[1]: expected float, got 'x'"),
    (RefineConfig, "[render]\nbackground = [0, 0]\n", "render.background: expected a list of 3"),
    (RefineConfig, "iterations = 0\n", "iterations: expected >= 1, got 0"),
    (RefineConfig, "iterations = true\n", "iterations: expected int, got True"),
    (RefineConfig, "visibility_every = -1\n", "visibility_every: expected >= 0 (0 = off), got -1"),
    (RefineConfig, "density_every = -5\n", "density_every: expected >= 0 (0 = off), got -5"),
    (RefineConfig, "remesh_every = -1\n", "remesh_every: expected >= 0 (0 = off), got -1"),
    (RefineConfig, "views_per_step = 0\n", "views_per_step: expected >= 1, got 0"),
    (RefineConfig, "[optim]\nlr = -0.3\n", "optim.lr: expected > 0, got -0.3"),
    (RefineConfig, "[optim]\nlr = nan\n", "optim.lr: expected > 0, got nan"),
    (RefineConfig, "[optim]\nlr = inf\n", "optim.lr: expected > 0, got inf"),
    (RefineConfig, "[optim]\nbetas = [0.9, 1.0]\n", "optim.betas: expected in [0, 1), got (0.9, 1.0)"),
    (RefineConfig, "[loss]\nw_rgb = -1\n", "loss.w_rgb: expected >= 0, got -1.0"),
    (RefineConfig, "[remesh]\nepsilon = 1.5\n", "remesh.epsilon: expected in [0, 1), got 1.5"),
    (RefineConfig, "[render]\nspp = 0\n", "render.spp: expected >= 1, got 0"),
    (RefineConfig, "coarse_until = 2\n", "coarse_until: expected in [0, 1], got 2.0"),
    (RefineConfig, "edge_limits = [0, 0.1]\n", "edge_limits: expected > 0, got (0.0, 0.1)"),
    (LargeStepsConfig, "lr = nan\n", "lr: expected > 0, got nan"),
    (RelightConfig, 'loss = "l3"\n', "loss: expected one of 'l2', 'l1', got 'l3'"),
    (RelightConfig, 'albedo_solver = "lbfgs"\n', "expected one of 'jacobi', 'adam'"),
    (RelightConfig, 'envmap_convention = "blender"\n', "expected one of 'r3dg', 'mitsuba'"),
    (InitConfig, 'color = "vol"\n', "color: expected one of 'photos', 'volume', 'none'"),
    (InitConfig, 'gaussian_depth = "mean"\n', "expected one of 'median', 'expected'"),
    (InitConfig, "bounds = [0, 0, 0, 1, 1]\n", "bounds: expected a list of 6 values, got 5"),
    (EvalConfig, '[chamfer]\nunit = "inch"\n',
     "chamfer.unit: expected one of 'scene', 'm', 'cm', 'mm', 'um', 'diag', got 'inch'"),
    (EvalConfig, '[chamfer]\ncap_mode = "cut"\n', "expected one of 'clip', 'drop'"),
    (EvalConfig, '[chamfer]\nreduction = "max"\n', "expected one of 'mean', 'sum'"),
]  # fmt: skip


@pytest.mark.parametrize("cls, text, want", BAD)
def test_bad_value_names_file_key_and_allowed_values(tmp_path, cls, text, want):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        config.load(cls, path)
    msg = str(info.value)
    assert msg.startswith(str(path)) and want in msg, msg


def test_good_values_load_with_their_types(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(
        'edge_limits = [0.001, 1]\n[render]\nnormal_space = "camera"\nbackground = [1, 1, 1]\n'
    )
    cfg = config.load(RefineConfig, path)
    assert cfg.edge_limits == (0.001, 1.0) and isinstance(cfg.edge_limits[1], float)
    assert cfg.render.normal_space == "camera" and cfg.render.background == (1.0, 1.0, 1.0)
    (tmp_path / "init.toml").write_text("bounds = [0, 0, 0, 1, 1, 1]\n")
    assert config.load(InitConfig, tmp_path / "init.toml").bounds == (0.0, 0, 0, 1, 1, 1)
    for name in config.PRESETS:  # every preset survives a save/load round trip
        config.save(config.preset(name), tmp_path / f"{name}.toml")
        assert config.load(RefineConfig, tmp_path / f"{name}.toml") == config.preset(name)


RANGED = [config.RenderConfig, config.RemeshConfig, config.LossConfig, config.OptimConfig,
          RefineConfig, LargeStepsConfig, config.InitConfig, config.RelightConfig]  # fmt: skip


@pytest.mark.parametrize("cls", RANGED, ids=lambda c: c.__name__)
def test_each_range_rule_is_stated_in_its_docstring(cls):
    """One rule per field (``RANGES``), stated as "Allowed: <rule>." in the field's entry."""
    doc = cls.__doc__
    for name, rule in cls.RANGES.items():
        assert name in {f.name for f in dataclasses.fields(cls)}, name
        entry = re.split(r"\n {8}\S", doc.split(f"\n        {name}: ", 1)[1])[0]
        entry = " ".join(entry.split())  # the paragraph up to the next field's line
        assert f"Allowed: {rule}." in entry, f"{cls.__name__}.{name}: {entry[-80:]}"
        default = getattr(cls(), name)  # None: off (e.g. InitConfig.depth_scale)
        assert default is None or config.in_range(default[0] if isinstance(default, tuple)
                                                  else default, rule)  # fmt: skip
    for f in dataclasses.fields(cls):  # every numeric field has its rule
        value = getattr(cls(), f.name)
        values = value if isinstance(value, tuple) else (value,)
        numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
        assert not numeric or f.name in cls.RANGES, f"{cls.__name__}.{f.name} has no rule"


def test_range_rules():
    assert config.in_range(0.5, "in [0, 1)") and not config.in_range(1.0, "in [0, 1)")
    assert config.in_range(0.0, ">= 0 (0 = off)") and not config.in_range(0.0, "> 0")
    assert not config.in_range(float("nan"), ">= 0") and not config.in_range(float("inf"), "> 0")
    with pytest.raises(ValueError, match="bad range rule"):
        config.in_range(1.0, "positive")
