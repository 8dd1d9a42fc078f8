"""What pyproject.toml pins and configures (issue 25, item 7)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _requirement(name: str, deps: list[str]) -> Requirement:
    (req,) = [r for r in map(Requirement, deps) if r.name.lower() == name]
    return req


def test_pillow_is_pinned_to_the_version_whose_default_font_takes_a_size():
    """``ImageFont.load_default(size=)`` (stitched image labels) came in Pillow 10.1."""
    assert "load_default(size=" in (ROOT / "src/cgb/perception/stitching.py").read_text()
    spec = _requirement("pillow", PROJECT["project"]["dependencies"]).specifier
    assert not spec.contains("10.0.1") and spec.contains("10.1.0")


def test_every_test_has_a_timeout(request):
    """pytest-timeout is installed by the test extra and configured: a hung test fails, with stacks."""
    assert _requirement("pytest-timeout", PROJECT["project"]["optional-dependencies"]["test"])
    assert float(request.config.getini("timeout")) >= 60
    assert request.config.getini("timeout_method") == "thread"


def test_open3d_is_in_the_test_extra_with_its_system_library():
    """The Open3D cross-check of the outlier filter runs under ``make test``: open3d in the test extra
    (where wheels exist) and libusb-1.0, which it loads, among the test system packages."""
    req = _requirement("open3d", PROJECT["project"]["optional-dependencies"]["test"])
    assert req.marker is not None and req.marker.evaluate({"python_version": "3.11"})
    apt = re.search(r"^TEST_APT_PACKAGES := (.*)$", (ROOT / "Makefile").read_text(), re.M).group(1).split()
    assert "libusb-1.0-0" in apt
