"""``cgb build --queries``: samples from given query lists, every row checked against the root."""

from __future__ import annotations

import csv
import json

import pytest
from tests.benchmark.bench_layouts import living_room, scene_of
from typer.testing import CliRunner

from cgb.benchmark.build import build_benchmark
from cgb.benchmark.descriptions import (
    generate_descriptions,
    read_descriptions_csv,
    write_descriptions_csv,
)
from cgb.benchmark.queries import import_queries
from cgb.benchmark.samples import make_samples, read_samples, write_samples_csv
from cgb.geometry import Intrinsics
from cgb.scenes.synthetic.generator import generate_root

TINY = Intrinsics.scannet().scaled(64, 48)
#: The ChangingGrounding authors' query-file columns (their "today" and "yesterday" CSVs).
AUTHORS = ("scan_id", "target_id", "utterance", "instance_type", "anchors_types", "coarse_reference_type",
           "distractor_ids", "tokens", "pred_target_class", "attributes", "conditions")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    base = tmp_path_factory.mktemp("queries")
    generate_root(base / "root", 2, seed=1)
    m = build_benchmark(base / "root", base / "a", n_samples=14, seed=4, intrinsics=TINY, progress=False)
    return base, m


def _scenes():
    ref = living_room("r")
    return [scene_of(ref, living_room("r1", scene_id="r", shift_chair=0.2))]


