from __future__ import annotations

import numpy as np
import pytest

from cgb.geometry import (
    random_downsample,
    statistical_outlier_mask,
    statistical_outlier_removal,
    uniform_downsample,
    voxel_downsample,
)


def test_voxel_downsample_means_per_voxel():
    pts = np.array([[0.01, 0.01, 0.01], [0.03, 0.03, 0.03], [0.51, 0.0, 0.0]])
    out = voxel_downsample(pts, 0.1)
    assert len(out) == 2
    assert any(np.allclose(o, [0.02, 0.02, 0.02]) for o in out)
    assert len(voxel_downsample(np.zeros((0, 3)), 0.1)) == 0
    grid = np.stack(np.meshgrid(*[np.arange(10) * 0.01] * 3), -1).reshape(-1, 3)
    assert len(voxel_downsample(grid, 0.05)) == 8


def test_uniform_and_random_downsample():
    pts = np.arange(30, dtype=float).reshape(10, 3)
    assert np.array_equal(uniform_downsample(pts, 3), pts[[0, 3, 6, 9]])
    a = random_downsample(pts, 0.3, rng=1)
    b = random_downsample(pts, 0.3, rng=1)
    assert len(a) == 3 and np.array_equal(a, b)
    assert len(random_downsample(pts, 0.0)) == 1  # at least one point
    assert {tuple(p) for p in a} <= {tuple(p) for p in pts}


def test_outlier_removal_with_planted_outliers():
    rng = np.random.default_rng(0)
    cloud = rng.normal(scale=0.05, size=(500, 3))
    outliers = np.array([[2.0, 0, 0], [0, -3.0, 0], [1.5, 1.5, 1.5]])
    pts = np.vstack([cloud, outliers])
    mask = statistical_outlier_mask(pts, k=5, std_ratio=1.0)
    assert not mask[-3:].any()  # every planted outlier removed
    assert mask[:500].mean() > 0.8  # most of the cloud kept
    kept = statistical_outlier_removal(pts, k=5, std_ratio=1.0)
    assert len(kept) == mask.sum()
    assert np.abs(kept).max() < 1.0
    assert statistical_outlier_mask(pts[:4], k=5).all()  # too few points: keep all


def test_outlier_mask_matches_open3d():
    # ImportError too: open3d installed without the system libusb-1.0 it loads skips, saying so.
    o3d = pytest.importorskip("open3d", exc_type=ImportError)
    rng = np.random.default_rng(3)
    pts = rng.uniform(0, 1, (2000, 3)) ** 2  # uneven density: many borderline points
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    _, kept = pc.remove_statistical_outlier(nb_neighbors=5, std_ratio=1.0)
    want = np.zeros(len(pts), bool)
    want[np.asarray(kept)] = True
    assert np.array_equal(statistical_outlier_mask(pts, k=5, std_ratio=1.0), want)
