"""One perception spelling: the same string means the same perception in the CLI, the API, config.json
and every result row (``cgb.perception.config``)."""

from __future__ import annotations

import importlib.util
import warnings

import pytest

from cgb.api import _perception_config
from cgb.cli._perception import config_from_options
from cgb.perception.config import PerceptionConfig, PerceptionConfigError, perception_config
from cgb.perception.factory import build_perception
from cgb.run.runner import RunConfig

GPT = "gpt-4.1-2025-04-14"
QWEN = "Qwen/Qwen2.5-VL-7B-Instruct"

SPELLINGS = [
    # (spelling, its canonical name = what results record, fields of the config it means)
    ("oracle", "oracle/vlm", {"vlm": "oracle", "noise": "vlm", "detail": "high"}),
    ("oracle/vlm", "oracle/vlm", {"vlm": "oracle", "noise": "vlm"}),
    ("oracle/none", "oracle/none", {"noise": "none"}),
    ("oracle/paper", "oracle/paper", {"noise": "paper", "detector": "oracle", "segmenter": "oracle"}),
    ("oracle/vlm/low", "vlm=oracle/vlm/low,det=oracle/vlm,seg=oracle/vlm", {"detail": "low", "noise": "vlm"}),
    ("openai", f"vlm=openai:{GPT}/high,det=oracle/vlm,seg=oracle/vlm", {"vlm": "openai", "noise": "vlm"}),
    (f"openai:{GPT}", f"vlm=openai:{GPT}/high,det=oracle/vlm,seg=oracle/vlm", {"vlm": f"openai:{GPT}"}),
    (f"openai:{QWEN}", f"vlm=openai:{QWEN}/high,det=oracle/vlm,seg=oracle/vlm", {"vlm": f"openai:{QWEN}"}),
    (f"openai:{QWEN}/low", f"vlm=openai:{QWEN}/low,det=oracle/vlm,seg=oracle/vlm",
     {"vlm": f"openai:{QWEN}", "detail": "low"}),
    ("openai:qwen2.5vl:7b", "vlm=openai:qwen2.5vl:7b/high,det=oracle/vlm,seg=oracle/vlm", {"vlm": "openai:qwen2.5vl:7b"}),
    (f"vlm=openai:{GPT}/high,det=oracle/vlm,seg=oracle/vlm", f"vlm=openai:{GPT}/high,det=oracle/vlm,seg=oracle/vlm",
     {"vlm": f"openai:{GPT}", "noise": "vlm"}),
    ("vlm=openai:m,det=oracle/paper", "vlm=openai:m/high,det=oracle/paper,seg=oracle/paper",
     {"vlm": "openai:m", "noise": "paper"}),
    ("det=oracle/paper", "oracle/paper", {"vlm": "oracle", "noise": "paper"}),
    ("seg=oracle,vlm=oracle,det=oracle", "oracle/vlm", {"noise": "vlm"}),
    ("vlm=openai:m,det=gdino:/models/g-dino,seg=sam", "vlm=openai:m/high,det=gdino:/models/g-dino,seg=sam:facebook/sam-vit-base",
     {"detector": "gdino:/models/g-dino", "segmenter": "sam", "noise": "none"}),
]

BAD = [
    ("", "empty"),
    ("oracle/heavy", "unknown noise preset 'heavy'"),
    ("oracle/vlm/auto", "detail must be one of low, high"),
    ("det=oracle/vlm/low", "detail goes with the VLM only"),
    ("vlm=oracle/paper,det=oracle/vlm", "one preset for every oracle component"),
    ("vlm=openai:m/low,vlm=oracle", "given twice"),
    ("gdino", "unknown backend 'gdino'"),
    ("vlm=oracle,camera=oracle", "is not ROLE=PART"),
    ("det=sam", "unknown backend 'sam'"),
    ("oracle:strict", "is not oracle"),
]

LABELS = {"scan-a": {1: "chair"}}


@pytest.mark.parametrize("spelling, name, fields", SPELLINGS, ids=[s[0] or "empty" for s in SPELLINGS])
def test_a_spelling_means_one_perception_everywhere(spelling, name, fields):
    cfg = perception_config(spelling)
    assert {k: getattr(cfg, k) for k in fields} == fields
    assert cfg.name == name  # provenance: the name every result row records
    assert perception_config(name).name == name  # ... which, typed in again, is the same perception
    assert config_from_options(perception=spelling) == cfg  # cgb run --perception
    if "=" not in spelling:
        assert config_from_options(vlm=spelling) == cfg  # cgb run --vlm (one part)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        assert _perception_config(spelling) == cfg  # the Python API
    run = RunConfig(bench=".", out=".", method="noop", perception=cfg)
    assert run.resolved()["perception_name"] == name  # config.json
    if "gdino" in spelling and importlib.util.find_spec("torch") is None:
        return
    if "openai" in spelling and importlib.util.find_spec("openai") is None:
        return
    built = build_perception(PerceptionConfig(**{**cfg.to_dict(), "cache": "off"} if "openai" in spelling
                                              else cfg.to_dict()), labels=LABELS)
    assert built.name == name  # the backends name themselves so


@pytest.mark.parametrize("spelling, match", BAD, ids=[b[0] or "empty" for b in BAD])
def test_a_bad_spelling_says_what_is_wrong(spelling, match):
    with pytest.raises(PerceptionConfigError, match=match):
        perception_config(spelling)
    with pytest.raises(PerceptionConfigError, match=r"^--perception '.*': .*" + match):
        config_from_options(perception=spelling)


def test_the_cli_flags_are_parts_of_one_spelling():
    assert config_from_options() == perception_config("oracle") == PerceptionConfig()
    assert config_from_options(vlm="oracle/paper") == perception_config("oracle/paper")
    assert config_from_options(vlm="openai:m", image_detail="low") == perception_config("openai:m/low")
    assert config_from_options(detector="gdino:/x", noise="paper") == perception_config("det=gdino:/x,seg=oracle/paper")
    with pytest.raises(PerceptionConfigError, match="--vlm: given twice"):
        config_from_options(perception="oracle/paper", vlm="openai:m")
    with pytest.raises(PerceptionConfigError, match="--noise: one preset"):
        config_from_options(vlm="oracle/paper", noise="vlm")
    with pytest.raises(PerceptionConfigError, match="--image-detail: given as high and low"):
        config_from_options(vlm="openai:m/low", image_detail="high")


@pytest.mark.parametrize("spelling, before", [
    ("oracle", "oracle/none"),
    (f"openai:{GPT}", f"vlm=openai:{GPT}/high,det=oracle/none,seg=oracle/none"),
])
def test_api_spellings_that_changed_meaning_say_so(spelling, before):
    with pytest.warns(FutureWarning, match=rf"means '{perception_config(spelling).name}'.*read it as '{before}'"):
        cfg = _perception_config(spelling)
    assert cfg.noise == "vlm"


@pytest.mark.parametrize("spelling", ["oracle/vlm", "oracle/none", f"openai:{QWEN}", "det=oracle/paper"])
def test_api_spellings_of_the_same_meaning_say_nothing(spelling):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _perception_config(spelling)
