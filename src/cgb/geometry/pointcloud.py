"""Small point-cloud helpers: downsampling and statistical outlier removal.

All take and return (N, 3) float arrays in metres; none modifies its input.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """One point per occupied voxel of side ``voxel`` metres: the mean of its points."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0 or voxel <= 0:
        return p.copy()
    keys = np.floor(p / voxel).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse, p)
    return sums / counts[:, None]


def uniform_downsample(points: np.ndarray, every_k: int) -> np.ndarray:
    """Every ``every_k``-th point (Open3D's uniform_down_sample)."""
    p = np.asarray(points).reshape(-1, 3)
    return p[:: max(1, int(every_k))].copy()


def random_downsample(points: np.ndarray, ratio: float, rng: np.random.Generator | int = 0) -> np.ndarray:
    """A random ``ratio`` share of the points (at least one if any), seeded."""
    p = np.asarray(points).reshape(-1, 3)
    if len(p) == 0:
        return p.copy()
    rng = np.random.default_rng(rng) if not isinstance(rng, np.random.Generator) else rng
    n = max(1, int(round(len(p) * float(np.clip(ratio, 0, 1)))))
    idx = np.sort(rng.choice(len(p), size=n, replace=False))
    return p[idx]


def statistical_outlier_mask(points: np.ndarray, k: int = 5, std_ratio: float = 1.0) -> np.ndarray:
    """(N,) bool inlier mask, Open3D's statistical outlier rule.

    A point is an outlier when its mean distance to its ``k`` nearest
    neighbours exceeds the mean of that quantity over all points by more than
    ``std_ratio`` (sample) standard deviations. As in Open3D's
    ``remove_statistical_outlier(nb_neighbors=k)``, the point itself is one of
    its ``k`` neighbours (distance 0).
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) <= k:
        return np.ones(len(p), dtype=bool)
    # Exact k-NN either way; an unbalanced tree builds faster and the query uses every core.
    dist, _ = cKDTree(p, balanced_tree=False, compact_nodes=False).query(p, k=k, workers=-1)
    mean_d = dist.mean(axis=1)
    return mean_d <= mean_d.mean() + std_ratio * mean_d.std(ddof=1)


def statistical_outlier_removal(points: np.ndarray, k: int = 5, std_ratio: float = 1.0) -> np.ndarray:
    """Points that pass ``statistical_outlier_mask``."""
    p = np.asarray(points).reshape(-1, 3)
    return p[statistical_outlier_mask(p, k, std_ratio)]
