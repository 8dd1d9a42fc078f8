"""The error every dataset reader raises for bad input, and atomic file writes."""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any


class DatasetError(ValueError):
    """Bad dataset input; the message names the file and the field."""

    def __init__(self, path: str | Path, field: str, problem: str) -> None:
        self.path = str(path)
        self.field = field
        self.problem = problem
        where = f"{self.path}: {field}" if field else self.path
        super().__init__(f"{where}: {problem}")


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "wb", **kwargs: Any) -> Iterator[IO]:
    """A new file that replaces ``path`` (``os.replace``) when the block ends without an error.

    The temp file sits in the same folder (``.<name>.<random>.tmp``) and is
    created like ``open()`` creates files, mode 0666 minus the umask, so a
    shared root stays readable by the group or others when the umask allows
    (``tempfile.mkstemp`` would make it 0600). On an error it is removed and
    ``path`` is left as it was; an ``OSError`` names ``path`` (not the temp
    file, nor a folder on the way that could not be made). ``mode`` is
    ``"wb"`` or ``"w"`` (then pass ``encoding``, ``newline`` as for ``open``).
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode must be 'w' or 'wb', not {mode!r}")
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:  # a file where the folder should be: what open() says, naming the file meant
        raise OSError(errno.ENOTDIR, os.strerror(errno.ENOTDIR), str(path)) from None
    except OSError as e:
        raise _naming(e, path) from e
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    while True:
        tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}.tmp"
        try:
            fd = os.open(tmp, flags, 0o666)
            break
        except FileExistsError:  # another writer's temp file: draw another name
            continue
        except OSError as e:
            raise _naming(e, path) from e
    try:
        with os.fdopen(fd, mode, **kwargs) as f:
            yield f
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(e, OSError) and e.filename in (None, str(tmp)):
            raise _naming(e, path) from e  # e.g. disk full while writing: name the file meant
        raise


def _naming(e: OSError, path: Path) -> OSError:
    """The same error (same subclass) naming ``path`` instead of a temp file."""
    return OSError(e.errno, e.strerror or str(e), str(path))


def atomic_write(path: str | Path, data: bytes | str) -> None:
    """Write ``data`` (``str`` as UTF-8) to ``path`` atomically (see ``atomic_open``)."""
    raw = data.encode("utf-8") if isinstance(data, str) else data
    with atomic_open(path, "wb") as f:
        f.write(raw)
