"""2D -> 3D projection pieces on analytic depth images (no renderer needed)."""

from __future__ import annotations

import numpy as np
import pytest

from cgb.frame import Frame
from cgb.geometry import Box3D, Intrinsics, Pose, look_at
from cgb.methods.depth import denoise_depth
from cgb.methods.projection import (
    box_of,
    clean_cloud,
    mask_to_points,
    refine_mask,
    volume_filter,
)

K160 = Intrinsics.scannet().scaled(160, 120)


def plane_depth(k: Intrinsics, normal_cam, dist: float) -> np.ndarray:
    """Depth of the plane n . X = dist (camera frame) at every pixel, 0 where not in front."""
    rays = k.pixel_rays().astype(np.float64)
    denom = rays @ np.asarray(normal_cam, float)
    with np.errstate(divide="ignore"):
        z = dist / denom
    return np.where((denom > 1e-9) & (z > 0), z, 0).astype(np.float32)


def step_depth(h: int = 60, w: int = 80, near: float = 1.5, far: float = 3.0, col: int = 40) -> np.ndarray:
    d = np.full((h, w), far, np.float32)
    d[:, :col] = near
    return d


# -- denoise_depth ----------------------------------------------------------


def test_flat_plane_is_kept():
    d = np.full((30, 40), 2.0, np.float32)
    out = denoise_depth(d)
    assert np.all(out == 2.0)
    assert out.dtype == np.float32 and out is not d


@pytest.mark.parametrize("max_bend", [None, 0.002])
def test_flying_pixels_at_depth_edges_are_removed(max_bend):
    d = step_depth()
    rows = np.arange(0, 60, 3)
    d[rows, 39] = 2.2  # between the near (1.5) and far (3.0) sides
    d[rows + 1, 40] = 2.6
    out = denoise_depth(d, max_bend=max_bend)
    assert np.all(out[rows, 39] == 0) and np.all(out[rows + 1, 40] == 0)
    # Away from the edge nothing changes.
    assert np.all(out[:, :37] == 1.5) and np.all(out[:, 43:] == 3.0)


def test_slanted_plane_kept_by_planar_rule_but_not_by_stated_rule():
    # A wall at 55 degrees to the optical axis at 160 px: depth steps of 1-10 cm per pixel.
    n = np.array([np.sin(np.radians(55)), 0.0, np.cos(np.radians(55))])
    d = plane_depth(K160, n, 1.0)
    valid = d > 0.25
    assert valid.all() and d.max() < 15
    stated = denoise_depth(d, max_bend=None)
    planar = denoise_depth(d)
    assert (stated[valid] > 0).mean() < 0.5  # the stated rule erases most of the wall
    inner = valid.copy()
    inner[:, :2] = inner[:, -2:] = False
    assert (planar[inner] > 0).mean() > 0.99


def test_min_depth_and_isolated_pixels():
    d = np.zeros((5, 9), np.float32)
    d[2, 4] = 2.0  # isolated: both neighbours empty
    d[0, :] = 0.2  # too near
    d[4, :] = 1.0
    out = denoise_depth(d)
    assert out[2, 4] == 0 and np.all(out[0] == 0) and np.all(out[4] == 1.0)


def test_denoise_rejects_bad_shape():
    with pytest.raises(ValueError, match="denoise_depth"):
        denoise_depth(np.zeros((3, 4, 1)))


# -- refine_mask ------------------------------------------------------------


def test_refine_mask_keeps_two_largest_components_after_erosion():
    m = np.zeros((80, 120), bool)
    m[5:35, 5:35] = True  # 30x30
    m[5:25, 50:70] = True  # 20x20
    m[50:62, 80:92] = True  # 12x12, smallest
    out = refine_mask(m, erode_px=5, keep_components=2)
    assert out[20, 20] and out[15, 60] and not out[56, 86]
    # A 5 px kernel removes 2 px from every side.
    assert out[7, 7] and not out[6, 7] and out[32, 32] and not out[33, 32]
    assert out.sum() == 26 * 26 + 16 * 16


def test_refine_mask_does_not_erode_at_the_image_border():
    m = np.zeros((40, 40), bool)
    m[:, :20] = True  # cut by the left, top and bottom borders
    out = refine_mask(m, erode_px=7)
    assert out[0, 0] and out[39, 0] and out[20, 16] and not out[20, 17]


