"""Helpers shared by CLI commands."""

from __future__ import annotations

import functools
import json
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import typer


def fail(message: str, code: int = 2) -> None:
    """Print a one-line error to stderr and exit (no traceback for user errors)."""
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    raise typer.Exit(code)


def print_json(obj: Any) -> None:
    json.dump(obj, sys.stdout, indent=2, sort_keys=True, default=str)
    sys.stdout.write("\n")


def os_error_line(e: OSError) -> str:
    """``PATH: Read-only file system`` (the file and the reason, no errno noise)."""
    what = e.strerror or str(e)
    return f"{e.filename}: {what}" if e.filename else what


def check_out_dir(path: Path, flag: str = "--out", hint: str = "", *, create: bool = True) -> None:
    """Fail (one line, exit 2) unless ``path`` is, or can be made, a folder we may write in.

    Catches an existing file, a parent that cannot be created, and a read-only
    or foreign folder before any work is done; a disk that fills up later is
    reported by ``one_line_os_errors``. ``create=False``: a missing folder is
    left alone (the command reports it).
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        fail(f"{flag} {path}: exists and is not a folder")
    if not create and not path.exists():
        return
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as e:
        fail(f"{flag} {path}: cannot write there ({e.strerror or e}){hint}")


def _quiet_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's final flush cannot fail again."""
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # no real file descriptor (tests)
        pass


def one_line_os_errors(command: Callable) -> Callable:
    """Wrap a command so an ``OSError`` (disk full, folder made read-only, ...) ends it with one line, exit 2."""

    @functools.wraps(command)
    def run(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except BrokenPipeError:
            _quiet_stdout()  # the reader went away (`| head`): stop quietly, as Unix tools do
            raise typer.Exit(141) from None
        except OSError as e:
            fail(os_error_line(e))

    return run
