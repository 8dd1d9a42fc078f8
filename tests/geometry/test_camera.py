from __future__ import annotations

import math

import numpy as np
import pytest

from cgb.geometry import Intrinsics, look_at, pose_from_yaw_pitch


def test_scannet_defaults():
    k = Intrinsics.scannet()
    assert (k.width, k.height, k.fx, k.fy, k.cx, k.cy) == (1296, 968, 1169.6, 1167.1, 646.3, 489.9)
    assert k.K[0, 2] == 646.3 and k.K[2, 2] == 1


def test_scaled_pixel_centres():
    k = Intrinsics(160, 120, 100.0, 100.0, 79.5, 59.5)  # principal point at the image centre
    s = k.scaled(80, 60)
    assert (s.width, s.height) == (80, 60)
    assert s.fx == pytest.approx(50) and s.fy == pytest.approx(50)
    assert s.cx == pytest.approx(39.5) and s.cy == pytest.approx(29.5)  # still the centre
    # A ray projects to the same relative image position at both resolutions.
    pose = pose_from_yaw_pitch([0, 0, 0], 0.0)
    pt = np.array([[2.0, -0.3, 0.2]])
    uv1, _ = k.project(pt, pose)
    uv2, _ = s.project(pt, pose)
    assert np.allclose((uv1 + 0.5) / [160, 120], (uv2 + 0.5) / [80, 60])
    assert Intrinsics.from_dict(k.to_dict()) == k


def test_invalid_intrinsics():
    with pytest.raises(ValueError):
        Intrinsics(0, 10, 1, 1, 0, 0)
    with pytest.raises(ValueError):
        Intrinsics(10, 10, float("nan"), 1, 0, 0)


def test_principal_point_and_depth():
    k = Intrinsics(96, 72, 80.0, 80.0, 47.5, 35.5)
    pose = look_at([1, 2, 1.5], [1, 5, 1.5])  # looking along +y
    uv, z = k.project(np.array([[1, 5, 1.5], [1, 0, 1.5]]), pose)
    assert np.allclose(uv[0], [47.5, 35.5])
    assert z[0] == pytest.approx(3.0)
    assert z[1] < 0  # behind the camera
    assert not k.in_image(uv, z)[1]


def test_project_backproject_round_trip():
    k = Intrinsics(96, 72, 80.0, 82.0, 47.2, 36.1)
    pose = pose_from_yaw_pitch([0.3, -0.2, 1.4], math.radians(70), math.radians(-15))
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 4.0, size=(72, 96)).astype(np.float32)
    depth[::7, ::5] = 0  # holes are skipped
    pts = k.backproject(depth, pose)
    assert len(pts) == int((depth > 0).sum())
    uv, z = k.project(pts, pose)
    vs, us = np.nonzero(depth > 0)
    assert np.allclose(uv, np.stack([us, vs], axis=1), atol=1e-3)
    assert np.allclose(z, depth[vs, us], atol=1e-4)
    mask = np.zeros_like(depth, dtype=bool)
    mask[10:20, 30:40] = True
    assert len(k.backproject(depth, pose, mask)) == int((mask & (depth > 0)).sum())
    with pytest.raises(ValueError):
        k.backproject(depth[:10])


def test_pixel_rays_match_backprojection():
    k = Intrinsics(32, 24, 30.0, 30.0, 15.5, 11.5)
    rays = k.pixel_rays()
    cam = k.backproject(np.ones((24, 32), np.float32))
    assert np.allclose(rays.reshape(-1, 3), cam, atol=1e-6)
