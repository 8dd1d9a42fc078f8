"""``cgb inspect`` on a written root: text, JSON keys, errors and --skip-bad."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from cgb.cli import app
from cgb.scenes.rscan.writer import write_root


def test_inspect_json_and_text(tmp_path, history):
    write_root(tmp_path, [history])
    res = CliRunner().invoke(app, ["inspect", str(tmp_path), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["totals"]["scenes"] == 1 and doc["totals"]["scans"] == 2 and doc["totals"]["objects"] == 18
    assert doc["totals"]["categories"]["chair"] == 4
    [scene] = doc["scenes"]
    assert scene["scans"] == ["scene0_ref", "scene0_re1"]
    assert scene["reference"]["objects"] == 9 and not scene["reference"]["textured"]
    [r] = scene["rescans"]
    assert r["changes"] == {"static": 2, "moved": 1, "removed": 1, "added": 1} == r["changes_geometric"]
    assert doc["skipped"] == []
    text = CliRunner().invoke(app, ["inspect", str(tmp_path)])
    assert text.exit_code == 0 and "rescan scene0_re1" in text.stdout and "moved 1" in text.stdout


def test_inspect_errors_and_skip_bad(tmp_path, history):
    write_root(tmp_path, [history])
    (tmp_path / "scene0_re1" / "semseg.v2.json").write_text("{")
    res = CliRunner().invoke(app, ["inspect", str(tmp_path), "--json"])
    assert res.exit_code == 2 and "semseg.v2.json" in res.output
    res = CliRunner().invoke(app, ["inspect", str(tmp_path), "--json", "--skip-bad"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["totals"]["scans"] == 1 and len(doc["skipped"]) == 1
    assert doc["skipped"][0]["path"].endswith("semseg.v2.json")


def test_inspect_reports_unknown_labels(tmp_path, history):
    for scan in history.scans:
        scan.objects[13 if 13 in scan.objects else 14].label = "Flux Capacitors"
    write_root(tmp_path, [history])
    res = CliRunner().invoke(app, ["inspect", str(tmp_path), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["totals"]["unknown_labels"] == {"flux capacitors": 2}
    assert doc["totals"]["categories"]["unknown"] == 2
    text = CliRunner().invoke(app, ["inspect", str(tmp_path)])
    assert text.exit_code == 0
    assert "2 objects with labels outside the category table" in text.stderr
    assert "flux capacitors (2)" in text.stderr


def test_inspect_surfaces_measures_what_memory_gets_wrong(tmp_path):
    from cgb.scenes.synthetic.generator import generate_scenes

    scenes = generate_scenes(1, 3, n_rescans=1, realism="scan")
    write_root(tmp_path / "scan", scenes)
    write_root(tmp_path / "clean", generate_scenes(1, 3, n_rescans=1, realism="clean"))
    res = CliRunner().invoke(app, ["inspect", str(tmp_path / "scan"), "--json", "--surfaces"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["realism"] == "scan"
    [r] = doc["scenes"][0]["rescans"]
    f = r["surfaces"]
    assert 0.002 < f["depth_median"] < 0.05 and f["pixels"] > 1000 and f["colour_median"] > 1
    # ICP on walls and floor finds the registration error the generator put into 3RScan.json
    assert abs(f["transform_translation"] - f["true_translation"]) < 0.006 and f["true_translation"] > 0
    assert all(set(d) == {"object", "annotated", "geometric"} for d in r["disagreements"])
    clean = json.loads(CliRunner().invoke(app, ["inspect", str(tmp_path / "clean"), "--json", "--surfaces"]).stdout)
    [c] = clean["scenes"][0]["rescans"]
    assert clean["realism"] == "clean" and c["surfaces"]["depth_median"] == 0.0 and c["disagreements"] == []
    assert c["surfaces"]["transform_translation"] < 1e-4
    text = CliRunner().invoke(app, ["inspect", str(tmp_path / "scan"), "--surfaces"]).stdout
    assert "static surfaces: depth" in text and "registration" in text and "realism scan" in text
