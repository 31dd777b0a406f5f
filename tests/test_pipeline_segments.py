"""A resumed / extended run's seconds sum all its segments (refine_to_folder)."""

from __future__ import annotations

import json
import time

import pytest

from mitremesh import config


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, mi):
    from mitremesh.io.capture import load_capture
    from mitremesh.io.meshes import load_mesh
    from mitremesh.scenegen import SceneConfig, make_scene

    out = tmp_path_factory.mktemp("seg")
    meta = make_scene("band", out, SceneConfig(views=9, resolution=32, spp=2, gt_faces=4000))
    return load_capture(out), load_mesh(out / meta["init_mesh"])


def _cfg(n: int):
    cfg = config.preset("fast")
    cfg.iterations, cfg.remesh_every, cfg.checkpoint_every = n, 0, 1
    return cfg


def test_interrupted_and_extended_segments_are_summed(tiny, tmp_path, monkeypatch):
    import mitremesh.pipeline as pipeline

    cap, init = tiny
    real = pipeline.refine
    first = pipeline.refine_to_folder(cap, init, tmp_path, _cfg(2), progress=False)
    seg1 = first["seconds"]
    assert first["seconds_split"]["segments"] == [pytest.approx(seg1)]

    def interrupted(*a, **k):
        time.sleep(0.3)
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "refine", interrupted)
    with pytest.raises(KeyboardInterrupt):
        pipeline.refine_to_folder(cap, init, tmp_path, _cfg(4), resume=True, progress=False)
    monkeypatch.setattr(pipeline, "refine", real)
    third = pipeline.refine_to_folder(cap, init, tmp_path, _cfg(4), resume=True, progress=False)
    split = third["seconds_split"]
    assert len(split["segments"]) == 3 and split["interrupted_segments"] == 1
    assert split["segments"][0] == pytest.approx(seg1)
    assert split["segments"][1] >= 0.3
    assert third["seconds"] == pytest.approx(sum(split["segments"]))
    assert third["seconds"] > seg1 + 0.3
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["seconds"]["total"] == pytest.approx(third["seconds"])
    assert len(stats["steps"]) == 4
    # a fresh (not resumed) run into the same folder starts the count again
    fresh = pipeline.refine_to_folder(cap, init, tmp_path, _cfg(2), progress=False)
    assert len(fresh["seconds_split"]["segments"]) == 1
