"""Fault probes: every probe of every module of ``tests/fault_probes`` (damaged benchmarks, foreign stores,
full disks, kills, faulty VLM servers, ...), one line each.

Run: .venv/bin/python benchmarks/faults.py [--only NAME] [--list]

Each probe sets up one fault in a fresh temporary folder and checks that it is
handled as the README promises (one line naming the file and field, a recorded
failure, a refusal, nothing lost). Prints ``held`` or ``FAILED`` with the fault
(and, when it failed, why), then the totals; exits 1 when any probe failed.
``--only`` takes a module (``bench``), a probe (``bench.index_lists_fewer_frames``)
or a probe's own name.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help="a module, a probe (module.name) or a probe's own name")
    ap.add_argument("--list", action="store_true", help="list the probes and their faults, run nothing")
    args = ap.parse_args(argv)
    sys.path[:0] = [str(ROOT), str(ROOT / "src")]
    from tests.fault_probes import discover, fault_of

    probes = discover(args.only)
    if not probes:
        print(f"no probe matches {args.only!r}", file=sys.stderr)
        return 2
    width = max(len(name) for name, _ in probes)
    if args.list:
        for name, probe in probes:
            print(f"{name:<{width}}  {fault_of(probe)}")
        return 0
    failed = 0
    t0 = time.perf_counter()
    for name, probe in probes:
        tmp = Path(tempfile.mkdtemp(prefix="cgb-fault-"))
        start = time.perf_counter()
        try:
            probe(tmp)
            verdict, why = "held  ", ""
        except AssertionError as e:
            verdict, why = "FAILED", f" -- {' '.join(str(e).split())[:300] or 'assertion failed'}"
        except Exception as e:  # noqa: BLE001 - a probe that crashes did not show the fault handled
            tb = traceback.extract_tb(e.__traceback__)[-1]
            verdict, why = "FAILED", f" -- {type(e).__name__}: {' '.join(str(e).split())[:240]} " \
                                     f"({Path(tb.filename).name}:{tb.lineno})"
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        failed += verdict == "FAILED"
        print(f"{verdict} {name:<{width}}  {fault_of(probe)}{why} [{time.perf_counter() - start:.1f} s]",
              flush=True)
    print(f"{len(probes) - failed} of {len(probes)} held, {failed} failed ({time.perf_counter() - t0:.0f} s)")
    return 1 if failed else 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except BrokenPipeError:  # `| head`: the reader went away
        sys.exit(141)
