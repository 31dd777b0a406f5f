"""Shared fixtures: the Mitsuba backend, shared data paths (skipped when absent)."""

from __future__ import annotations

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
