from __future__ import annotations

import json

from tests.benchmark.bench_layouts import living_room, scene_of
from typer.testing import CliRunner

from cgb.benchmark import stats as ST
from cgb.benchmark.descriptions import generate_descriptions, write_descriptions_csv
from cgb.benchmark.samples import make_samples, write_samples
from cgb.cli import app


def _root(tmp_path):
    scenes = [scene_of(living_room("r"), living_room("r1", scene_id="r", shift_chair=0.2))]
    descs = generate_descriptions(scenes, min_scenes_per_class=1)
    write_descriptions_csv(tmp_path / "descriptions.csv", descs)
    samples = make_samples(scenes, descs, total=7)
    write_samples(tmp_path / "samples.jsonl", samples)
    return descs, samples


def test_word_frequencies():
    f = ST.word_frequencies(["the chair closest to the table", "find the Chair that is on the table"])
    assert f["chair"] == 2 and f["table"] == 2 and f["closest"] == 1 and "the" not in f


def test_benchmark_stats_counts_and_figure(tmp_path):
    descs, samples = _root(tmp_path)
    st = ST.benchmark_stats(tmp_path)
    d = st["descriptions"]
    assert d["total"] == len(descs) and d["scans"] == 2
    assert sum(d["relation"].values()) == len(descs)
    assert d["relation"]["closest"] == sum(x.relation == "closest" for x in descs)
    assert d["target"].get("changed", 0) == sum(x.target_status != "static" for x in descs)
    assert sum(d["instance"].values()) == len(descs)
    assert st["samples"]["total"] == len(samples)
    png = tmp_path / ST.WORD_FIGURE
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_stats(tmp_path):
    _root(tmp_path)
    r = CliRunner().invoke(app, ["stats", str(tmp_path), "--json", "--no-figure"])
    assert r.exit_code == 0, r.output
    st = json.loads(r.output)
    assert st["descriptions"]["total"] > 0 and "word_figure" not in st and st["samples"]["total"] > 0
    mix = st["samples"]["relation_instance"]
    assert sum(c["unique"] + c["multiple"] for c in mix.values()) == st["samples"]["total"]
    assert sum(c["unique"] for c in mix.values()) == st["samples"]["instance"].get("unique", 0)
    r = CliRunner().invoke(app, ["stats", str(tmp_path)], env={"COLUMNS": "100"})
    assert r.exit_code == 0 and "descriptions" in r.output and "sample mix" in r.output
    r = CliRunner().invoke(app, ["stats", str(tmp_path / "nope")])
    assert r.exit_code != 0 and "missing" in r.output


def _stats_line(tmp_path) -> str:
    r = CliRunner().invoke(app, ["stats", str(tmp_path), "--no-figure"])
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in r.output, r.output
    return lines[0]


def test_cli_stats_on_a_truncated_descriptions_csv_is_one_line(tmp_path):
    _root(tmp_path)
    path = tmp_path / "descriptions.csv"
    text = path.read_text(encoding="utf-8")
    cut = text.index("\n", len(text) // 2) + 20  # inside a row: the last row has a few of its fields
    path.write_text(text[:cut], encoding="utf-8")
    line = _stats_line(tmp_path)
    assert f"{path}: line " in line and "fields, the header has 18 (a truncated or damaged file?)" in line


def test_cli_stats_on_a_non_utf8_descriptions_csv_is_one_line(tmp_path):
    _root(tmp_path)
    path = tmp_path / "descriptions.csv"
    data = path.read_bytes()
    line_start = data.index(b"\n", len(data) // 2) + 1
    path.write_bytes(data[:line_start] + b"\xff\xfe" + data[line_start:])
    n = data[:line_start].count(b"\n") + 1
    assert _stats_line(tmp_path) == f"error: {path}: line {n}: not UTF-8 text (byte 1 of the line is 0xff); " \
                                    "the file is damaged or in another encoding"


def test_cli_stats_on_a_non_utf8_samples_file_is_one_line(tmp_path):
    _root(tmp_path)
    path = tmp_path / "samples.jsonl"
    path.write_bytes(path.read_bytes() + b"\xe9t\xe9\n")
    assert "samples.jsonl: line 8: not UTF-8 text" in _stats_line(tmp_path)


def test_cli_stats_on_a_descriptions_csv_with_a_nul_byte_is_one_line(tmp_path):
    _root(tmp_path)
    path = tmp_path / "descriptions.csv"
    text = path.read_text(encoding="utf-8")
    k = text.index("['static']\n", len(text) // 2) + 4  # inside the string of an anchor_status list
    path.write_text(text[:k] + "\0" + text[k:], encoding="utf-8")
    assert "field 'anchor_status': not a flat list of numbers and strings" in _stats_line(tmp_path)
