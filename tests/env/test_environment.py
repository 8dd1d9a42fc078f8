from __future__ import annotations

import math

import numpy as np
import pytest

from cgb.benchmark.record import Sample
from cgb.env import BudgetExceeded, EpisodeOver, GroundingEnv, default_start_pose
from cgb.frame import Frame
from cgb.geometry import Box3D, Intrinsics, Pose
from cgb.scenes.model import Mesh, ObjectInstance, Scan
from cgb.truth import truth_of

K = Intrinsics.scannet().scaled(32, 24)


def _scan() -> Scan:
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    mesh = Mesh(v, np.array([[0, 1, 2]]), np.full((3, 3), 200, np.uint8), np.array([7, 7, 7]))
    return Scan("scan_c", "scan_c", mesh, {7: ObjectInstance(7, "chair", "chair", v)})


class FakeRenderer:
    """Renders a constant frame; holds the scan like the real renderer does."""

    def __init__(self, scan: Scan) -> None:
        self.scan = scan
        self.calls = 0

    def render(self, pose: Pose) -> Frame:
        self.calls += 1
        return Frame(np.zeros((24, 32, 3), np.uint8), np.ones((24, 32), np.float32), pose, K,
                     np.full((24, 32), 7, np.int32), 0, self.scan.id)


class FakeStore:
    def __init__(self, poses: list[Pose], value: int, scan_id: str) -> None:
        self.poses = poses
        self.intrinsics = K
        self.frame_ids = list(range(len(poses)))
        self._value, self._scan_id = value, scan_id

    def __len__(self) -> int:
        return len(self.poses)

    def __getitem__(self, i: int) -> Frame:
        return Frame(np.full((24, 32, 3), self._value, np.uint8), np.ones((24, 32), np.float32),
                     self.poses[i], K, None, i, self._scan_id)


def _sample() -> Sample:
    return Sample("s1", "scan_c", "scan_c", "scan_p", "the chair closest to the table", 7, "chair",
                  [3], ["table"], "closest", Box3D((0.5, 0.5, 0), (1, 1, 0.1)), [8])


def _env(**kw) -> tuple[GroundingEnv, FakeRenderer]:
    r = FakeRenderer(_scan())
    seq = FakeStore([default_start_pose().yawed(0.3 * i) for i in range(4)], 99, "scan_c")
    mem = FakeStore([default_start_pose()], 50, "scan_p")
    return GroundingEnv(_sample(), memory=mem, renderer=r, sequence=seq, **kw), r


def test_observe_charges_and_records():
    env, r = _env()
    assert env.query == "the chair closest to the table"
    p = env.start_pose.yawed(math.pi / 2)
    f = env.observe(p)
    assert f.truth is None and r.calls == 1  # sealed: the instance layer went to the evaluator's channel
    assert truth_of(f) is not None and int(truth_of(f)[0, 0]) == 7
    assert env.cost.actions == 1 and env.cost.rot_s == pytest.approx(math.pi / 2)
    assert len(env.observations) == 1 and len(env.trajectory) == 2
    assert env.trajectory[0] is env.start_pose


def test_sequence_pose_served_without_rendering():
    env, r = _env()
    poses = env.sequence_poses
    assert len(poses) == 4 and all(isinstance(p, Pose) for p in poses)
    f = env.observe(poses[2])
    assert r.calls == 0 and int(f.rgb[0, 0, 0]) == 99 and f.frame_id == 0
    env.observe(poses[2].translated_local((0, 0, 0.01)))  # not exactly a sequence pose
    assert r.calls == 1
    assert env.cost.actions == 2


def test_lazy_factories():
    built = []

    def make():
        built.append(1)
        return FakeRenderer(_scan())

    env = GroundingEnv("q", memory=lambda: FakeStore([], 0, "p"), renderer=make)
    assert not built
    assert len(env.memory) == 0 and env.sequence_poses == []
    env.observe(env.start_pose)
    env.observe(env.start_pose)
    assert built == [1]


@pytest.mark.parametrize(
    "bad",
    [np.full((4, 4), np.nan), np.diag([2.0, 1, 1, 1]), np.diag([-1.0, 1, 1, 1]), np.eye(3)],
)
def test_invalid_pose_rejected(bad):
    env, _ = _env()
    with pytest.raises(ValueError, match="observe"):
        env.observe(bad)
    assert env.cost.actions == 0


def test_budget_and_submit():
    env, _ = _env(budget=2)
    env.observe(env.start_pose)
    env.observe(env.start_pose)
    with pytest.raises(BudgetExceeded):
        env.observe(env.start_pose)
    assert env.cost.actions == 2
    box = Box3D((0, 0, 0), (1, 1, 1))
    env.submit(box)
    assert type(env.submitted) is Box3D and env.submitted.to_list() == box.to_list()  # a fresh copy
    with pytest.raises(EpisodeOver):
        env.observe(env.start_pose)


FORBIDDEN_NAMES = {"target_id", "objects", "mesh", "gt_box", "scan", "sample", "target_label",
                   "anchor_ids", "distractor_ids", "renderer"}


def _walk(obj, path, seen, found, depth=0):
    if id(obj) in seen or depth > 6:
        return
    seen.add(id(obj))
    if isinstance(obj, (Scan, Mesh, ObjectInstance, Sample, FakeRenderer)):
        found.append(path)
        return
    if isinstance(obj, (str, bytes, int, float, bool, type(None), np.ndarray)):
        return
    if isinstance(obj, dict):
        for k, v in obj.items():
            _walk(v, f"{path}[{k!r}]", seen, found, depth + 1)
        return
    if isinstance(obj, (list, tuple, set)):
        for i, v in enumerate(obj):
            _walk(v, f"{path}[{i}]", seen, found, depth + 1)
        return
    names = [n for n in dir(obj) if not n.startswith("__")]
    try:
        names += list(vars(obj))
    except TypeError:
        pass
    for n in set(names):
        if n in FORBIDDEN_NAMES:
            found.append(f"{path}.{n}")
            continue
        try:
            v = getattr(obj, n)
        except Exception:
            continue
        if callable(v) and not isinstance(v, (list, dict)):
            continue
        _walk(v, f"{path}.{n}", seen, found, depth + 1)


def test_env_never_exposes_scan_or_target():
    env, _ = _env()
    env.observe(env.start_pose)
    env.observe(env.sequence_poses[1])
    found: list[str] = []
    _walk(env, "env", set(), found)
    assert not found, found
    text = " ".join(dir(env))
    for n in ("target_id", "gt_box", "objects", "mesh"):
        assert n not in text
    # The environment has no attributes of its own at all.
    with pytest.raises(TypeError):
        vars(env)


def test_sequence_with_another_camera_is_rendered():
    r = FakeRenderer(_scan())
    seq = FakeStore([default_start_pose()], 99, "scan_c")
    env = GroundingEnv("q", memory=FakeStore([], 0, "p"), renderer=r, sequence=seq,
                       intrinsics=Intrinsics.scannet().scaled(64, 48))
    env.observe(env.sequence_poses[0])
    assert r.calls == 1
    env2 = GroundingEnv("q", memory=FakeStore([], 0, "p"), renderer=r, sequence=seq, intrinsics=K)
    env2.observe(env2.sequence_poses[0])
    assert r.calls == 1
