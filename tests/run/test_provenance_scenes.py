"""Reports say what the benchmark's scenes are: the root's scan model and the change-status source."""

from __future__ import annotations

import json
from types import SimpleNamespace

from cgb.run.provenance import bench_scenes, report_provenance


def test_bench_scenes_from_the_manifest(tmp_path):
    (tmp_path / "manifest.json").write_text(json.dumps({"config": {"realism": "clean", "change_status": "geometric",
                                                                     "protocol": "paper"}}))
    assert bench_scenes(tmp_path) == {"bench_realism": "clean", "bench_change_status": "geometric",
                                      "bench_protocol": "paper"}
    unknown = {"bench_realism": "?", "bench_change_status": "?", "bench_protocol": "?"}
    (tmp_path / "manifest.json").write_text(json.dumps({"config": {}}))
    assert bench_scenes(tmp_path) == unknown
    assert bench_scenes(tmp_path / "missing") == unknown
    (tmp_path / "manifest.json").write_text("[1, 2]")
    assert bench_scenes(tmp_path)["bench_realism"] == "?"


def test_report_provenance_names_the_scenes():
    cfg = {"bench": "b", "bench_hash": "abc", "code_version": "x", "config_hash": "h",
           "bench_realism": "clean", "bench_change_status": "annotated", "bench_protocol": "paper (targets moved)"}
    run = SimpleNamespace(path="runs/a", config=cfg, rows=[])
    [line] = report_provenance([run])
    assert "scenes clean, change status annotated, protocol paper (targets moved)" in line
    old = SimpleNamespace(path="runs/b", config={"bench": "b", "bench_hash": "abc"}, rows=[])
    assert "scenes" not in report_provenance([old])[0]
