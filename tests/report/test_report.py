from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cgb.cli import app
from cgb.report.tables import (
    build_tables,
    display,
    load_run,
    summaries,
    table1,
    to_csv,
    to_markdown,
    write_report,
)
from cgb.run.runner import RunConfig, run
from cgb.run.store import ResultStore
from tests.faults import png_writes_fill_the_disk
from tests.run.benchfix import FACTORY, SIZE, make_bench


def _put(store, sid, method, iou, unique, relation, actions, trans, rot, status="ok"):
    store.put({"sample_id": sid, "method": method, "perception": "vlm=x", "config_hash": "h",
               "status": status, "iou": iou, "unique_target": unique, "relation": relation,
               "target_status": "moved" if sid == "b" else "static", "anchor_status": "static",
               "actions": actions, "trans_s": trans, "rot_s": rot, "total_s": trans + rot,
               "pred_box": [0, 0, 0, 1, 1, 1], "scene_id": "x", "current_scan": "x"})


@pytest.fixture
def run_dir(tmp_path) -> Path:
    with ResultStore(tmp_path / "results.sqlite") as s:
        _put(s, "a", "wg", 0.6, True, "closest", 40, 100.0, 20.0)
        _put(s, "b", "wg", 0.3, False, "above", 50, 200.0, 30.0)
        _put(s, "c", "wg", 0.0, False, "between", 60, 300.0, 40.0, status="failed")
        _put(s, "a", "crg", 0.1, True, "closest", 18, 0.0, 6.0)
    return tmp_path


def test_table1_values(run_dir):
    items = summaries([load_run(run_dir)])
    t = table1(items)
    rec = {r["method"]: r for r in t.records()}
    wg = rec["wg"]
    assert wg["n"] == 3 and wg["failed"] == 1
    assert wg["acc25"] == pytest.approx(200 / 3) and wg["acc50"] == pytest.approx(100 / 3)
    assert wg["acc25_unique"] == 100 and wg["acc25_multiple"] == 50
    assert wg["C_a"] == pytest.approx(50)
    assert wg["C_trans_s"] == pytest.approx(200) and wg["C_trans_ks"] == pytest.approx(0.6)
    assert wg["C_m_s"] == pytest.approx(230) and wg["C_m_ks"] == pytest.approx(0.69)
    assert rec["crg"]["acc25"] == 0 and rec["crg"]["C_rot_s"] == pytest.approx(6)
    assert wg["C_a_k"] == pytest.approx(0.15)  # the paper's unit: total over samples / 1000
    acc, cost = display(t)
    rec_cost = {r[0]: r for r in cost.rows}
    assert rec_cost["Wandering Grounding (wg)"][4] == "230.0 (0.69)"
    assert rec_cost["Central Rotation Grounding (crg)"][4] == "6.0 (0.01)*"  # lowest is marked
    md = to_markdown(acc)
    assert "| Wandering Grounding (wg) | 3 | 1 | 66.7* | 100.0* | 50.0 | 33.3* | 100.0* | 0.0 |" in md
    assert "- @0.25, @0.5: Acc@0.25, Acc@0.5: % of samples" in md
    rows = list(csv.reader(io.StringIO(to_csv(t))))
    assert rows[0][:4] == ["method", "display", "perception", "n"] and len(rows) == 3


def test_group_tables(run_dir):
    tables = {t.name: t for t in build_tables(summaries([load_run(run_dir)]))}
    rel = {r["method"]: r for r in tables["relations"].records()}
    assert rel["wg"]["closest@0.25"] == 100 and rel["wg"]["between@0.25"] == 0
    assert rel["crg"]["above@0.25"] is None and rel["crg"]["above_n"] == 0
    st = {r["method"]: r for r in tables["change_status"].records()}
    assert st["wg"]["target_moved@0.25"] == 100 and st["wg"]["target_static_n"] == 2
    shown = display(tables["relations"])[0]
    assert shown.columns == ["relation", "n", "crg", "wg"]  # groups are rows, methods columns
    assert shown.rows[0] == ["closest", "1", "0.0/0.0", "100.0/100.0*"]
    assert next(r for r in shown.rows if r[0] == "between") == ["between", "1", "-/-", "0.0/0.0"]


def test_write_report_and_maps(tmp_path):
    bench = make_bench(tmp_path / "bench")
    out = tmp_path / "run"
    run(RunConfig(bench=bench, out=out, method="lookaround", perception_factory=FACTORY,
                  workers=0, render_size=SIZE, limit=2), progress=False)
    data = [load_run(out)]
    files = write_report(summaries(data), tmp_path / "rep", maps=2, runs=data)
    names = {f.name for f in files}
    assert {"report.md", "table1.csv", "relations.csv", "change_status.csv", "summary.json",
            "accuracy_vs_cost.png", "relations.png"} <= names
    maps = [f for f in files if f.parent.name == "maps"]
    assert len(maps) == 2 and all(f.stat().st_size > 10_000 for f in maps)
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())
    (m,) = summary["methods"]
    assert m["method"] == "lookaround" and m["n"] == 2 and m["display"] == "Look-Around (reference) (lookaround)"
    assert "percent" in summary["units"]["accuracy"] and summary["warning"] is None
    assert "hash" in summary["provenance"][0] and data[0].config["bench_hash"] in summary["provenance"][0]
    md = (tmp_path / "rep" / "report.md").read_text()
    assert md.startswith("## Provenance") and str(bench.resolve()) in md


