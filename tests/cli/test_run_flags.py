from __future__ import annotations

import json

import pytest

from cgb.cli.run import ablation_options, check_memory_mode


@pytest.mark.parametrize(
    "args,expected",
    [
        ((False, False, None), {}),
        ((True, False, None), {"use_memory": False}),
        ((False, True, "single"), {"use_fallback": False, "projection": "single"}),
        ((True, True, "ring+filter"), {"use_memory": False, "use_fallback": False, "projection": "ring+filter"}),
    ],
)
def test_ablation_flags_become_method_options(args, expected):
    assert ablation_options(*args) == expected


def test_bad_projection_flag():
    with pytest.raises(ValueError, match="--projection"):
        ablation_options(False, False, "sphere")


def test_memory_mode_must_match_the_build(tmp_path):
    (tmp_path / "manifest.json").write_text(json.dumps({"memory": {"mode": "rendered"}}))
    check_memory_mode(tmp_path, "rendered")
    with pytest.raises(ValueError, match="cgb build ROOT OUT --memory real"):
        check_memory_mode(tmp_path, "real")
    with pytest.raises(ValueError, match="rendered | real"):
        check_memory_mode(tmp_path, "painted")
    with pytest.raises(ValueError, match="manifest not found"):
        check_memory_mode(tmp_path / "nope", "real")
