"""Folders that refuse writes: read-only or full, made real when the machine allows, else emulated.

``readonly_dir(path)`` and ``full_dir(path)`` are context managers yielding
``(path, how)``. Real: a read-only bind mount or a tiny full tmpfs (root with
mount rights), or ``chmod 555`` (a user other than root). Otherwise the
refusal is emulated at the OS-call boundary with an audit hook
(``sys.addaudithook``): every ``open`` for writing, ``mkdir``, rename and
SQLite connection under the folder fails with the errno a real one gives.
The code under test runs its real error paths either way (in this process:
use ``--workers 1`` / ``-j 0``).

``png_writes_fill_the_disk(monkeypatch)``: every matplotlib PNG write gets
part way, then fails as ``write()`` on a full disk does (an ``OSError``
naming no file), wherever the file is.

``killed_writer(folder, name)``: a real process killed (-9) half way through an
atomic write of ``folder/name``; returns the temp file it left.
``foreign_store(path, schema, *rows)``: a SQLite file of someone else's schema.
"""

from __future__ import annotations

import contextlib
import errno
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

_DENIED: list[tuple[str, int]] = []  # (folder prefix, errno) while a context is active
_HOOKED = False

_WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND | os.O_TRUNC


def _under(path: object) -> tuple[str, int] | None:
    if isinstance(path, int) or path is None:
        return None
    text = os.fsdecode(path) if isinstance(path, bytes) else str(path)
    if text.startswith("file:"):
        if "mode=ro" in text or "immutable=1" in text:
            return None
        text = text[5:].split("?")[0]
    full = os.path.abspath(text)
    for prefix, code in _DENIED:
        if full == prefix or full.startswith(prefix + os.sep):
            return full, code
    return None


def _hook(event: str, args: tuple) -> None:
    if not _DENIED:
        return
    hit = None
    if event == "open":
        path, mode, flags = args
        writing = (mode is not None and any(c in str(mode) for c in "wax+")) or bool((flags or 0) & _WRITE_FLAGS)
        hit = _under(path) if writing else None
    elif event in ("os.mkdir", "os.rename", "os.remove", "os.rmdir", "sqlite3.connect"):
        hit = _under(args[1] if event == "os.rename" else args[0])
    if hit is not None:
        raise OSError(hit[1], os.strerror(hit[1]), hit[0])


@contextlib.contextmanager
def _emulated(path: Path, code: int) -> Iterator[None]:
    global _HOOKED
    if not _HOOKED:
        sys.addaudithook(_hook)
        _HOOKED = True
    entry = (os.path.abspath(path), code)
    _DENIED.append(entry)
    try:
        yield
    finally:
        _DENIED.remove(entry)


def _run(*cmd: str) -> bool:
    return subprocess.run(cmd, capture_output=True).returncode == 0


@contextlib.contextmanager
def readonly_dir(path: Path, *, emulate: bool = False) -> Iterator[tuple[Path, str]]:
    """``path`` (created, contents kept) made read-only for the duration (``emulate``: never for real)."""
    path.mkdir(parents=True, exist_ok=True)
    if emulate:
        pass
    elif os.geteuid() != 0:
        modes = {p: p.stat().st_mode for p in [path, *path.rglob("*")] if p.is_dir()}
        for p in modes:
            p.chmod(0o555)
        try:
            yield path, "chmod"
        finally:
            for p, m in modes.items():
                p.chmod(m)
        return
    elif _run("mount", "--bind", str(path), str(path)):
        if _run("mount", "-o", "remount,ro,bind", str(path)):
            try:
                yield path, "mount"
            finally:
                _run("umount", str(path))
            return
        _run("umount", str(path))
    with _emulated(path, errno.EROFS):
        yield path, "emulated"


@contextlib.contextmanager
def full_dir(path: Path, free_kb: int = 8, *, emulate: bool = False) -> Iterator[tuple[Path, str]]:
    """A folder ``path`` on a device with about ``free_kb`` KB left (write into a subfolder)."""
    path.mkdir(parents=True, exist_ok=True)
    if not emulate and os.geteuid() == 0 and _run("mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(path)):
        try:
            with open(path / ".fill", "wb") as f, contextlib.suppress(OSError):
                f.write(b"\0" * ((256 - free_kb) * 1024))
            yield path, "tmpfs"
        finally:
            _run("umount", str(path))
        return
    with _emulated(path, errno.ENOSPC):
        yield path, "emulated"


def png_writes_fill_the_disk(monkeypatch) -> None:
    """Every PNG matplotlib writes fails part way with ENOSPC, naming no file (as ``write()`` does)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    def print_png(self, f, *args, **kwargs):
        f.write(b"\x89PNG\r\n\x1a\n partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(FigureCanvasAgg, "print_png", print_png)


def killed_writer(folder: Path, name: str) -> Path:
    """Start a process that opens ``atomic_open(folder/name)``, writes half, and is killed by SIGKILL."""
    code = ("import os, sys\nfrom cgb.scenes.errors import atomic_open\ncm = atomic_open(sys.argv[1], 'w')\n"
            "f = cm.__enter__()\nf.write('half written'); f.flush()\nos.kill(os.getpid(), 9)\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    before = set(folder.iterdir())
    p = subprocess.run([sys.executable, "-c", code, str(folder / name)], env=env, capture_output=True, timeout=60)
    assert p.returncode == -9, p.stderr[-300:]
    (left,) = [f for f in set(folder.iterdir()) - before if f.name.endswith(".tmp")]
    return left


def foreign_store(path: Path, schema: str, *rows: tuple) -> Path:
    """``path`` (a ``results.sqlite``) created with ``schema`` (one ``CREATE TABLE``) and ``rows``."""
    import sqlite3

    path.parent.mkdir(parents=True, exist_ok=True)
    db = sqlite3.connect(path)
    db.execute(schema)
    table = schema.split()[2]
    for r in rows:
        db.execute(f"INSERT INTO {table} VALUES ({', '.join('?' * len(r))})", r)
    db.commit()
    db.close()
    return path