def test_report_cli(run_dir, tmp_path):
    r = CliRunner().invoke(app, ["report", str(run_dir), "--json", "--no-plots", "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    data = json.loads(r.output)
    assert {d["method"] for d in data["methods"]} == {"wg", "crg"}
    wg = next(d for d in data["methods"] if d["method"] == "wg")
    # The same units as the tables: percent, and costs per sample and in the paper's unit.
    assert wg["overall"]["acc25"] == pytest.approx(200 / 3)
    assert wg["cost"]["C_m_s"] == {"per_sample": pytest.approx(230), "paper": pytest.approx(0.69)}
    assert wg["cost"]["C_a"] == {"per_sample": pytest.approx(50), "paper": pytest.approx(0.15)}
    assert (tmp_path / "o" / "table1.csv").is_file()
    r = CliRunner().invoke(app, ["report", str(run_dir), "--no-plots"])
    assert r.exit_code == 0 and "Accuracy (%)" in r.output and "Exploration cost" in r.output
    r = CliRunner().invoke(app, ["report", str(tmp_path / "missing")])
    assert r.exit_code == 2


def test_labels_tell_groups_of_one_method_apart(tmp_path):
    with ResultStore(tmp_path / "results.sqlite") as s:
        for p in ("vlm=a,det=x", "vlm=b,det=x"):
            s.put({"sample_id": "a", "method": "m", "perception": p, "config_hash": p[4],
                   "status": "ok", "iou": 0.5})
    labels = [it.label for it in summaries([load_run(tmp_path)])]
    assert labels == ["m [a]", "m [b]"]


def test_ablation_runs_are_labelled_by_their_method_options(tmp_path):
    for name, opts in (("full", {}), ("nofb", {"use_fallback": False})):
        d = tmp_path / name
        with ResultStore(d / "results.sqlite") as s:
            s.put({"sample_id": "a", "method": "mcg", "perception": "oracle/none", "config_hash": name,
                   "status": "ok", "iou": 0.5})
        (d / "config.json").write_text(json.dumps({"config_hash": name, "method_options": opts}))
    labels = [it.label for it in summaries([load_run(tmp_path / "full"), load_run(tmp_path / "nofb")])]
    assert labels == ["mcg", "mcg [use_fallback=False]"]


def test_a_plot_that_cannot_be_written_names_its_file_and_leaves_nothing(run_dir, tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from cgb.report.plots import plot_accuracy_vs_cost, plot_relation_bars

    items = summaries([load_run(run_dir)])
    (tmp_path / "afile").write_text("mine")
    target = tmp_path / "afile" / "relations.png"  # a file where the folder should be
    with pytest.raises(OSError) as e:
        plot_relation_bars(items, target)
    assert e.value.filename == str(target) and "\n" not in str(e.value)
    assert (tmp_path / "afile").read_text() == "mine"
    png_writes_fill_the_disk(monkeypatch)
    out = tmp_path / "plots"
    out.mkdir()
    with pytest.raises(OSError) as e:
        plot_accuracy_vs_cost(items, out / "accuracy_vs_cost.png")
    assert e.value.filename == str(out / "accuracy_vs_cost.png") and "No space left on device" in str(e.value)
    assert list(out.iterdir()) == []  # no partial PNG, no temp file
    assert plt.get_fignums() == []  # the figure is closed all the same


def test_report_on_a_full_disk_names_the_plot(run_dir, tmp_path, monkeypatch):
    png_writes_fill_the_disk(monkeypatch)
    out = tmp_path / "rep"
    r = CliRunner().invoke(app, ["report", str(run_dir), "--out", str(out), "--maps", "0"])
    assert r.exit_code == 2, (r.output, r.exception)
    assert r.stderr == f"error: {out / 'accuracy_vs_cost.png'}: No space left on device\n", r.stderr


def _fill(folder: Path) -> None:
    """Use up what is left of the device under ``folder``."""
    import contextlib
    import errno

    with contextlib.suppress(OSError), open(folder / ".filler", "wb", buffering=0) as f:
        while True:
            f.write(b"\0" * 4096)
    try:
        (folder / ".probe").write_bytes(b"\0" * 4096)
    except OSError as e:
        assert e.errno == errno.ENOSPC
    else:
        raise AssertionError("the device did not fill up")


def test_report_on_a_disk_that_fills_keeps_the_last_report_whole(run_dir, tmp_path):
    from tests.faults import full_dir

    with full_dir(tmp_path / "disk", free_kb=128) as (disk, how):
        if how != "tmpfs":
            pytest.skip("needs a real full device (root with mount rights)")
        out = disk / "rep"
        r = CliRunner().invoke(app, ["report", str(run_dir), "--out", str(out), "--no-plots", "--maps", "0"])
        assert r.exit_code == 0, r.output
        assert {"report.md", "summary.json"} <= {p.name for p in out.iterdir()}
        for p in out.iterdir():  # an older, shorter report: the new one needs room the disk lacks
            p.write_text(f"previous {p.name}\n")
        before = {p.name: p.read_bytes() for p in out.iterdir()}
        _fill(disk)
        r = CliRunner().invoke(app, ["report", str(run_dir), "--out", str(out), "--no-plots", "--maps", "0"])
        assert r.exit_code == 2, (r.output, r.exception)
        line = r.stderr.strip()
        assert "\n" not in line and line.startswith(f"error: {out}/") and "No space left on device" in line
        assert ".tmp" not in line
        # every file of the last report is as it was: none truncated by a write that could not finish
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before
