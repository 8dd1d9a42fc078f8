"""The package's version and where its code lives (its own module: whatever needs it imports nothing else)."""

from __future__ import annotations

from pathlib import Path

__version__ = "0.1.0"

PACKAGE_DIR = Path(__file__).resolve().parent
"""The folder of the ``cgb`` package (``src/cgb`` in a checkout)."""
