"""Every method end to end on a built synthetic benchmark: oracle perception and a chat-model server."""

from __future__ import annotations

import json
import re

import pytest

from cgb.benchmark.samples import read_samples
from cgb.memory.reader import MemoryStore
from cgb.perception.factory import PerceptionConfig
from cgb.perception.lenient_json import parse_json_object
from cgb.run.runner import RunConfig, run
from cgb.run.store import ResultStore
from tests.perception.fake_openai import FakeOpenAIServer, kind_of, request_text

METHODS = ("wg", "crg", "mog", "crop3d", "mcg", "cag")


def _run(bench, out, method, perception, **kw):
    cfg = RunConfig(bench=bench, out=out, method=method, perception=perception, workers=0, **kw)
    outcome = run(cfg, progress=False)
    return outcome, ResultStore(out / "results.sqlite").rows()


@pytest.mark.slow
@pytest.mark.parametrize("method", METHODS)
def test_method_under_the_oracle_accounts_costs_by_definition(tiny_bench, tmp_path, method):
    outcome, rows = _run(tiny_bench, tmp_path / method, method, PerceptionConfig(noise="none"))
    assert outcome.failed == 0 and rows, [r.get("error") for r in rows]
    samples = {s.sample_id: s for s in read_samples(tiny_bench / "samples.jsonl")}
    for r in rows:
        assert r["status"] == "ok" and r["perception"] == "oracle/none"
        assert len(r["trajectory"]) == r["actions"] + 1
        assert isinstance(r["modules"], dict) and r["modules"]["query_analysis"] is True
        if method == "crg":
            assert r["actions"] == 18 and r["trans_s"] == 0 and r["rot_s"] > 0
        if method == "mog":
            assert r["actions"] == 0 and r["total_s"] == 0
        if method == "wg":
            seq = MemoryStore(tiny_bench / "memory" / samples[r["sample_id"]].current_scan)
            assert r["actions"] == len(seq)
        if method == "crop3d":
            assert r["actions"] == 18
        if method in ("mcg", "cag"):
            assert r["modules"]["classification"] is True
            assert 0 < r["actions"] < 120
    # Perfect perception finds most targets with MCG and CAG; WG, which grounds in the one image it
    # picks among ~150 views, misses more of the merged-category tables (6 of 14 found here).
    if method in ("wg", "mcg", "cag"):
        assert sum(r["iou"] >= 0.25 for r in rows) >= len(rows) / (3 if method == "wg" else 2)


def scripted_chat(samples_by_query):
    """Answers every question kind from the example in its own prompt, with valid ids filled in."""

    def respond(body):
        kind, text = kind_of(body), request_text(body)
        example = text[text.index("Answer with a JSON object"):]
        data, _ = parse_json_object(example[example.index("{"):])
        ids = re.search(r"(?:\(ids: |Candidate view ids: )([\d, ]+)", text)
        valid = [int(v) for v in ids.group(1).replace(" ", "").split(",") if v] if ids else []
        for k, v in list(data.items()):
            if k == "object_id" or not valid:
                continue
            if k.endswith("_id") or k == "unique_question":
                data[k] = valid[0] if v != -1 else -1
            elif k.endswith("_ids"):
                data[k] = valid[:3]
        if kind == "query_analysis":
            s = next(s for q, s in samples_by_query.items() if q in text)
            data.update(target_class=s.target_label, anchor_classes=s.anchor_labels)
        if kind == "category_judge":
            data["matching"] = []
        return json.dumps(data)

    return respond


@pytest.mark.slow
@pytest.mark.parametrize("method", METHODS)
def test_method_through_an_openai_compatible_server(tiny_bench, tmp_path, method, monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test-not-a-real-key-000")
    samples = read_samples(tiny_bench / "samples.jsonl")[:2]
    with FakeOpenAIServer(scripted_chat({s.utterance: s for s in samples})) as server:
        perception = PerceptionConfig(vlm="openai:gpt-4.1-2025-04-14", base_url=server.base_url, cache="off")
        outcome, rows = _run(tiny_bench, tmp_path / method, method, perception,
                             samples=[s.sample_id for s in samples])
        assert not server.errors, server.errors
    assert outcome.failed == 0, [r.get("error") for r in rows]
    assert len(rows) == 2
    for r in rows:
        assert r["perception"].startswith("vlm=openai:gpt-4.1-2025-04-14/high")
        assert r["vlm_calls"] >= 1 and r["prompt_tokens"] > 0
    # A method may stop after the query analysis when no view shows the target class (CRG's
    # 18 central views at 96x72 can miss a small lamp); the pair still asks the server more.
    assert sum(r["vlm_calls"] for r in rows) >= 3
    assert all(req.body["model"] == "gpt-4.1-2025-04-14" for req in server.requests)
    assert "sk-test-not-a-real-key" not in json.dumps(rows, default=str)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["crg", "mcg", "cag"])
def test_method_with_groundingdino_and_sam_from_local_folders(tiny_bench, tmp_path, method, monkeypatch):
    """The HF backends wired into a method run (tiny random models saved locally; nothing downloaded)."""
    pytest.importorskip("transformers")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    from tests.perception.tiny_hf import save_tiny_models

    gdino, sam = save_tiny_models(tmp_path / "models")
    sample = read_samples(tiny_bench / "samples.jsonl")[0]
    perception = PerceptionConfig(detector=f"gdino:{gdino}", segmenter=f"sam:{sam}")
    outcome, rows = _run(tiny_bench, tmp_path / method, method, perception, samples=[sample.sample_id])
    assert outcome.failed == 0, [r.get("error") for r in rows]
    (row,) = rows
    assert "det=gdino" in row["perception"] and "seg=sam" in row["perception"]
    assert row["actions"] > 0 and row["modules"]["query_analysis"] is True


# One switch per component (the finer options are driven path by path in test_cag_paths.py).
CAG_ABLATIONS = [
    {"change_check": "off"}, {"change_check": "compare"}, {"memory_fusion": False}, {"views": "ring"},
    {"early_stop": False}, {"route": False}, {"joint_check": False}, {"relation_check": False},
]


@pytest.mark.slow
def test_cag_ablations_run_and_are_labelled_rows(tiny_bench, tmp_path):
    """Every CAG ablation runs under the oracle, is recorded under its own name, and reports as its own row."""
    from cgb.report import tables as R

    sample = read_samples(tiny_bench / "samples.jsonl")[0]
    runs = []
    for i, options in enumerate(CAG_ABLATIONS):
        out = tmp_path / f"abl{i}"
        cfg = RunConfig(bench=tiny_bench, out=out, method="cag", method_options=options,
                        perception=PerceptionConfig(noise="paper"), workers=0, samples=[sample.sample_id])
        outcome = run(cfg, progress=False)
        rows = ResultStore(out / "results.sqlite").rows()
        assert outcome.failed == 0, [r.get("error") for r in rows]
        assert rows[0]["status"] == "ok" and rows[0]["modules"]["query_analysis"] is True
        runs.append(R.load_run(out))
    labels = [it.label for it in R.summaries(runs)]
    assert len(set(labels)) == len(CAG_ABLATIONS)
    for label, options in zip(labels, CAG_ABLATIONS, strict=True):
        (key, value), = options.items()
        assert label.startswith("cag") and f"{key}={value}" in label, label
