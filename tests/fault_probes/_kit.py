"""Helpers of the fault probes: the CLI in this process, one-line checks, small benchmarks and runs."""

from __future__ import annotations

import json
import shutil
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tests.benchmark.small_build import built_bench, cached_build  # noqa: F401 - re-exported for probes
from tests.run.benchfix import FACTORY, SIZE, make_bench


@dataclass
class Result:
    code: int
    stdout: str
    stderr: str
    exception: BaseException | None


def cli(*args: Any, env: dict[str, str] | None = None) -> Result:
    """``cgb ARGS`` in this process (a worker-free command line: pass ``-j 0`` to runs)."""
    from typer.testing import CliRunner

    from cgb.cli import app

    r = CliRunner().invoke(app, [str(a) for a in args], env=env)
    exc = r.exception if r.exception is not None and not isinstance(r.exception, SystemExit) else None
    return Result(r.exit_code, r.stdout, r.stderr, exc)


def one_line(r: Result, *needles: str, code: int = 2) -> str:
    """The single ``error:`` line on stderr, after checking the exit code and that each needle is in it."""
    assert r.exception is None, f"raised {type(r.exception).__name__}: {r.exception}"
    assert "Traceback" not in r.stdout + r.stderr, f"a traceback: {r.stderr[-400:]}"
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.code == code, f"exit {r.code}, not {code}: {(r.stderr or r.stdout)[-300:]}"
    assert len(lines) == 1 and lines[0].startswith("error: "), f"not one error line: {lines[:4]}"
    for needle in needles:
        assert needle in lines[0], f"{needle!r} not in {lines[0]!r}"
    return lines[0]


def edit_json(path: Path, **fields: Any) -> None:
    d = json.loads(path.read_text())
    d.update(fields)
    path.write_text(json.dumps(d))


def garble_same_size(path: Path, at: float = 0.5, n: int = 64) -> None:
    """Flip ``n`` bytes in the middle of ``path`` (its size stays)."""
    b = bytearray(path.read_bytes())
    start = int(len(b) * at)
    for i in range(start, min(start + n, len(b))):
        b[i] ^= 0x5A
    path.write_bytes(bytes(b))


def memory_dir(bench: Path) -> Path:
    """The first memory folder of a benchmark."""
    return sorted((bench / "memory").iterdir())[0]


_LOCK = threading.Lock()
_CACHE: dict[str, Path] = {}


def _cached(key: str, make) -> Path:
    with _LOCK:
        if key not in _CACHE:
            base = Path(tempfile.mkdtemp(prefix=f"cgb-probe-{key}-"))
            import atexit

            atexit.register(shutil.rmtree, base, True)
            _CACHE[key] = make(base)
        return _CACHE[key]


def tiny_bench(dst: Path) -> Path:
    """A private copy of ``tests.run.benchfix.make_bench`` (6 samples, 4 memory frames, no digests)."""
    src = _cached("tiny", lambda base: make_bench(base / "bench"))
    shutil.copytree(src, dst / "bench")
    return dst / "bench"


def run_args(bench: Path, out: Path, *extra: Any) -> list[Any]:
    """``cgb run`` of the lookaround method inline with the test perception at the test size."""
    return ["run", bench, "-o", out, "-j", "0", "--size", f"{SIZE[0]}x{SIZE[1]}", "--quiet", "-m", "lookaround",
            "--perception-factory", FACTORY, *extra]


def tiny_run(dst: Path) -> Path:
    """A private copy of a finished run (lookaround on ``tiny_bench``, 6 ok rows) at ``dst/run``."""
    def make(base: Path) -> Path:
        bench = make_bench(base / "bench")
        r = cli(*run_args(bench, base / "run"))
        assert r.code == 0, r.stderr
        return base / "run"

    src = _cached("run", make)
    shutil.copytree(src, dst / "run")
    return dst / "run"
