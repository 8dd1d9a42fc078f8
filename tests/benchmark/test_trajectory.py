"""Scanning trajectories: inside the room, clear of furniture, handheld-like spacing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cgb.benchmark.trajectory import scan_trajectory, trajectory_for
from cgb.geometry import rotation_angle
from cgb.render.testing import box_room


def _scans():
    scans = [box_room()]
    synthetic = pytest.importorskip("cgb.scenes.synthetic.generator")
    scans += [synthetic.generate_scene(s).reference for s in (0, 1, 2)]
    return scans


@pytest.mark.parametrize("index", range(4))
def test_trajectory_is_plausible(index):
    scan = _scans()[index]
    poses = scan_trajectory(scan, seed=3)
    assert 80 <= len(poses) <= 300  # a 6 x 7 m living room loop takes ~260 frames
    pos = np.array([p.position for p in poses])
    assert np.all((pos[:, 2] >= 1.2) & (pos[:, 2] <= 1.7))
    pitch = np.degrees([p.pitch for p in poses])
    assert np.all((pitch >= -35) & (pitch <= 0.01))
    # Inside the walls' inner faces, and never over a furniture footprint.
    walls = [o.box for o in scan.objects.values() if o.label == "wall"]
    inner_lo = np.max([b.max[:2] for b in walls if b.size[0] < b.size[1] and b.center[0] < 0], axis=0)[0]
    inner_hi = np.min([b.min[:2] for b in walls if b.size[0] < b.size[1] and b.center[0] > 0], axis=0)[0]
    assert np.all((pos[:, 0] > inner_lo + 0.5) & (pos[:, 0] < inner_hi - 0.5))
    for o in scan.non_structure().values():
        b = o.box
        if b.min[2] > 1.9 or b.max[2] < 0.03:
            continue
        inside = np.all((pos[:, :2] > b.min[:2]) & (pos[:, :2] < b.max[:2]), axis=1)
        assert not inside.any(), f"camera inside {o.label} {o.id}"
    # About one frame per 0.25 m of travel or 15 degrees of turn.
    d = np.linalg.norm(np.diff(pos[:, :2], axis=0), axis=1)
    a = np.degrees([rotation_angle(poses[i], poses[i + 1]) for i in range(len(poses) - 1)])
    budget = d / 0.25 + a / 15
    assert np.all(d <= 0.26) and np.all(a <= 15.5)
    assert np.all(budget >= 0.99) and np.median(budget) < 1.1


def test_deterministic_for_a_seed_and_varies_between_seeds():
    scan = box_room()
    a, b, c = (scan_trajectory(scan, seed=s) for s in (5, 5, 6))
    assert len(a) == len(b) and all(p.allclose(q) for p, q in zip(a, b, strict=True))
    assert len(a) != len(c) or not all(p.allclose(q) for p, q in zip(a, c, strict=True))


def test_trajectory_for_uses_recorded_poses(tmp_path):
    scan = box_room()
    seq = tmp_path / "sequence"
    seq.mkdir()
    scan.path = tmp_path
    scan.to_standard = np.eye(4)
    scan.to_standard[:3, 3] = (0.5, 0, 0)
    for i in range(3):
        m = np.eye(4)
        m[:3, 3] = (0, i * 0.1, 1.5)
        np.savetxt(seq / f"frame-{i:06d}.pose.txt", m)
    poses = trajectory_for(scan, seed=0)
    assert len(poses) == 3
    assert np.allclose(poses[2].position, (0.5, 0.2, 1.5))


def test_no_free_space_is_a_clear_error():
    from cgb.render.testing import BoxSpec, default_boxes

    boxes = default_boxes(1.0, 1.0)[:5]  # a 1 m x 1 m closet
    boxes.append(BoxSpec(20, "cabinet", (-0.5, -0.5, 0.0), (0.5, 0.5, 1.0), (90, 90, 90)))
    with pytest.raises(ValueError, match="free floor space"):
        scan_trajectory(box_room(boxes))


def test_heading_sweeps_the_room():
    poses = scan_trajectory(box_room(), seed=0)
    yaws = np.array([p.yaw for p in poses])
    hist = np.histogram(np.mod(yaws, 2 * math.pi), bins=8, range=(0, 2 * math.pi))[0]
    assert (hist > 0).sum() >= 6  # looks in most directions over the walk


def test_a_ceiling_does_not_count_as_wall():
    poses = scan_trajectory(box_room(ceiling=2.4), seed=0)
    assert 80 <= len(poses) <= 300  # a 6 x 7 m living room loop takes ~260 frames
