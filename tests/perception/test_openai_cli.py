"""``cgb vlm-check`` and ``cgb vlm-cache`` against the fake server."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from cgb.cli import app
from tests.perception.fake_openai import FakeOpenAIServer, error_body, fault, scripted

REPLY = '{"target_class": "lamp", "anchor_classes": ["nightstand", "bed"], "relation": "on", "conditions": []}'
SECRET = "sk-test-CLI-SECRET-999"


def test_vlm_check_and_cache(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)
    db = tmp_path / "c.sqlite"
    runner = CliRunner()
    with FakeOpenAIServer(scripted(REPLY)) as server:
        args = ["vlm-check", "--base-url", server.base_url, "--vlm-cache", str(db)]
        res = runner.invoke(app, [*args, "--json"])
        assert res.exit_code == 0, res.output
        doc = json.loads(res.output)
        assert doc["target_class"] == "lamp" and doc["usage"]["cached"] is False
        res = runner.invoke(app, args)
        assert res.exit_code == 0 and "(cached)" in res.output and "'lamp'" in res.output
        assert len(server.requests) == 1
    res = runner.invoke(app, ["vlm-cache", str(db), "--json"])
    assert res.exit_code == 0
    st = json.loads(res.output)
    assert st["rows"] == 1 and st["models"]["gpt-4.1-2025-04-14"]["prompt_tokens"] == 100
    assert runner.invoke(app, ["vlm-cache", str(tmp_path / "none.sqlite")]).exit_code != 0


def test_vlm_check_errors(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)
    runner = CliRunner()
    with FakeOpenAIServer(scripted(error_body(401, f"bad key {SECRET}"))) as server:
        res = runner.invoke(app, ["vlm-check", "--base-url", server.base_url, "--vlm-cache", "off"])
    assert res.exit_code == 2 and "OPENAI_API_KEY" in res.output and SECRET not in res.output
    with FakeOpenAIServer(scripted('{"target_class": "none"}')) as server:  # well-formed, unusable
        res = runner.invoke(app, ["vlm-check", "--base-url", server.base_url, "--vlm-cache", "off"])
    assert res.exit_code == 1 and "INVALID" in res.output
    with FakeOpenAIServer(scripted("no json")) as server:  # malformed: retried, then one line
        res = runner.invoke(app, ["vlm-check", "--base-url", server.base_url, "--vlm-cache", "off",
                                  "--max-retries", "1"])
    assert res.exit_code == 2 and "no usable reply after 2 attempts" in res.output and "not JSON" in res.output


def test_vlm_check_on_a_broken_body_is_one_line(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)
    runner = CliRunner()
    for mode in ("invalid_json", "html", "empty_choices"):
        with FakeOpenAIServer(scripted(fault(mode))) as server:
            res = runner.invoke(app, ["vlm-check", "--base-url", server.base_url, "--vlm-cache", "off",
                                      "--max-retries", "1"])
            url = server.base_url
        assert res.exit_code == 2, res.output
        assert "Traceback" not in res.output and res.exception is None or isinstance(res.exception, SystemExit)
        lines = [ln for ln in res.output.splitlines() if ln.strip()]
        assert len(lines) == 1 and url in lines[0] and "2 attempts" in lines[0], res.output
        assert len(server.requests) == 2
    res = runner.invoke(app, ["vlm-check", "--base-url", "http://127.0.0.1:9/v1", "--timeout", "0"])
    assert res.exit_code == 2 and "--timeout" in res.output
