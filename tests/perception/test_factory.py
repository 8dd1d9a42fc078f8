"""Perception factory: names -> backends, clear errors, and the shared CLI options."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from cgb.cli._perception import config_from_options, with_perception_options
from cgb.perception import factory
from cgb.perception.base import Perception
from cgb.perception.factory import PerceptionConfig, PerceptionConfigError, build_perception

LABELS = {"scan-a": {1: "chair", 2: "table"}}


def test_default_is_the_oracle_with_vlm_noise():
    p = build_perception(labels=LABELS)
    assert isinstance(p, Perception)
    from cgb.perception.oracle import OracleDetector, OracleSegmenter, OracleVLM

    assert isinstance(p.vlm, OracleVLM) and isinstance(p.detector, OracleDetector)
    assert isinstance(p.segmenter, OracleSegmenter)
    assert p.name == "oracle/vlm"  # one name when all three backends agree
    assert p.vlm.labels is LABELS and p.detector.labels is LABELS
    # Without any oracle component the noise default is none (it would apply to nothing).
    assert PerceptionConfig(vlm="openai", detector="gdino", segmenter="sam").noise == "none"
    assert build_perception(PerceptionConfig(detail="low"), labels=LABELS).vlm.name == "oracle/vlm/low"


def test_noise_and_seed_reach_the_oracle_components():
    cfg = PerceptionConfig(noise="paper", seed=5)
    p = build_perception(cfg, labels=LABELS)
    assert p.vlm.noise.name == "paper" and p.segmenter.noise.name == "paper"
    assert p.vlm.seed == p.detector.seed == p.segmenter.seed == 5
    assert build_perception(cfg, labels=LABELS, seed=11).detector.seed == 11


def test_openai_vlm_resolves_without_network(tmp_path):
    from cgb.perception.openai_vlm import OpenAIVLM

    p = build_perception(
        PerceptionConfig(vlm="openai:gpt-4o", base_url="http://localhost:9/v1", detail="low", cache="off"),
        labels=LABELS,
    )
    assert isinstance(p.vlm, OpenAIVLM)
    assert p.vlm.model == "gpt-4o" and p.vlm.detail == "low" and p.vlm.base_url == "http://localhost:9/v1"
    assert p.vlm.cache is None
    d = build_perception(PerceptionConfig(vlm="openai", cache=str(tmp_path / "c.sqlite")), labels=LABELS).vlm
    assert d.model == factory.DEFAULT_OPENAI_MODEL and d.cache is not None


def test_hf_backends_resolve_lazily():
    pytest.importorskip("torch")
    pytest.importorskip("transformers")
    from cgb.perception.hf_models import GroundingDinoDetector, SamSegmenter

    cfg = PerceptionConfig(vlm="openai:m", detector="gdino", segmenter="sam:/models/sam-local", cache="off")
    p = build_perception(cfg)  # no oracle: no labels needed; nothing is loaded yet
    assert isinstance(p.detector, GroundingDinoDetector) and isinstance(p.segmenter, SamSegmenter)
    assert p.detector.model == "IDEA-Research/grounding-dino-tiny"
    assert p.detector.box_threshold == 0.20 and p.detector.text_threshold == 0.25
    assert p.segmenter.model == "/models/sam-local" and p.segmenter._net is None
    assert build_perception(PerceptionConfig(detector="gdino:/x/y"), labels=LABELS).detector.model == "/x/y"


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"vlm": "gemini"}, r"vlm: unknown backend 'gemini'; choose one of oracle, openai"),
        ({"detector": "yolo"}, r"detector: unknown backend 'yolo'; choose one of oracle, gdino"),
        ({"segmenter": "sam2"}, r"segmenter: unknown backend 'sam2'; choose one of oracle, sam"),
        ({"detector": "oracle:strict"}, r"detector: backend 'oracle' takes no argument"),
        ({"detail": "auto"}, r"detail: must be one of low, high"),
        ({"noise": "heavy"}, r"noise: unknown preset 'heavy'"),
        ({"noise": "paper", "vlm": "openai", "detector": "gdino", "segmenter": "sam"}, r"oracle components only"),
        ({"base_url": "http://x"}, r"base_url: only used with --vlm openai"),
        ({"cache": " "}, r"cache: empty path"),
    ],
)
def test_bad_settings_name_the_field(kwargs, match):
    with pytest.raises(PerceptionConfigError, match=match):
        PerceptionConfig(**kwargs).validate()
    with pytest.raises(ValueError, match=match):  # build validates too
        build_perception(PerceptionConfig(**kwargs), labels=LABELS)


def test_oracle_needs_labels():
    with pytest.raises(PerceptionConfigError, match="labels: oracle perception needs the label map"):
        build_perception(PerceptionConfig(vlm="openai", cache="off"))


@pytest.mark.parametrize(
    "cfg, missing, hint",
    [
        (PerceptionConfig(detector="gdino"), "torch", r"detector: backend 'gdino' needs torch: pip install -e \.\[hf\]"),
        (PerceptionConfig(segmenter="sam"), "transformers", r"segmenter: backend 'sam' needs transformers: "),
        (PerceptionConfig(vlm="openai", cache="off"), "openai", r"vlm: backend 'openai' needs openai: pip install -e \.\[openai\]"),
    ],
)
def test_missing_optional_packages_give_an_install_hint(monkeypatch, cfg, missing, hint):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == missing else real(name, *a))
    with pytest.raises(PerceptionConfigError, match=hint):
        build_perception(cfg, labels=LABELS)


def test_dict_round_trip():
    cfg = PerceptionConfig(vlm="openai:gpt-4.1", detail="low", noise="paper", cache="off", seed=3)
    d = cfg.to_dict()
    assert d["vlm"] == "openai:gpt-4.1" and d["seed"] == 3
    assert PerceptionConfig.from_dict(d) == cfg
    assert build_perception(d, labels=LABELS).vlm.detail == "low"
    with pytest.raises(PerceptionConfigError, match="unknown field"):
        PerceptionConfig.from_dict({**d, "temperature": 0.5})


def test_every_registered_backend_imports():
    for table in (factory.VLMS, factory.DETECTORS, factory.SEGMENTERS):
        for name, backend in table.items():
            if any(importlib.util.find_spec(p) is None for p in backend.requires):
                continue
            cls, arg = factory.load_backend("x", name, table)
            assert isinstance(cls, type) and arg is None


# -- CLI options ------------------------------------------------------------------


def _app() -> typer.Typer:
    app = typer.Typer()

    @app.command("demo")
    @with_perception_options
    def demo(
        bench: Path = typer.Argument(...), n: int = typer.Option(1, "--n"), **perception_params: Any
    ) -> None:
        """Demo command."""
        try:
            cfg = config_from_options(**perception_params)
        except ValueError as exc:
            raise typer.BadParameter(str(exc)) from exc
        typer.echo(f"{bench} {n} {cfg.to_dict()}")

    @app.command("other")
    def other() -> None:
        """Keeps Typer in multi-command mode."""

    return app


def test_cli_options_build_a_config():
    res = CliRunner().invoke(_app(), [
        "demo", "B", "--n", "2", "--vlm", "openai:gpt-4o", "--base-url", "http://h/v1", "--image-detail", "low",
        "--detector", "gdino:/m", "--segmenter", "sam", "--vlm-cache", "off",
    ])
    assert res.exit_code == 0, res.output
    out = res.output
    assert out.startswith("B 2 ") and "'vlm': 'openai:gpt-4o'" in out and "'cache': 'off'" in out
    assert "'detector': 'gdino:/m'" in out and "'base_url': 'http://h/v1'" in out
    res = CliRunner().invoke(_app(), ["demo", "B"])
    assert "'vlm': 'oracle'" in res.output and "'noise': 'vlm'" in res.output
    help_text = CliRunner().invoke(_app(), ["demo", "--help"]).output
    for flag in ("--vlm", "--base-url", "--image-detail", "--detector", "--segmenter", "--noise", "--vlm-cache"):
        assert flag in help_text
    # The old spelling still works for one release, with a deprecation line.
    res = CliRunner().invoke(_app(), ["demo", "B", "--detail", "low"])
    assert res.exit_code == 0 and "'detail': 'low'" in res.output and "deprecated" in res.output


def test_cli_errors_name_the_flag():
    with pytest.raises(PerceptionConfigError, match=r"^--vlm-cache: empty path"):
        config_from_options(vlm_cache=" ")
    with pytest.raises(PerceptionConfigError, match=r"^--detector: unknown backend"):
        config_from_options(detector="yolo")
    res = CliRunner().invoke(_app(), ["demo", "B", "--noise", "heavy"])
    assert res.exit_code != 0 and "--noise: unknown preset" in res.output


def test_decorator_checks_the_command_signature():
    with pytest.raises(TypeError, match="needs a \\*\\*perception_params"):
        with_perception_options(lambda bench: None)

    def clash(vlm: str = "x", **kw: Any) -> None: ...

    with pytest.raises(TypeError, match="clash"):
        with_perception_options(clash)
