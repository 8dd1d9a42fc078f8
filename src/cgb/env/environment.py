"""``GroundingEnv``: what a method may see and do in one benchmark episode.

A method gets the query, the free memory frames of the previous scan S_p, the
start pose, the poses of S_c's own scan sequence (the Wandering route), and
``observe(pose)``, which renders the current scan S_c and charges the move.
Nothing reachable from the environment leads to the scan, its objects, the
target, the sample, the renderer, the benchmark's folders or the instance
layer: the environment object has no attributes of its own (``__slots__``);
its state sits in a table of this module keyed by the environment, frames
are handed out sealed (``cgb.truth``: no ``truth``, the instance image
filed for the oracle and the evaluator), and scoring happens outside
(``cgb.run.measures``). The cost meter and the budget are out of the method's
reach too, so it cannot rewrite what it paid.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from cgb.env.cost import Cost, CostMeter
from cgb.env.memory_view import MemoryView
from cgb.frame import Frame
from cgb.geometry import Box3D, Intrinsics, InvalidBox, Pose, pose_from_yaw_pitch, scored_box
from cgb.lazyframe import LazyFrame, truth_loader
from cgb.truth import compact, seal

if TYPE_CHECKING:
    from cgb.benchmark.record import Sample
    from cgb.memory.reader import MemoryStore
    from cgb.perception.base import Perception
    from cgb.render import Renderer

#: Robot start pose in T_s: (0, 0, 1.40) m, looking horizontally along +y.
START_POSITION = (0.0, 0.0, 1.40)
START_YAW = math.pi / 2


def default_start_pose() -> Pose:
    """The benchmark's start pose (DESIGN.md)."""
    return pose_from_yaw_pitch(START_POSITION, START_YAW, 0.0)


class BudgetExceeded(RuntimeError):
    """``observe`` was called more often than the episode's observation budget allows."""


class EpisodeOver(RuntimeError):
    """``observe`` or ``submit`` after the box was submitted."""


def validate_pose(pose: Any) -> Pose:
    """Check an observation pose: a ``Pose`` or a 4x4 matrix, finite, orthonormal rotation."""
    if isinstance(pose, Pose):
        m = pose.matrix
    else:
        m = np.asarray(pose, dtype=np.float64)
        if m.shape != (4, 4):
            raise ValueError(f"observe: pose must be a Pose or a 4x4 matrix, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError("observe: pose has non-finite entries")
    r = m[:3, :3]
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-4) or np.linalg.det(r) <= 0:
        raise ValueError("observe: pose rotation is not orthonormal with det +1")
    return pose if isinstance(pose, Pose) else Pose.from_matrix(m)


def _lazy(obj_or_factory: Any, attr: str) -> Callable[[], Any]:
    """A getter that builds the object on first use when given a zero-argument factory."""
    box: list[Any] = []
    if obj_or_factory is None or hasattr(obj_or_factory, attr):
        box.append(obj_or_factory)

    def get() -> Any:
        if not box:
            box.append(obj_or_factory())
        return box[0]

    return get


def _sequence_lookup(get_sequence: Callable[[], MemoryStore | None]) -> Callable[[Pose], int | None]:
    """Index of the pre-rendered sequence frame at exactly ``pose`` (1e-9 tolerance), else None."""
    cache: list[np.ndarray] = []

    def find(pose: Pose) -> int | None:
        seq = get_sequence()
        if seq is None or len(seq) == 0:
            return None
        if not cache:
            cache.append(np.stack([p.matrix for p in seq.poses]))
        d = np.abs(cache[0] - pose.matrix[None]).reshape(len(cache[0]), -1).max(axis=1)
        i = int(np.argmin(d))
        return i if d[i] <= 1e-9 else None

    return find


@dataclass
class _EnvState:
    """Everything a ``GroundingEnv`` knows, kept where the method does not look."""

    query: str
    start_pose: Pose
    budget: int | None
    memory: Callable[[], MemoryView]
    sequence: Callable[[], MemoryStore | None]
    render: Callable[[Pose, int], tuple[Frame, bool]]
    meter: CostMeter
    perception: Perception | None = None
    observations: list[Frame] = field(default_factory=list)
    submitted: list[Box3D | None] = field(default_factory=list)


_STATES: weakref.WeakKeyDictionary[GroundingEnv, _EnvState] = weakref.WeakKeyDictionary()


