from __future__ import annotations

import json

from typer.testing import CliRunner

from cgb.cli import app
from cgb.run.store import ResultStore
from tests.run.benchfix import make_bench


def test_cgb_run_with_the_default_oracle_perception_then_resume(tmp_path):
    bench = make_bench(tmp_path / "bench")
    out = tmp_path / "run"
    args = ["run", str(bench), "-m", "lookaround", "-o", str(out), "-j", "0", "--size", "96x72",
            "--json", "--quiet", "-O", "views=6"]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert (d["selected"], d["done"], d["failed"], d["skipped"]) == (6, 6, 0, 0)
    rows = ResultStore(out / "results.sqlite").rows()
    assert all(row["perception"].startswith("oracle") and row["actions"] == 6 for row in rows)
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["method_options"] == {"views": 6} and cfg["perception"]["vlm"] == "oracle"
    assert cfg["config_hash"] == d["config_hash"] == rows[0]["config_hash"]
    r = CliRunner().invoke(app, args)
    assert json.loads(r.output)["skipped"] == 6
    # Another config in the same folder is refused; bad options fail before running.
    r = CliRunner().invoke(app, [*args[:-2], "-O", "views=7"])
    assert r.exit_code == 2 and "another --out" in r.output
    r = CliRunner().invoke(app, [*args[:-2], "-O", "views=x"])
    assert r.exit_code == 2 and "expected int" in r.output
