"""``cgb render`` and ``cgb memory`` on a small synthetic root."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from cgb.cli import app
from cgb.cli.render import id_colors


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    synthetic = pytest.importorskip("cgb.scenes.synthetic.generator")
    write = pytest.importorskip("cgb.scenes.rscan.writer")
    out = tmp_path_factory.mktemp("root")
    write.write_root(out, [synthetic.generate_scene(0, n_rescans=1)])
    return out


def test_render_start_pose_writes_side_by_side_png(root, tmp_path):
    out = tmp_path / "view.png"
    res = CliRunner().invoke(app, ["render", str(root), "synth-000-ref", "--start", "--out", str(out),
                                   "--width", "160", "--height", "120"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.stdout)
    assert info["visible_objects"] and info["hit_fraction"] > 0.9
    img = np.asarray(Image.open(out))
    assert img.shape == (120, 480, 3)
    assert len(np.unique(img[:, 320:].reshape(-1, 3), axis=0)) >= 3  # several instances


def test_render_pose_file_and_errors(root, tmp_path):
    pose = tmp_path / "pose.txt"
    m = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 1.4], [0, 0, 0, 1]], float)
    np.savetxt(pose, m)
    out = tmp_path / "p.png"
    r = CliRunner().invoke(app, ["render", str(root), "synth-000-r1", "--pose", str(pose), "--out", str(out),
                                 "--width", "64", "--height", "48"])
    assert r.exit_code == 0, r.output
    assert out.is_file()
    r = CliRunner().invoke(app, ["render", str(root), "nope", "--start"])
    assert r.exit_code != 0 and "nope" in r.output
    pose.write_text("1 2 3")
    r = CliRunner().invoke(app, ["render", str(root), "synth-000-ref", "--pose", str(pose)])
    assert r.exit_code != 0 and "16 numbers" in r.output


def test_memory_command(root, tmp_path):
    out = tmp_path / "mem"
    r = CliRunner().invoke(app, ["memory", str(root), "synth-000-ref", "--out", str(out), "--width", "64",
                                 "--height", "48", "--quiet"])
    assert r.exit_code == 0, r.output
    info = json.loads(r.stdout)
    assert 80 <= info["frames"] <= 250
    assert (out / "index.json").is_file() and len(list(out.glob("*.pose.txt"))) == info["frames"]


def test_id_colors_are_stable_and_black_for_unlabelled():
    ids = np.array([[0, 5], [5, 6]])
    c = id_colors(ids)
    assert tuple(c[0, 0]) == (0, 0, 0) and np.array_equal(c[0, 1], c[1, 0]) and not np.array_equal(c[0, 1], c[1, 1])
