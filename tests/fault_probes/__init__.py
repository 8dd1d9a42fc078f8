"""Fault probes: one module per area, each exposing ``PROBES``.

A probe is a callable ``probe(tmp_path: pathlib.Path) -> None`` that sets up one
fault (a damaged benchmark, a foreign results store, a full disk, a kill, a
misbehaving server, ...) in ``tmp_path``, runs what a user would run, and raises
``AssertionError`` when the fault is NOT handled as the README promises. Its
docstring's first line is the fault. ``benchmarks/faults.py`` runs every probe
of every module and prints one line each; ``tests/test_fault_probes.py`` runs
them under pytest. Modules whose names start with ``_`` hold helpers.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable
from pathlib import Path

Probe = Callable[[Path], None]


def modules() -> list[str]:
    """Names of the probe modules of this package (``bench``, ``store``, ``vlm``, ...), sorted."""
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))


def discover(only: str | None = None) -> list[tuple[str, Probe]]:
    """``(module.probe_name, probe)`` of every probe, in module then listing order.

    ``only``: a module name (``store``), a probe's full name (``store.foreign_table``)
    or its own name (``foreign_table``).
    """
    found: list[tuple[str, Probe]] = []
    for name in modules():
        module = importlib.import_module(f"{__name__}.{name}")
        for probe in getattr(module, "PROBES", []):
            full = f"{name}.{probe.__name__}"
            if only in (None, name, full, probe.__name__):
                found.append((full, probe))
    return found


def fault_of(probe: Probe) -> str:
    """The fault a probe sets up: its docstring's first line."""
    return (probe.__doc__ or probe.__name__).strip().splitlines()[0]
