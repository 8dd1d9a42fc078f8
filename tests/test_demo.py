"""`cgb demo --quick` end to end (the main job must not rot) and its HTML report."""

from __future__ import annotations

import base64
import io
import re
import shutil
import subprocess

import pytest
from PIL import Image
from typer.testing import CliRunner

from cgb.cli import app
from cgb.run.store import ResultStore

CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    r = CliRunner().invoke(app, ["demo", "--quick", "--out", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    return out, r.output


@pytest.mark.slow
def test_demo_prints_table1_for_the_five_methods(demo):
    out, output = demo
    assert "Accuracy (%)" in output and "Exploration cost" in output and "mean (paper)" in output
    for m in ("cag", "mcg", "wg", "crg", "mog"):
        assert re.search(rf"\({m}\)", output), m  # full name with the short name
        rows = ResultStore(out / "runs" / m / "results.sqlite").rows()
        assert rows and all(r["status"] == "ok" for r in rows), [r.get("error") for r in rows]
        assert all(r["perception"] == "oracle/vlm" for r in rows)
    crg = ResultStore(out / "runs" / "crg" / "results.sqlite").rows()
    assert all(r["actions"] == 18 and r["trans_s"] == 0 for r in crg)
    mog = ResultStore(out / "runs" / "mog" / "results.sqlite").rows()
    assert all(r["total_s"] == 0 and r["actions"] == 0 for r in mog)
    assert (out / "report" / "report.md").is_file() and (out / "report" / "accuracy_vs_cost.png").is_file()


@pytest.mark.slow
def test_second_run_reuses_everything(demo):
    out, _ = demo
    r = CliRunner().invoke(app, ["demo", "--quick", "--out", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    assert r.output.count(" 0 run,") == 5  # every method's rows were reused


@pytest.mark.slow
def test_html_report_is_self_contained_and_its_images_decode(demo):
    out, _ = demo
    page = (out / "report" / "index.html").read_text()
    for tag in ("<h2>Provenance</h2>", "<h2>Tables</h2>", "<h2>Plots</h2>", "<h2>Episodes", 'class="side"',
                "Observations in order", "best in its column"):
        assert tag in page, tag
    srcs = re.findall(r'<img src="([^"]+)"', page)
    assert len(srcs) >= 10 and all(s.startswith("data:image/png;base64,") for s in srcs)
    for s in srcs:
        Image.open(io.BytesIO(base64.b64decode(s.split(",", 1)[1]))).verify()
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("chromium not installed: checked the HTML's structure only")
    dom = subprocess.run(
        [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={out / 'chromium'}", "--virtual-time-budget=5000",
         "--dump-dom", (out / "report" / "index.html").as_uri()],
        capture_output=True, text=True, timeout=120,
    ).stdout
    m = re.search(r'data-images="(\d+)" data-decoded="(\d+)"', dom)
    assert m, dom[:500]
    assert int(m.group(1)) == len(srcs) and int(m.group(2)) == len(srcs)