class GroundingEnv:
    """One episode of grounding in a changed scene.

    ``sample``: the benchmark sample (only its utterance is kept) or the query.
    ``memory``: the S_p memory frames (or a zero-argument factory, loaded on
    first access). ``renderer``: renders S_c (or a factory, created on the first
    observation that needs it). ``sequence``: S_c's own scan sequence, pre-
    rendered; observing exactly one of ``sequence_poses`` serves that frame
    (same pixels, no rendering) when the sequence was rendered with
    ``intrinsics``, the observation camera (None: assume it was). ``budget``:
    maximum number of observations. ``horizontal_cost``: translation cost on
    x-y distance (the paper's text) or, False, 3D distance (the authors' code).
    ``perception``: the (sealed) perception bundle offered to whoever drives
    the episode by hand (``cgb.api``); methods get theirs at construction.
    """

    __slots__ = ("__weakref__",)

    def __init__(
        self,
        sample: Sample | str,
        *,
        memory: MemoryStore | Callable[[], MemoryStore],
        renderer: Renderer | Callable[[], Renderer],
        sequence: MemoryStore | Callable[[], MemoryStore] | None = None,
        budget: int | None = None,
        start_pose: Pose | None = None,
        horizontal_cost: bool = True,
        intrinsics: Intrinsics | None = None,
        perception: Perception | None = None,
    ) -> None:
        if budget is not None and budget < 0:
            raise ValueError(f"GroundingEnv: budget must be >= 0, got {budget}")
        # Only the utterance is kept: the sample (target, ground truth) stays with the evaluator.
        query = sample if isinstance(sample, str) else sample.utterance
        start = start_pose if start_pose is not None else default_start_pose()
        get_store = _lazy(memory, "poses")
        get_sequence = _lazy(sequence, "poses")
        view: list[MemoryView] = []

        def get_memory() -> MemoryView:
            if not view:
                view.append(MemoryView(get_store()))
            return view[0]

        _STATES[self] = _EnvState(
            query=query, start_pose=start, budget=budget, memory=get_memory, sequence=get_sequence,
            render=_make_render(_lazy(renderer, "render"), get_sequence, intrinsics),
            meter=CostMeter(start, horizontal=horizontal_cost), perception=perception,
        )

    # -- what a method reads ------------------------------------------------
    @property
    def query(self) -> str:
        """The description D_c of the target."""
        return _STATES[self].query

    @property
    def start_pose(self) -> Pose:
        """Where the robot stands when the episode begins."""
        return _STATES[self].start_pose

    @property
    def budget(self) -> int | None:
        """Maximum number of observations, or None for no limit."""
        return _STATES[self].budget

    @property
    def perception(self) -> Perception | None:
        """The perception bundle for driving the episode by hand (None inside ``cgb run``)."""
        return _STATES[self].perception

    @property
    def memory(self) -> MemoryView:
        """Frames of the previous scan S_p with their poses; reading them is free."""
        return _STATES[self].memory()

    @property
    def sequence_poses(self) -> list[Pose]:
        """Camera poses of S_c's own scan sequence (poses only; observe them to see)."""
        seq = _STATES[self].sequence()
        return [] if seq is None else list(seq.poses)

    @property
    def observations(self) -> list[Frame]:
        """Frames observed so far, in order."""
        return list(_STATES[self].observations)

    @property
    def trajectory(self) -> list[Pose]:
        """Start pose followed by every observation pose."""
        ep = _STATES[self]
        return [ep.start_pose, *(f.pose for f in ep.observations)]

    @property
    def cost(self) -> Cost:
        """Exploration cost so far."""
        return _STATES[self].meter.cost

    @property
    def submitted(self) -> Box3D | None:
        """The box given to ``submit``, if any."""
        ep = _STATES[self]
        return ep.submitted[0] if ep.submitted else None

    @property
    def done(self) -> bool:
        return bool(_STATES[self].submitted)

    # -- what a method does ---------------------------------------------------
    def observe(self, pose: Pose | np.ndarray) -> Frame:
        """Look from ``pose`` in the current scan: one action, paid for by the move."""
        ep = _STATES[self]
        if ep.submitted:
            raise EpisodeOver("observe: the episode is over (a box was submitted)")
        pose = validate_pose(pose)
        if ep.budget is not None and len(ep.observations) >= ep.budget:
            raise BudgetExceeded(f"observe: observation budget of {ep.budget} exhausted")
        frame, _ = ep.render(pose, len(ep.observations))
        ep.meter.add(pose)
        ep.observations.append(frame)
        return frame

    def submit(self, box: Box3D | None) -> None:
        """Give the final answer (None = no answer); ends the episode.

        What is kept is a fresh ``Box3D`` of the box's numbers (``scored_box``); a box
        that is not a ``Box3D`` or has non-finite or negative numbers raises ``InvalidBox``.
        """
        ep = _STATES[self]
        if ep.submitted:
            raise EpisodeOver("submit: a box was already submitted")
        try:
            fresh = scored_box(box)
        except InvalidBox as e:
            raise InvalidBox(f"submit: {e}") from None
        ep.submitted.append(fresh)

    def __repr__(self) -> str:
        ep = _STATES[self]
        return f"GroundingEnv(query={ep.query!r}, observations={len(ep.observations)})"


def _make_render(
    get_renderer: Callable[[], Renderer], get_sequence: Callable[[], MemoryStore | None],
    intrinsics: Intrinsics | None,
) -> Callable[[Pose, int], tuple[Frame, bool]]:
    """``render(pose, index) -> (sealed frame, served from the sequence)``."""
    find = _sequence_lookup(get_sequence)

    def render(pose: Pose, index: int) -> tuple[Frame, bool]:
        seq = get_sequence()
        # Serve a pre-rendered frame only when it has the observations' camera.
        same_camera = seq is not None and (intrinsics is None or seq.intrinsics == intrinsics)
        i = find(pose) if same_camera else None
        if i is not None:
            f = seq[i]
            if isinstance(f, LazyFrame):  # stays lazy: nothing is decoded until looked at
                return seal(f.at(index, pose), truth_loader(f)), True
            served = True
        else:
            renderer = get_renderer()
            draw = getattr(renderer, "render_lazy", None)
            if callable(draw):  # pixels kept in a bounded cache, drawn again when dropped
                f = draw(pose, index)
                return seal(f.at(index, pose), truth_loader(f)), False
            f = renderer.render(pose)
            served = False
        out = Frame(f.rgb, f.depth, pose, f.intrinsics, None, index, f.scan_id)
        return seal(out, None if f.truth is None else compact(f.truth)), served

    return render
