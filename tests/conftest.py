"""Shared fixtures: the Mitsuba backend, shared data paths (skipped when absent), and one
build per procedural object for all the scenes the suite generates."""

from __future__ import annotations

import copy
import os
from pathlib import Path

import pytest
from hypothesis import settings

settings.register_profile("ci", max_examples=200, derandomize=True, deadline=None)
settings.register_profile("dev", max_examples=50, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("MITREMESH_SHARED_DATA", ROOT.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def mi():
    """The mitsuba module with the llvm_ad_rgb variant set and our plugins registered."""
    from mitremesh import backend

    return backend.ensure("llvm_ad_rgb")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data``; tests using it are skipped with a message when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data folder {SHARED_DATA} not present")
    return SHARED_DATA


def shared_file(relpath: str) -> Path:
    p = SHARED_DATA / relpath
    if not p.exists():
        pytest.skip(f"shared asset {p} not present")
    return p


@pytest.fixture(scope="session", autouse=True)
def _build_each_procedural_object_once():
    """``make_scene`` builds the GT and the coarse initial mesh of its object each time
    (marching cubes and a Chamfer-driven search for the initial mesh's error, ~5 s), though
    they depend only on the object, ``gt_faces`` and the seed; a dozen test modules make
    scenes of the same object at other view counts and sizes. ``build_object`` is
    deterministic (``test_scenes.py`` checks that, calling it directly), so the scenes get
    each object from one build, as deep copies. Only the name ``scenegen`` calls is patched.
    """
    from mitremesh import scenegen

    build = scenegen.build_object
    cache: dict = {}

    def cached(name: str, gt_faces: int | None = None, seed: int = 0):
        key = (name, gt_faces, seed)
        if key not in cache:
            cache[key] = build(name, gt_faces=gt_faces, seed=seed)
        return copy.deepcopy(cache[key])

    scenegen.build_object = cached
    yield
    scenegen.build_object = build
