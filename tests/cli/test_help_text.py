"""Every option's help text reaches ``--help`` whole: rich must not eat ``[extra]`` as a style tag."""

from __future__ import annotations

import re

import pytest
import typer.main
from typer.testing import CliRunner

from cgb.cli import app

_COMMAND = typer.main.get_command(app)
_NAMES = sorted(getattr(_COMMAND, "commands", {}))


def test_the_commands_are_found():
    assert {"build", "export", "run", "report"} <= set(_NAMES)


def _words(text: str) -> str:
    """Text without rich's box drawing and line wrapping."""
    return " ".join(re.sub(r"[\u2500-\u257f]", " ", text).split())


def _bracketed(help_text: str) -> list[str]:
    """The ``[...]`` spans of a help text as it should read (a ``\\[`` escape reads as ``[``)."""
    return re.findall(r"\[[^\]\s]*\]", help_text.replace("\\[", "["))


@pytest.mark.parametrize("name", _NAMES)
def test_bracketed_words_in_option_help_are_shown(name):
    cmd = _COMMAND.commands[name]
    wanted = [b for p in cmd.params for b in _bracketed(getattr(p, "help", None) or "")]
    out = _words(CliRunner().invoke(app, [name, "--help"], env={"COLUMNS": "100"}).output)
    missing = [b for b in wanted if b not in out.replace(" ", "")]
    assert not missing, f"cgb {name} --help drops {missing}"


def test_the_export_help_names_the_parquet_extra():
    out = _words(CliRunner().invoke(app, ["export", "--help"], env={"COLUMNS": "100"}).output)
    assert "pip install -e .[parquet]" in out
