"""Helpers shared by CLI commands: one-line errors, deprecated spellings, checks of numbers."""

from __future__ import annotations

import functools
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import typer

MAX_IMAGE_SIDE = 8192
"""Largest image side a command renders (a GL framebuffer limit on most drivers)."""


def fail(message: str, code: int = 2) -> None:
    """Print a one-line error to stderr and exit (no traceback for user errors)."""
    typer.secho(f"error: {' '.join(str(message).split())}", fg=typer.colors.RED, err=True)
    raise typer.Exit(code)


def error_text(e: BaseException) -> str:
    """The message of an exception; a ``KeyError``'s without the quotes its ``str`` adds."""
    if isinstance(e, KeyError) and len(e.args) == 1:
        return str(e.args[0])
    return str(e)


def warn(message: str) -> None:
    """One yellow line on stderr."""
    typer.secho(f"warning: {message}", fg=typer.colors.YELLOW, err=True)


def deprecated(old: str, new: str) -> None:
    """Say that a spelling still works for this release and what replaces it."""
    warn(f"{old} is deprecated and will be removed in the next release; use {new}")


def at_least(flag: str, value: int | float | None, minimum: int | float) -> None:
    """Fail (exit 2) when a given number is below ``minimum``."""
    if value is not None and value < minimum:
        fail(f"{flag} must be >= {minimum}, got {value}")


def choice(flag: str, value: str | None, choices: tuple[str, ...] | list[str]) -> None:
    """Fail (exit 2) when ``value`` is not one of ``choices``."""
    if value is not None and value not in choices:
        fail(f"{flag} must be one of {' | '.join(choices)}, got {value!r}")


def image_side(flag: str, value: int) -> None:
    """An image width or height: 8 .. MAX_IMAGE_SIDE pixels."""
    if not 8 <= value <= MAX_IMAGE_SIDE:
        fail(f"{flag} must be between 8 and {MAX_IMAGE_SIDE} pixels, got {value}")


def png_path(flag: str, path: Path) -> None:
    """An output that will be written as PNG must be named so."""
    if path.suffix.lower() != ".png":
        fail(f"{flag} {path}: the output is a PNG image; give a file name ending in .png")


def one_of_old_new(old_flag: str, old: Any, new_flag: str, new: Any) -> Any:
    """The value of a renamed option: the new spelling, else the old one (with a deprecation line)."""
    if old is None or old is False:
        return new
    if new is not None and new is not False and new != old:
        fail(f"give {new_flag} only (its old spelling {old_flag} says something else)")
    deprecated(old_flag, new_flag)
    return old


def print_json(obj: Any) -> None:
    """``--json`` output: strict JSON (a non-finite number is null, never a bare NaN)."""
    from cgb.run.store import dumps

    sys.stdout.write(dumps(obj, default=str, indent=2, sort_keys=True))
    sys.stdout.write("\n")


def os_error_line(e: OSError) -> str:
    """``PATH: Read-only file system`` (the file and the reason, no errno noise)."""
    what = e.strerror or str(e)
    return f"{e.filename}: {what}" if e.filename else what


STDOUT = "-"
"""``--out -``: standard output (the Unix convention), where the output is one text file (``cgb export``)."""


def is_stdout(path: Path | str | None) -> bool:
    """``path`` is ``-``: write to standard output."""
    return path is not None and str(path) == STDOUT


def not_stdout(flag: str, path: Path | str | None, what: str, instead: str) -> None:
    """Fail (one line, exit 2) when ``-`` is given for an output stdout cannot take (a folder, an image)."""
    if is_stdout(path):
        fail(f"{flag} -: stdout cannot take {what}; give {instead}")


def check_out_dir(path: Path, flag: str = "--out", hint: str = "", *, create: bool = True) -> None:
    """Fail (one line, exit 2) unless ``path`` is, or can be made, a folder we may write in.

    Catches ``-`` (``--out -`` is stdout elsewhere), an existing file, a parent
    that cannot be created, and a read-only or foreign folder before any work
    is done; a disk that fills up later is reported by ``one_line_os_errors``.
    ``create=False`` (a folder given as input, such as ``cgb stats ROOT``): a
    missing folder is left alone (the command reports it), and ``-`` is a name.
    """
    if create:
        not_stdout(flag, path, "a folder", "a folder name")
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