def test_refine_mask_keeps_small_objects():
    m = np.zeros((40, 40), bool)
    m[10:16, 10:16] = True  # smaller than the 15 px kernel
    out = refine_mask(m, erode_px=15)
    assert out.any() and out.sum() < m.sum() and not (out & ~m).any()
    assert not refine_mask(np.zeros((5, 5), bool)).any()


# -- back-projection, cleaning, boxes ---------------------------------------


def _front_frame(k: Intrinsics, depth: np.ndarray, pose: Pose | None = None) -> Frame:
    h, w = k.shape
    return Frame(np.zeros((h, w, 3), np.uint8), depth, pose or Pose.identity(), k)


def test_mask_to_points_matches_full_image_backprojection():
    k = K160
    rng = np.random.default_rng(1)
    depth = (2.0 + 0.5 * rng.random((120, 160))).astype(np.float32)
    depth[:, 60:] += 1.0
    depth[40:80, 50:90] = 1.2
    pose = look_at((0.5, -2.0, 1.3), (0.0, 1.0, 0.6))
    frame = _front_frame(k, depth, pose)
    mask = np.zeros((120, 160), bool)
    mask[30:90, 45:95] = True
    got = mask_to_points(frame, mask)
    want = k.backproject(denoise_depth(depth), pose, mask)
    assert got.dtype == np.float32 and got.shape == want.shape
    np.testing.assert_allclose(got, want, atol=1e-5)
    raw = mask_to_points(frame, mask, denoise=False)
    assert len(raw) == mask.sum() > len(got)
    assert mask_to_points(frame, np.zeros_like(mask)).shape == (0, 3)
    with pytest.raises(ValueError, match="mask shape"):
        mask_to_points(frame, mask[:10])


def test_box_of_a_front_facing_square():
    k = K160
    depth = np.zeros((120, 160), np.float32)
    depth[30:90, 40:120] = 2.0
    pts = mask_to_points(_front_frame(k, depth), depth > 0)
    box = box_of(pts)
    assert box is not None
    # No-hit neighbours are not compared, so the rim stays: 80 pixel centres span 79 px.
    assert box.size[2] == pytest.approx(0.0, abs=1e-6)
    assert box.size[0] == pytest.approx(79 / k.fx * 2.0, rel=1e-4)
    assert box.size[1] == pytest.approx(59 / k.fy * 2.0, rel=1e-4)
    assert box_of(np.zeros((0, 3))) is None
    assert box_of(np.array([[np.nan, 0, 0]])) is None
    assert box_of(np.ones((3, 3)), min_points=4) is None


def test_clean_cloud_removes_outliers_and_is_seeded():
    rng = np.random.default_rng(0)
    obj = rng.uniform(0, 0.5, (5000, 3))
    far = rng.uniform(3, 4, (20, 3))
    cloud = np.concatenate([obj, far])
    out = clean_cloud(cloud, downsample=None)
    assert out.dtype == np.float32
    assert np.all(out.max(axis=0) < 0.6)  # every far point went
    assert len(out) > 0.8 * len(obj)
    sub = clean_cloud(cloud, seed=3)
    assert 0.07 * len(cloud) < len(sub) <= 0.1 * len(cloud) + 1
    np.testing.assert_array_equal(sub, clean_cloud(cloud, seed=3))
    assert not np.array_equal(sub, clean_cloud(cloud, seed=4))
    assert clean_cloud(np.zeros((0, 3))).shape == (0, 3)


def test_volume_filter_drops_leading_oversized_clouds():
    rng = np.random.default_rng(0)

    def cube(side: float, n: int = 200) -> np.ndarray:
        return rng.uniform(0, side, (n, 3)).astype(np.float32)

    good = [cube(0.5), cube(0.48), cube(0.45)]
    huge, big = cube(2.0), cube(0.9)  # 64x and ~6x the good ones
    out = volume_filter([good[1], huge, good[0], big, good[2]])
    assert len(out) == 3
    vols = [Box3D.from_points(c).volume for c in out]
    assert vols == sorted(vols, reverse=True) and max(vols) < 0.2
    # Nothing to drop when volumes are close; empty clouds always go.
    assert len(volume_filter(good + [np.zeros((0, 3))])) == 3
    assert volume_filter([]) == []
    assert len(volume_filter([huge])) == 1
    # The ratio is inclusive: exactly 2.2x the next is dropped.
    a = np.array([[0, 0, 0], [2.2, 1, 1]], np.float32)
    b = np.array([[0, 0, 0], [1, 1, 1]], np.float32)
    assert len(volume_filter([a, b])) == 1 and len(volume_filter([a, b], ratio=2.3)) == 2
