"""The steady-state compile count of scripts/bench_render.py can fail (issue 16)."""

from __future__ import annotations

import pytest
from _scripts import load_script


def test_size_groups_share_buckets_and_differ_in_size():
    from mitremesh.render.scene import bucket_index

    b = load_script("bench_render")
    groups = b.size_groups(10_000, 1.25)
    assert len(groups) >= 2
    for g in groups:
        assert len(g) >= 2 and len({b.faces_of(n) for n in g}) == len(g)
        assert len({bucket_index(b.faces_of(n), 1.25) for n in g}) == 1
        v, f, _ = b.bumpy_sphere(b.faces_of(g[0]), g[0])
        assert len(f) == b.faces_of(g[0]) and len(v) == 2 * g[0] * (g[0] - 1) + 2


@pytest.mark.slow
def test_unseen_sizes_compile_nothing_with_padding_and_something_without():
    b = load_script("bench_render")
    padded = b.steady_state(4_000, 32, 1.25, iters=20, changes=4)
    assert padded["capacities_unseen_in_warmup"] == 0
    assert padded["steady_state_compiles_unseen_sizes"] == 0
    assert not set(padded["measured_face_counts"]) & set(padded["warmup_face_counts"])
    exact = b.steady_state(4_000, 32, 1.0, iters=20, changes=4)
    assert exact["steady_state_compiles_unseen_sizes"] > 0
