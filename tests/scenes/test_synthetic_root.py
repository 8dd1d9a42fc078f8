"""Synthetic roots on disk: same bytes for the same seed, reader round trip, demo reuse, CLI."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from cgb.cli import app
from cgb.scenes import ChangeStatus, load_root
from cgb.scenes.synthetic.generator import (
    MARKER,
    demo_root,
    generate_root,
    generate_scenes,
    summarize,
)


def _hashes(root) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def root_a(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth_a")
    ids = generate_root(out, 2, 5, n_rescans=2)
    return out, ids


def test_same_seed_same_bytes_different_seed_differs(root_a, tmp_path):
    out, ids = root_a
    assert ids == ["synth-000-ref", "synth-001-ref"]
    again = tmp_path / "again"
    generate_root(again, 2, 5, n_rescans=2)
    ha = _hashes(out)
    assert len(ha) >= 6 * 3 and ha == _hashes(again)
    other = tmp_path / "other"
    generate_root(other, 2, 6, n_rescans=2)
    hb = _hashes(other)
    assert set(hb) == set(ha) and hb != ha
    assert hb["synth-000-ref/mesh.refined.v2.obj"] != ha["synth-000-ref/mesh.refined.v2.obj"]


def test_reader_round_trip(root_a):
    out, _ = root_a
    want = generate_scenes(2, 5, n_rescans=2)
    got = load_root(out)
    assert [s.id for s in got] == [s.id for s in want]
    for w, g in zip(want, got, strict=True):
        for sw, sg in zip(w.scans, g.scans, strict=True):
            assert sw.id == sg.id and set(sw.objects) == set(sg.objects)
            # T_s re-estimated from the native reference mesh matches the generator's frame.
            assert np.abs(sw.mesh.vertices - sg.mesh.vertices).max() < 1e-3
            assert np.array_equal(sw.mesh.vertex_colors, sg.mesh.vertex_colors)
            for oid, o in sw.non_structure().items():
                q = sg.objects[oid]
                assert q.label == o.label and q.attributes.get("support") == o.attributes.get("support")
                assert abs(np.angle(np.exp(1j * (q.front_yaw - o.front_yaw)))) < 1e-3
        for r in w.rescans:
            assert g.annotated[r.id] == w.annotated[r.id]
            assert g.status(g.reference.id, r.id) == w.status(w.reference.id, r.id)
            assert ChangeStatus.MOVED in g.annotated[r.id].values()
    s = summarize(got)
    assert s["scenes"] == 2 and s["scans"] == 6 and len(s["changes"]) == 4
    assert sum(s["kinds"].values()) == 2 and "unknown" not in s["kinds"]


def test_demo_root_is_reused_when_complete(tmp_path):
    out = tmp_path / "demo"
    demo_root(out, n_scenes=1)
    index = out / "3RScan.json"
    stamp = index.stat().st_mtime_ns
    assert json.loads((out / MARKER).read_text())["scenes"] == 1
    demo_root(out, n_scenes=1)
    assert index.stat().st_mtime_ns == stamp  # reused, not rewritten
    (out / MARKER).write_text("{broken")
    demo_root(out, n_scenes=1)
    assert index.stat().st_mtime_ns != stamp and json.loads((out / MARKER).read_text())["seed"] == 0


def test_cli_synth_json_and_errors(tmp_path):
    runner = CliRunner()
    out = tmp_path / "root"
    r = runner.invoke(app, ["synth", "--out", str(out), "--scenes", "1", "--seed", "3", "--rescans", "1", "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    assert data["scenes"] == 1 and data["scans"] == 2 and data["changes"][0]["moved"] >= 1
    assert (out / "3RScan.json").is_file()
    r = runner.invoke(app, ["synth", "--out", str(tmp_path / "x"), "--scenes", "1", "--kind", "garage"])
    assert r.exit_code != 0 and "garage" in r.output
    r = runner.invoke(app, ["synth", "--out", str(out), "--scenes", "1", "--kind", "kitchen", "--rescans", "1"])
    assert r.exit_code == 0 and "changes per rescan" in r.stdout and "kitchen" in r.stdout
