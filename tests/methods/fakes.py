"""Scripted stand-ins for tests of method logic: an env and a perception whose
answers a test dictates, so each decision path can be driven deliberately."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from cgb.env.cost import CostMeter
from cgb.frame import Frame
from cgb.geometry import Intrinsics, Pose, pose_from_yaw_pitch
from cgb.perception.base import Perception
from cgb.perception.detections import Detections2D
from cgb.perception.questions import Answer, Question

INTR = Intrinsics(64, 48, 50.0, 50.0, 31.5, 23.5)


def flat_frame(pose: Pose, frame_id: int, scan_id: str, depth: float = 2.0) -> Frame:
    rgb = np.full((48, 64, 3), 128, np.uint8)
    d = np.full((48, 64), depth, np.float32)
    return Frame(rgb, d, pose, INTR, None, frame_id, scan_id)


class FakeEnv:
    """Same surface as GroundingEnv: query, start_pose, memory, sequence_poses, observe, cost."""

    def __init__(self, query: str = "the cup on the table", n_memory: int = 6) -> None:
        self.query = query
        self.start_pose = pose_from_yaw_pitch((0.0, 0.0, 1.4), math.pi / 2, 0.0)
        self.memory = [
            flat_frame(pose_from_yaw_pitch((math.cos(a), math.sin(a), 1.4), a + math.pi, -0.3), i, "prev")
            for i, a in enumerate(np.linspace(0, 2 * math.pi, n_memory, endpoint=False))
        ]
        self.sequence_poses = [f.pose for f in self.memory]
        self.observations: list[Frame] = []
        self._meter = CostMeter(self.start_pose)

    def observe(self, pose: Pose) -> Frame:
        f = flat_frame(pose, len(self.observations), "cur")
        self.observations.append(f)
        self._meter.add(pose)
        return f

    @property
    def cost(self):
        return self._meter.cost


class ScriptedVLM:
    """Answers each question kind with ``script[kind](question)``; records every question."""

    name = "scripted"

    def __init__(self, script: dict[str, Callable[[Question], dict[str, Any]]]) -> None:
        self.script = script
        self.asked: list[Question] = []

    def ask(self, question: Question) -> Answer:
        self.asked.append(question)
        fields = self.script[question.kind](question)
        return question.answer_type(**fields)

    def kinds(self) -> list[str]:
        return [q.kind for q in self.asked]


class CentreDetector:
    """One box in the middle of every frame, labelled with the first phrase."""

    name = "centre"

    def detect(self, frame: Frame, phrases: list[str]) -> Detections2D:
        h, w = frame.shape  # [24, 16, 40, 32] in a 64x48 frame, scaled to this one (previews are smaller)
        return Detections2D([[w * 0.375, h / 3, w * 0.625, h * 2 / 3]], [0.9], [phrases[0]])


class BoxSegmenter:
    name = "box"

    def segment(self, frame: Frame, box: np.ndarray, point: np.ndarray | None = None) -> np.ndarray:
        m = np.zeros(frame.shape, bool)
        x0, y0, x1, y1 = (int(round(v)) for v in box)
        m[y0:y1, x0:x1] = True
        return m


def perception(vlm: ScriptedVLM) -> Perception:
    return Perception(vlm=vlm, detector=CentreDetector(), segmenter=BoxSegmenter())


def base_script(relation: str = "on", anchors: tuple[str, ...] = ("table",), verifiable: bool = True,
                direction: str = "up") -> dict[str, Callable[[Question], dict[str, Any]]]:
    first = lambda q: {"image_id": q.image_ids[0], "found": True}  # noqa: E731
    return {
        "query_analysis": lambda q: {"target_class": "cup", "anchor_classes": list(anchors), "relation": relation},
        "query_classification": lambda q: {"verifiable": verifiable},
        "relation_parsing": lambda q: {"direction": direction},
        "category_judge": lambda q: {"matching": list(q.candidates)},
        "sras_target_choice": first,
        "oss_selection": first,
        "image_selection": first,
        "fallback": lambda q: {"image_id": q.image_ids[0], "match": "class"},
        "good_views": lambda q: {"image_ids": q.image_ids[:4]},
        "box_choice": lambda q: {"box_index": 0},
        "size_limit": lambda q: {"large": False, "cut_off": False},
        "compare": lambda q: {"same_position": True},
        "memory_retrieval_unverifiable": lambda q: {
            "anchor_image_ids": q.image_ids[:3], "target_class_image_id": q.image_ids[-1]},
        "memory_retrieval_verifiable": lambda q: {
            "found": True, "target_image_id": q.image_ids[1], "anchor_image_id": q.image_ids[2],
            "target_class_image_id": q.image_ids[-1]},
    }
