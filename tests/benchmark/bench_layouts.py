"""Hand-built object layouts for the benchmark tests (box-shaped vertex sets)."""

from __future__ import annotations

import numpy as np

from cgb.geometry import Box3D
from cgb.scenes.categories import category_of
from cgb.scenes.model import ObjectInstance


def box_points(lo, hi, n: int = 9) -> np.ndarray:
    """(M, 3) float32 points on the surface of the box [lo, hi] (a grid per face)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    t = np.linspace(0, 1, n)
    g = np.stack(np.meshgrid(t, t, t, indexing="ij"), -1).reshape(-1, 3)
    g = g[np.any((g == 0) | (g == 1), axis=1)]
    return (lo + g * (hi - lo)).astype(np.float32)


def obj(oid: int, label: str, lo, hi) -> ObjectInstance:
    return ObjectInstance(oid, label, category_of(label), box_points(lo, hi))


def box(lo, hi) -> Box3D:
    return Box3D.from_min_max(lo, hi)
