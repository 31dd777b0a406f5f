"""scripts/bench_relight.py writes its JSON as rows finish (a killed run keeps them)."""

from __future__ import annotations

import json

from _scripts import load_script


def test_result_written_after_each_row(tmp_path):
    bench = load_script("bench_relight")
    path = tmp_path / "out" / "relight.json"
    header = {"resolution": 64, "mesh": "refined"}
    rows: dict = {}
    wanted = ["gt_nearest", "estimate", "gt_cloud"]
    bench.write_result(path, header, rows, wanted)
    first = json.loads(path.read_text())
    assert first["resolution"] == 64 and first["rows"] == {}
    assert first["rows_pending"] == wanted and first["complete"] is False
    assert first["main_row"] == "estimate" and "relit_psnr_masked_srgb" not in first

    rows["gt_nearest"] = {"relit_psnr_masked_srgb": 30.0}
    rows["estimate"] = {k: float(i) for i, k in enumerate(bench.HEADLINE)}
    bench.write_result(path, header, rows, wanted)
    second = json.loads(path.read_text())
    assert second["rows_pending"] == ["gt_cloud"] and second["complete"] is False
    assert [second[k] for k in bench.HEADLINE] == [0.0, 1.0, 2.0]  # from the main row

    rows["gt_cloud"] = {}
    result = bench.write_result(path, header, rows, wanted)
    assert result["complete"] is True and json.loads(path.read_text())["complete"] is True
    assert not list(path.parent.glob(".*"))  # no temporary file left behind
