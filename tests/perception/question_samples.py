"""Small frames and one example question of every kind, for prompt / parser / backend tests."""

from __future__ import annotations

import numpy as np

from cgb.frame import Frame
from cgb.geometry import Intrinsics, Pose
from cgb.perception import questions as q
from cgb.perception.detections import Detections2D

K_SMALL = Intrinsics(96, 72, 80, 80, 47.5, 35.5)
IDS = [3, 7, 12, 45]
"""Image ids of the example image questions (not 0..n-1 on purpose)."""


def make_frames(n: int, seed: int = 0, intrinsics: Intrinsics = K_SMALL) -> list[Frame]:
    rng = np.random.default_rng(seed)
    h, w = intrinsics.height, intrinsics.width
    return [
        Frame(rng.integers(0, 256, (h, w, 3), dtype=np.uint8), np.ones((h, w), np.float32),
              Pose.identity(), intrinsics, frame_id=i)
        for i in range(n)
    ]


def detections(n: int = 3) -> Detections2D:
    boxes = [[2 + 25 * i, 5, 22 + 25 * i, 40] for i in range(n)]
    return Detections2D(boxes, [0.9] * n, ["chair"] * n)


def example(kind: str) -> q.Question:
    """One question of ``kind`` over 4 frames with ids ``IDS`` (3 detections for box choice)."""
    fr = make_frames(len(IDS))
    common = {"images": fr, "image_ids": list(IDS)}
    query = "the chair closest to the table"
    build = {
        "query_analysis": lambda: q.QueryAnalysis(query=query),
        "query_classification": lambda: q.QueryClassification(query=query),
        "memory_retrieval_unverifiable": lambda: q.UnverifiableRetrieval(
            **common, query=query, target_class="chair", anchor_class="table"),
        "memory_retrieval_verifiable": lambda: q.VerifiableRetrieval(
            **common, query="the lamp on the table", target_class="lamp", anchor_class="table"),
        "oss_selection": lambda: q.OSSSelection(**common, query=query, target_class="chair", anchor_class="table"),
        "relation_parsing": lambda: q.RelationParsing(query=query),
        "sras_target_choice": lambda: q.SRASTargetChoice(
            **common, query=query, target_class="chair", anchor_class="table"),
        "compare": lambda: q.Compare(object_class="table", before=fr[0], after=fr[1]),
        "fallback": lambda: q.FallbackChoice(**common, query=query, target_class="chair"),
        "good_views": lambda: q.GoodViews(**common, target_class="chair", reference=fr[0],
                                          reference_box=np.array([10, 10, 50, 50])),
        "box_choice": lambda: q.BoxChoice(query=query, target_class="chair", image=fr[0], detections=detections()),
        "size_limit": lambda: q.SizeLimit(target_class="chair", image=fr[0], box=np.array([5, 5, 60, 60])),
        "image_selection": lambda: q.ImageSelection(**common, query=query, target_class="chair",
                                                    anchor_classes=["table"]),
        "category_judge": lambda: q.CategoryJudge(target_class="sofa", candidates=["couch", "table", "sofa chair"]),
    }
    return build[kind]()


KINDS = [cls.kind for cls in q.ALL_QUESTIONS]
