"""What `cgb report` prints in a 100-column terminal, compared with a reviewed snapshot.

Set ``CGB_UPDATE_SNAPSHOTS=1`` to rewrite the snapshot after a deliberate change (then read it).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from typer.testing import CliRunner

from cgb.cli import app
from cgb.run.store import ResultStore

SNAPSHOT = Path(__file__).parent / "snapshots" / "report_100.txt"
RELS = ["closest", "farthest", "above", "below", "supported_by", "supporting", "between"]


def _runs(root: Path) -> list[str]:
    """Three runs on one benchmark: MCG, its no-memory ablation, and Wandering Grounding."""
    specs = [("mcg", {}, "aaaa11112222", [0.6, 0.1, 0.3, 0.7], 30, 12.0, 20.0),
             ("mcg", {"use_memory": False}, "bbbb11112222", [0.3, 0.0, 0.6, 0.2], 150, 30.0, 40.0),
             ("wg", {}, "cccc11112222", [0.5, 0.5, 0.0, 0.9], 170, 25.0, 45.0)]
    names = []
    for k, (method, options, h, ious, actions, trans, rot) in enumerate(specs):
        name = f"runs/{method}{k}"
        d = root / name
        with ResultStore(d / "results.sqlite") as s:
            for i in range(14):
                s.put({"sample_id": f"s{i:02d}", "method": method, "perception": "oracle/paper", "config_hash": h,
                       "status": "ok" if i != 13 or k else "failed", "iou": ious[i % 4], "unique_target": i < 8,
                       "relation": RELS[i % 7], "target_status": ["static", "moved"][i % 2],
                       "anchor_status": "static", "actions": actions + i, "trans_s": trans + i, "rot_s": rot,
                       "total_s": trans + i + rot, "pred_box": [0, 0, 0, 1, 1, 1], "scene_id": "x",
                       "current_scan": "x", "started": 1.7e9 + 60 * i, "finished": 1.7e9 + 60 * i + 30})
        (d / "config.json").write_text(json.dumps({
            "config_hash": h, "method": method, "method_options": options, "bench": "/data/bench",
            "bench_hash": "0123456789ab", "code_version": "0.1.0+abc1234", "method_name": method,
        }))
        names.append(name)
    return names


def test_report_at_100_columns_matches_the_snapshot(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    runs = _runs(tmp_path)
    r = CliRunner().invoke(app, ["report", *runs, "--no-plots", "--out", "rep"], env={"COLUMNS": "100"})
    assert r.exit_code == 0, r.output
    text = "\n".join(line.rstrip() for line in r.stdout.splitlines()) + "\n"
    assert max(len(line) for line in text.splitlines()) <= 100
    # Rich markup must not eat the ablation's options; full names with short names; the paper's unit.
    assert "Mem-ChangingGrounder (mcg) [use_memory=False]" in text.replace("\n ", " ")
    assert "Wandering Grounding (wg)" in text and "mean (paper)" in text and "hash 0123456789ab" in text
    if os.environ.get("CGB_UPDATE_SNAPSHOTS"):
        SNAPSHOT.write_text(text)
    assert text == SNAPSHOT.read_text(), "report output changed; see CGB_UPDATE_SNAPSHOTS in the docstring"


def test_mixing_benchmarks_is_warned(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    runs = _runs(tmp_path)
    cfg = json.loads((tmp_path / runs[2] / "config.json").read_text())
    cfg["bench_hash"] = "ffffffffffff"
    (tmp_path / runs[2] / "config.json").write_text(json.dumps(cfg))
    r = CliRunner().invoke(app, ["report", *runs, "--no-plots", "--out", "rep"])
    assert r.exit_code == 0, r.output
    assert "warning: these runs were made on 2 different benchmarks" in r.stderr
    assert "**Warning:**" in (tmp_path / "rep" / "report.md").read_text()
    r = CliRunner().invoke(app, ["report", *runs, "--json"])
    assert "different benchmarks" in json.loads(r.stdout)["warning"]


def test_rows_apart_by_perception_fit_100_columns_without_repeating_it(tmp_path, monkeypatch):
    """Two perceptions of one method: a perception column, names wrapped between words only."""
    monkeypatch.chdir(tmp_path)
    runs = []
    for k, p in enumerate(["oracle/vlm", "oracle/none"]):
        d = tmp_path / f"runs/mcg-{k}"
        with ResultStore(d / "results.sqlite") as s:
            for i in range(4):
                s.put({"sample_id": f"s{i}", "method": "mcg", "perception": p, "config_hash": f"h{k}",
                       "status": "ok", "iou": 0.3 * k + 0.1 * i, "unique_target": i < 2, "relation": "closest",
                       "actions": 20, "trans_s": 10.0, "rot_s": 5.0, "total_s": 15.0, "pred_box": [0, 0, 0, 1, 1, 1],
                       "scene_id": "x", "current_scan": "x", "target_status": "static", "anchor_status": "static"})
        (d / "config.json").write_text(json.dumps({"config_hash": f"h{k}", "method": "mcg", "bench": "/b",
                                                   "bench_hash": "0123456789ab"}))
        runs.append(str(d))
    r = CliRunner().invoke(app, ["report", *runs, "--no-plots", "--out", "rep"], env={"COLUMNS": "100"})
    assert r.exit_code == 0, r.output
    lines = [line.rstrip() for line in r.stdout.splitlines()]
    assert max(len(line) for line in lines) <= 100
    acc = lines[: next(i for i, line in enumerate(lines) if line.startswith("Exploration cost"))]
    rows = [line for line in acc if line.startswith(" Mem-ChangingGrounder")]
    assert len(rows) == 2 and all("oracle/" in row for row in rows), acc
    assert not any("[oracle/" in line for line in acc), acc  # the perception column says it once
    assert "ChangingGr" not in " ".join(line for line in acc if not line.startswith(" Mem-"))
