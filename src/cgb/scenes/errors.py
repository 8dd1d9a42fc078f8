"""The error every dataset reader raises for bad input, and atomic file writes."""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import re
import secrets
import socket
import stat
import time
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

    The temp file sits in the same folder (``.<name>.<pid>-<host>-<random>.tmp``,
    ``temp_name``; a kill -9 leaves it, and ``clean_stale_temps`` removes it later) and is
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
        tmp = path.parent / temp_name(path.name)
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


STALE_AFTER_S = 24 * 3600.0
"""Age past which a temp file whose writer cannot be checked (another host, an older version) is stale."""
_TEMP = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)-(?P<host>[0-9a-f]{4})-[0-9a-f]{8}\.tmp$")
_OLD_TEMP = re.compile(r"^\.(?P<name>.+)\.[0-9a-f]{8}\.tmp$")  # written before the pid was in the name


def _host_tag() -> str:
    return hashlib.sha1(socket.gethostname().encode()).hexdigest()[:4]


def temp_name(name: str) -> str:
    """``.<name>.<pid>-<host>-<random>.tmp``: whose it is, so a later cleaner can tell a dead writer's."""
    return f".{name}.{os.getpid()}-{_host_tag()}-{secrets.token_hex(4)}.tmp"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True  # another user's process (or cannot tell): alive
    return True


def clean_stale_temps(folder: str | Path, *, now: float | None = None) -> list[Path]:
    """Remove the temp files ``atomic_open`` left in ``folder`` when its writer was killed; returns them.

    Only files of our own naming (``temp_name``) are touched, never a subfolder's: one
    whose writer ran on this host and is gone, or one older than ``STALE_AFTER_S`` (its
    pid reused, another host's writer, a name without a pid). A live writer's file is
    kept. Errors are ignored: cleaning never stops a write.
    """
    folder = Path(folder)
    now = time.time() if now is None else now
    host = _host_tag()
    gone: list[Path] = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return gone
    for e in entries:
        m = _TEMP.match(e.name)
        if m is None and _OLD_TEMP.match(e.name) is None:
            continue
        try:
            st = e.stat(follow_symlinks=False)
            if not stat.S_ISREG(st.st_mode):
                continue
            age = now - st.st_mtime
            if m is not None and m["host"] == host:
                pid = int(m["pid"])
                stale = (pid != os.getpid() and not _alive(pid)) or age > STALE_AFTER_S
            else:
                stale = age > STALE_AFTER_S
            if stale:
                os.unlink(e.path)
                gone.append(Path(e.path))
        except OSError:
            continue
    return gone


def _naming(e: OSError, path: Path) -> OSError:
    """The same error (same subclass) naming ``path`` instead of a temp file."""
    return OSError(e.errno, e.strerror or str(e), str(path))


def atomic_write(path: str | Path, data: bytes | str) -> None:
    """Write ``data`` (``str`` as UTF-8) to ``path`` atomically (see ``atomic_open``)."""
    raw = data.encode("utf-8") if isinstance(data, str) else data
    with atomic_open(path, "wb") as f:
        f.write(raw)
