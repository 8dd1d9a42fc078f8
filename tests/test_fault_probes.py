"""Every fault probe of ``tests/fault_probes`` as its own test (``benchmarks/faults.py`` runs the same)."""

from __future__ import annotations

import pytest

from tests.fault_probes import discover, fault_of, modules

PROBES = discover()


def test_the_probe_modules_are_found():
    assert {"bench", "store"} <= set(modules())
    assert all(fault_of(p) and p.__doc__ for _, p in PROBES), "every probe says what fault it sets up"


@pytest.mark.parametrize("probe", [p for _, p in PROBES], ids=[name for name, _ in PROBES])
def test_fault_is_handled(probe, tmp_path):
    probe(tmp_path)
