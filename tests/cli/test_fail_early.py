"""``cgb run`` checks its whole configuration before the first sample, and reports failures as they happen."""

from __future__ import annotations

import json
import socket
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cgb.cli import app
from cgb.run.preflight import failure_kind, failure_line, failure_where, looks_like_path
from cgb.run.store import ResultStore
from tests.run.benchfix import FACTORY, make_bench

NO_KEY = {"OPENAI_API_KEY": ""}


@pytest.fixture(scope="module")
def bench(tmp_path_factory) -> Path:
    return make_bench(tmp_path_factory.mktemp("bench"))


def _run(bench: Path, out: Path, *extra: str, env: dict | None = None, factory: bool = True):
    args = ["run", str(bench), "-o", str(out), "-j", "0", "--size", "96x72", "--quiet", *extra]
    if factory:
        args += ["--perception-factory", FACTORY]
    return CliRunner().invoke(app, args, env=env)


def one_line(r, code: int = 2) -> str:
    assert r.exit_code == code, r.output
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: ")
    return lines[0]


def test_openai_without_a_key_stops_before_any_sample(bench, tmp_path):
    r = _run(bench, tmp_path / "o", "-m", "lookaround", "--vlm", "openai:gpt-4.1-2025-04-14",
             env=NO_KEY, factory=False)
    line = one_line(r)
    assert "no API key" in line and "OPENAI_API_KEY" in line
    assert not (tmp_path / "o" / "results.sqlite").exists()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_named_server_that_does_not_answer(bench, tmp_path):
    url = f"http://127.0.0.1:{_free_port()}/v1"
    r = _run(bench, tmp_path / "o", "-m", "lookaround", "--vlm", "openai:qwen", "--base-url", url,
             env=NO_KEY, factory=False)
    line = one_line(r)
    assert "--base-url" in line and "not reachable" in line


class _Models(BaseHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass

    def do_GET(self) -> None:  # noqa: N802
        body = json.dumps({"data": [{"id": "qwen2.5-vl-7b"}]}).encode()
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)


def test_a_server_that_does_not_serve_the_model(bench, tmp_path):
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), _Models)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    try:
        url = f"http://127.0.0.1:{httpd.server_address[1]}/v1"
        r = _run(bench, tmp_path / "o", "-m", "lookaround", "--vlm", "openai:gpt-4o", "--base-url", url,
                 env=NO_KEY, factory=False)
        line = one_line(r)
        assert "does not serve it" in line and "qwen2.5-vl-7b" in line
    finally:
        httpd.shutdown()
        httpd.server_close()


def test_a_detector_folder_that_does_not_exist(bench, tmp_path):
    r = _run(bench, tmp_path / "o", "-m", "lookaround", "--detector", f"gdino:{tmp_path}/no/such/model",
             factory=False)
    line = one_line(r)
    assert "--detector" in line and "not found" in line and "no/such/model" in line


def test_a_method_without_a_name(bench, tmp_path):
    (tmp_path / "nameless.py").write_text(
        "class Nameless:\n    def __init__(self, perception):\n        pass\n\n"
        "    def run(self, env):\n        return None\n")
    line = one_line(_run(bench, tmp_path / "o", "-m", f"{tmp_path / 'nameless.py'}:Nameless"))
    assert "--method" in line and "name" in line
    assert line.endswith("lacks 'name' or 'run(env)'"), line  # a message's own closing quote is kept


def test_unknown_method_and_bad_options(bench, tmp_path):
    assert "unknown method" in one_line(_run(bench, tmp_path / "o", "-m", "nosuch"))
    assert "bad options" in one_line(_run(bench, tmp_path / "o", "-m", "lookaround", "-O", "colour=red"))


def _break(bench: Path, tmp_path: Path, edit) -> Path:
    import shutil

    copy = tmp_path / "bench"
    shutil.copytree(bench, copy)
    edit(copy, next((copy / "memory").iterdir()))
    return copy


def test_benchmark_whose_intrinsics_disagree_with_its_images(bench, tmp_path):
    def edit(b: Path, mem: Path) -> None:
        k = json.loads((mem / "intrinsics.txt").read_text())
        k.update(width=1296, height=968)
        (mem / "intrinsics.txt").write_text(json.dumps(k))

    line = one_line(_run(_break(bench, tmp_path, edit), tmp_path / "o", "-m", "lookaround"))
    assert "intrinsics.txt" in line and "1296x968" in line


def test_benchmark_whose_manifest_disagrees_with_its_memory(bench, tmp_path):
    def edit(b: Path, mem: Path) -> None:
        m = json.loads((b / "manifest.json").read_text())
        m["memory"].update(width=324, height=242)
        (b / "manifest.json").write_text(json.dumps(m))

    line = one_line(_run(_break(bench, tmp_path, edit), tmp_path / "o", "-m", "lookaround"))
    assert "manifest.json" in line and "324x242" in line


def test_benchmark_with_a_missing_memory_folder(bench, tmp_path):
    import shutil

    line = one_line(_run(_break(bench, tmp_path, lambda b, mem: shutil.rmtree(mem)), tmp_path / "o",
                         "-m", "lookaround"))
    assert "memory folder missing" in line


def test_failures_are_printed_when_they_happen_and_counted(bench, tmp_path):
    out = tmp_path / "o"
    r = _run(bench, out, "-m", "tests.run.benchfix:FailOn", "-O", "word=lamp")
    assert r.exit_code == 1, r.output
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    first = [ln for ln in err if ln.startswith("error: sample")]
    assert len(first) == 1  # only the first failure is printed as it happens
    assert "benchfix.py:" in first[0] and "RuntimeError: planned failure" in first[0]
    assert "4 of 6 samples failed: 4 RuntimeError" in err[-1]
    with ResultStore(out / "results.sqlite") as s:
        assert sum(row["status"] != "ok" for row in s.rows()) == 4


def test_fail_fast_stops_at_the_first_failure(bench, tmp_path):
    out = tmp_path / "o"
    r = _run(bench, out, "-m", "tests.run.benchfix:FailOn", "-O", "word=the", "--fail-fast", "--json")
    assert r.exit_code == 1, r.output
    d = json.loads(r.stdout)
    assert d["stopped"] and d["done"] == 1 and d["failed"] == 1 and d["errors"] == {"RuntimeError": 1}
    assert "stopped at the first failure" not in r.stdout  # JSON mode prints JSON only


def test_failure_descriptions():
    tb = ('Traceback (most recent call last):\n  File "/x/src/cgb/run/tasks.py", line 170, in run_one\n'
          '  File "/x/src/cgb/perception/openai_vlm.py", line 140, in ask\nVLMError: no key\n')
    row = {"sample_id": "s1", "status": "failed", "error": "VLMError: no key", "traceback": tb}
    assert failure_kind(row) == "VLMError"
    assert failure_where(row) == "cgb.perception.openai_vlm:ask"
    assert failure_line(row) == "sample s1 failed in cgb.perception.openai_vlm:ask: VLMError: no key"
    user = {**row, "traceback": 'File "/home/me/mymethod.py", line 12, in run\n'}
    assert failure_where(user) == "mymethod.py:12"
    assert failure_kind({"error": "could not store the result row: x"}) == "error"


@pytest.mark.parametrize("arg,path", [
    ("/models/gdino", True), ("./gdino", True), ("~/m", True), ("a/b/c", True),
    ("IDEA-Research/grounding-dino-tiny", False), ("facebook/sam-vit-base", False),
])
def test_model_argument_path_or_hub_id(arg, path):
    assert looks_like_path(arg) is path