def _write(path, header, rows):
    with path.open("w", encoding="utf-8", newline="") as f:
        w = csv.DictWriter(f, fieldnames=header, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


@pytest.mark.slow
def test_samples_csv_round_trips_into_the_same_samples(built, tmp_path):
    base, m = built
    assert m.counts["samples"] == 14
    b = build_benchmark(base / "root", tmp_path / "b", queries=base / "a" / "samples.csv", seed=4,
                        intrinsics=TINY, progress=False)
    assert b.problems["bad_queries"] == []
    assert (tmp_path / "b" / "samples.jsonl").read_bytes() == (base / "a" / "samples.jsonl").read_bytes()
    assert b.memory["roles"] == m.memory["roles"]


@pytest.mark.slow
def test_descriptions_csv_of_another_build_imports_row_for_row(built):
    from cgb.benchmark.scene_loading import load_scenes

    base, _ = built
    scenes, _ = load_scenes(base / "root", progress=False)
    descs = read_descriptions_csv(base / "a" / "descriptions.csv")
    samples, problems = import_queries(scenes, base / "a" / "descriptions.csv", seed=4)
    assert problems == [] and len(samples) == len(descs)
    for d, s in zip(descs, samples, strict=True):
        assert (s.current_scan, s.target_id, s.anchor_ids, s.relation, s.utterance) == \
            (d.scan_id, d.target_id, d.anchor_ids, d.relation, d.utterance)
        assert s.distractor_ids == d.distractor_ids and s.stimulus_id == d.stimulus_id
        scene = next(sc for sc in scenes if sc.id == s.scene_id)
        assert s.previous_scan != s.current_scan and s.previous_scan in {x.id for x in scene.scans}


def test_authors_paired_files(tmp_path):
    scenes = _scenes()
    descs = generate_descriptions(scenes, min_scenes_per_class=1)
    want = make_samples(scenes, descs, total=14, seed=2)
    today, yesterday = [], []
    for s in want:
        row = {"scan_id": s.current_scan, "target_id": s.target_id, "utterance": s.utterance,
               "instance_type": s.target_label, "anchors_types": str(s.anchor_labels),
               "coarse_reference_type": s.coarse_type, "distractor_ids": str(s.distractor_ids),
               "tokens": str(s.utterance.split()), "pred_target_class": s.target_label, "attributes": "[]",
               "conditions": "[]"}
        today.append(row)
        yesterday.append({**row, "scan_id": s.previous_scan})
    _write(tmp_path / "today.csv", AUTHORS, today)
    _write(tmp_path / "yesterday.csv", AUTHORS, yesterday)
    got, problems = import_queries(scenes, tmp_path / "today.csv", tmp_path / "yesterday.csv", seed=2)
    assert problems == []
    # no anchor ids and no fine relation in these files: anchors by class, relation from the words
    assert [s.to_json() for s in got] == [s.to_json() for s in want]


def _good_row(scenes):
    d = next(d for d in generate_descriptions(scenes, min_scenes_per_class=1)
             if d.scan_id == "r" and d.relation == "closest" and d.anchor_labels == ["table"])
    return d


BAD = [
    ({"scan_id": "nope"}, "scan 'nope' not in the root"),
    ({"target_id": "99"}, "target 99 not in scan r"),
    ({"target_id": "10"}, "target 10 not in scan r"),  # the wall is structure
    ({"target_id": "x"}, "field 'target_id': not an integer"),
    ({"instance_type": "sofa"}, "the row says sofa"),
    ({"anchor_ids": "[42]"}, "anchor 42 not in scan r"),
    ({"anchor_ids": "[6]"}, "anchor 6 is a sofa, the row says table"),
    ({"anchor_ids": "[1, 6]"}, "closest needs 1 anchor(s), the row has 2"),
    ({"anchor_ids": "", "anchors_types": "['chair']"}, "anchor class 'chair' has 3 instances"),
    ({"anchor_ids": "", "anchors_types": ""}, "no anchor_ids and no anchors_types"),
    ({"reference_type": "left"}, "field 'reference_type': unknown relation 'left'"),
    ({"reference_type": "", "coarse_reference_type": "allocentric"}, "coarse_reference_type 'allocentric'"),
    ({"reference_type": "", "utterance": "the chair by the table"}, "horizontal relation not named"),
    ({"distractor_ids": "[4]"}, "distractors [4] differ"),
    ({"distractor_ids": "[4"}, "field 'distractor_ids': not a list literal"),
    # Hostile literals: bounded and parsed by a flat scanner (no MemoryError / RecursionError).
    ({"anchor_ids": "[" + "1, " * 20_000 + "1]"}, "field 'anchor_ids': list literal of 60003 characters"),
    ({"anchor_ids": "[" * 5000 + "]" * 5000}, "field 'anchor_ids': not a flat list"),
    ({"anchor_ids": "[" + "1+" * 5000 + "1]"}, "field 'anchor_ids': not a flat list"),
    ({"anchors_types": "[" + "'x'," * 600 + "]", "anchor_ids": ""}, "anchor class 'x' has 0 instances"),
    ({"previous_scan": "elsewhere"}, "previous scan elsewhere is not a scan of scene r"),
    ({"previous_scan": "r"}, "previous scan r is the current scan"),
]


def test_bad_rows_are_reported_with_their_line_and_skipped(tmp_path):
    from cgb.benchmark.descriptions import CSV_COLUMNS, _row

    scenes = _scenes()
    good = _row(0, _good_row(scenes))
    header = [*CSV_COLUMNS, "previous_scan"]
    rows = [good] + [{**good, **change} for change, _ in BAD] + [good]
    _write(tmp_path / "q.csv", header, rows)
    got, problems = import_queries(scenes, tmp_path / "q.csv")
    assert len(got) == 2 and [s.sample_id[:4] for s in got] == ["0000", "0001"]
    assert len(problems) == len(BAD)
    for k, ((_, needle), msg) in enumerate(zip(BAD, problems, strict=True)):
        assert msg.startswith(f"{tmp_path / 'q.csv'}: line {k + 3}: "), msg
        assert needle in msg, (needle, msg)
    # the good rows are taken as written: same utterance, ids and relation
    assert got[0].utterance == good["utterance"] and got[0].relation == "closest"


def test_file_level_errors(tmp_path):
    scenes = _scenes()
    (tmp_path / "none.csv").write_text("utterance,scan\n", encoding="utf-8")
    with pytest.raises(ValueError, match=r"none.csv: not a query file: missing column\(s\) \['scan_id', 'target_id'\]"):
        import_queries(scenes, tmp_path / "none.csv")
    with pytest.raises(ValueError, match="cannot read"):
        import_queries(scenes, tmp_path / "missing.csv")
    d = _good_row(scenes)
    _write(tmp_path / "t.csv", AUTHORS[:3], [{"scan_id": "r", "target_id": d.target_id, "utterance": "x"}] * 2)
    _write(tmp_path / "y.csv", AUTHORS[:3], [{"scan_id": "r1", "target_id": d.target_id, "utterance": "x"}])
    with pytest.raises(ValueError, match="y.csv: 1 rows, but .*t.csv has 2"):
        import_queries(scenes, tmp_path / "t.csv", tmp_path / "y.csv")
    _write(tmp_path / "y2.csv", AUTHORS[:3], [{"scan_id": "r1", "target_id": "5", "utterance": "x"}] * 2)
    # No row fits: refused (a benchmark of no samples is none), naming the first reason.
    with pytest.raises(ValueError, match=r"t.csv: none of its 2 query rows fits the root \(first: line 2: paired row"):
        import_queries(scenes, tmp_path / "t.csv", tmp_path / "y2.csv")


def test_a_header_only_query_file_is_refused(tmp_path):
    _write(tmp_path / "q.csv", AUTHORS, [])
    with pytest.raises(ValueError, match=r"q.csv: no query rows \(only a header line\)"):
        import_queries(_scenes(), tmp_path / "q.csv")


@pytest.mark.slow
def test_cli_reports_bad_rows_and_exits_nonzero(built, tmp_path):
    from cgb.cli import app

    base, _ = built
    rows = list(csv.DictReader((base / "a" / "samples.csv").open(encoding="utf-8")))
    rows[1]["target_id"] = "999"
    _write(tmp_path / "q.csv", list(rows[0]), rows[:3])
    r = CliRunner().invoke(app, ["build", str(base / "root"), str(tmp_path / "b"), "--queries",
                                 str(tmp_path / "q.csv"), "--seed", "4", "--memory-size", "64x48", "-q", "--json"])
    assert r.exit_code == 1, r.output
    assert f"skipped query: {tmp_path / 'q.csv'}: line 3: target 999 not in scan" in r.stderr
    m = json.loads(r.stdout)
    assert m["counts"]["samples"] == 2 and len(m["problems"]["bad_queries"]) == 1
    assert read_samples(tmp_path / "b" / "samples.jsonl")[1].target_id == int(rows[2]["target_id"])
    r = CliRunner().invoke(app, ["build", str(base / "root"), str(tmp_path / "c"), "--previous-scans",
                                 str(tmp_path / "q.csv")])
    assert r.exit_code == 2 and "--previous-scans needs --queries" in r.output


def test_samples_csv_reads_back(tmp_path):
    scenes = _scenes()
    want = make_samples(scenes, generate_descriptions(scenes, min_scenes_per_class=1), total=10, seed=3)
    write_samples_csv(tmp_path / "samples.csv", want)
    write_descriptions_csv(tmp_path / "unused.csv", [])
    got, problems = import_queries(scenes, tmp_path / "samples.csv", seed=99)  # S_p from the file, not the seed
    assert problems == [] and [s.to_json() for s in got] == [s.to_json() for s in want]


def test_samples_csv_quotes_formula_cells_and_reads_them_back_as_written(tmp_path):
    """An utterance given in a query file as ``=HYPERLINK(...)`` is quoted in samples.csv and
    descriptions-style CSVs (a spreadsheet shows it as text), and ``--queries`` reads it back unchanged."""
    scenes = _scenes()
    want = make_samples(scenes, generate_descriptions(scenes, min_scenes_per_class=1), total=4, seed=3)
    for s, start in zip(want, ("=HYPERLINK(\"http://x\",\"a\")", "+cmd|' /C calc'!A0", "@SUM(1)", "'=x"),
                        strict=True):
        s.utterance = start + " " + s.utterance
    write_samples_csv(tmp_path / "samples.csv", want)
    cells = [r["utterance"] for r in csv.DictReader((tmp_path / "samples.csv").open(encoding="utf-8"))]
    assert all(c.startswith("'") for c in cells) and cells[3].startswith("''=x")
    got, problems = import_queries(scenes, tmp_path / "samples.csv", seed=99)
    assert problems == [] and [s.utterance for s in got] == [s.utterance for s in want]


def test_descriptions_csv_quotes_formula_cells_and_reads_them_back(tmp_path):
    scenes = _scenes()
    descs = generate_descriptions(scenes, min_scenes_per_class=1)[:3]
    descs[0].utterance = "=1+1 " + descs[0].utterance
    write_descriptions_csv(tmp_path / "d.csv", descs)
    assert ",'=1+1 " in (tmp_path / "d.csv").read_text()
    assert [d.utterance for d in read_descriptions_csv(tmp_path / "d.csv")] == [d.utterance for d in descs]
