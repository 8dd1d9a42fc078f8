"""``OracleVLM``: answers every typed question from the frames it is given.

The rules per question are listed in ``cgb.perception.oracle``'s docstring.
Evidence (instances, visibility, pooled 3D points) comes from
``cgb.perception.oracle.evidence``; the query is read by
``cgb.perception.oracle.text.parse_query``.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import fields, is_dataclass
from typing import Any

import numpy as np

from cgb.frame import Frame
from cgb.perception import questions as q
from cgb.perception.detections import Detections2D, box_iou_2d
from cgb.perception.oracle.evidence import (
    Evidence,
    Instance,
    Resolution,
    frame_evidence,
    require_truth,
)
from cgb.perception.oracle.noise import NoiseModel, frame_key, question_rng, resolve_noise
from cgb.perception.oracle.text import ParsedQuery, is_large_category, parse_query, same_category
from cgb.perception.oracle.vision import instance_in_box

SAME_POSITION_M = 0.15
"""Compare: centroids of the visible points closer than this are the same position."""
GOOD_VIEW_RADIUS_M = 1.0
"""GoodViews: the object must have a visible point within this distance of ``target_point``."""
LARGE_EXTENT_M = 1.2
"""SizeLimit: a visible extent above this (metres, 2nd-98th percentile) makes an object large."""
TOP_ANCHOR_IMAGES = 3

_UNPARSED = "the query does not follow the template '<target> <relation> <anchor>' with a known relation phrase"


def _content(value: Any) -> Any:
    """A stable, hashable description of question content for seeding."""
    if isinstance(value, Frame):
        return frame_key(value)
    if isinstance(value, Detections2D):
        return np.round(value.xyxy, 1).tolist()
    if isinstance(value, np.ndarray):
        return np.round(value.astype(float), 4).tolist()
    if isinstance(value, list | tuple):
        return [_content(v) for v in value]
    return value


def _where(ev_bbox: tuple[int, int, int, int], shape: tuple[int, int]) -> str:
    h, w = shape
    u = (ev_bbox[0] + ev_bbox[2]) / 2 / w
    v = (ev_bbox[1] + ev_bbox[3]) / 2 / h
    col = "left" if u < 1 / 3 else "right" if u > 2 / 3 else "centre"
    row = "top" if v < 1 / 3 else "bottom" if v > 2 / 3 else "middle"
    return "centre" if (row, col) == ("middle", "centre") else f"{row} {col}"


_AT = re.compile(r"centred at (\d+)% of the width and (\d+)% of the height")


def _describe(target_class: str, frame: Frame, obj_id: int, image_id: int) -> str:
    """Where the object is in the image, in words and as the share of width/height of its centre."""
    fe = frame_evidence(frame)
    box = fe.bboxes[obj_id]
    h, w = frame.shape
    u, v = (box[0] + box[2]) / 2 / w, (box[1] + box[3]) / 2 / h
    cut = ", cut by the image border" if fe.cut[obj_id] else ""
    return (
        f"The {target_class} is in the {_where(box, frame.shape)} of image {image_id}, "
        f"centred at {round(100 * u)}% of the width and {round(100 * v)}% of the height{cut}."
    )


def _described_point(description: str) -> tuple[float, float] | None:
    """The (u, v) image fractions an oracle description gives, if it gives them."""
    m = _AT.search(description or "")
    return None if m is None else (int(m.group(1)) / 100, int(m.group(2)) / 100)


class OracleVLM:
    """Perfect recognition of visible objects plus Sr3D rules on their 3D evidence."""

    def __init__(
        self, labels: dict[str, dict[int, str]], *, noise: str | NoiseModel = "none", seed: int = 0
    ) -> None:
        self.labels = labels
        """scan id -> objectId -> category: what each visible instance is."""
        self.noise = resolve_noise(noise)
        self.seed = int(seed)
        self.name = f"oracle/{self.noise.name}"
        self._handlers: dict[type[q.Question], Callable[[Any], q.Answer]] = {
            q.QueryAnalysis: self._query_analysis,
            q.QueryClassification: self._classification,
            q.RelationParsing: self._relation_parsing,
            q.UnverifiableRetrieval: self._unverifiable_retrieval,
            q.VerifiableRetrieval: self._verifiable_retrieval,
            q.OSSSelection: self._oss,
            q.SRASTargetChoice: self._target_choice,
            q.ImageSelection: self._target_choice,
            q.Compare: self._compare,
            q.FallbackChoice: self._fallback,
            q.GoodViews: self._good_views,
            q.BoxChoice: self._box_choice,
            q.SizeLimit: self._size_limit,
            q.CategoryJudge: self._category_judge,
        }

    # -- entry point ---------------------------------------------------------
    def ask(self, question: q.Question) -> q.Answer:
        """Answer ``question`` (usage: one call, no tokens)."""
        handler = self._handlers.get(type(question))
        if handler is None:
            raise TypeError(f"OracleVLM cannot answer {type(question).__name__}")
        answer = handler(question)
        answer.usage = q.Usage(calls=1)
        return answer

    # -- helpers -----------------------------------------------------------------
    def _rng(self, question: q.Question) -> np.random.Generator:
        assert is_dataclass(question)
        parts = [question.kind] + [
            f"{f.name}={_content(getattr(question, f.name))}"
            for f in fields(question)
            if f.name != "feedback"
        ]
        return question_rng(self.seed, *parts)

    def _evidence(self, frames: list[Frame]) -> Evidence:
        return Evidence(frames, self.labels)

    @staticmethod
    def _anchors(question: Any, parsed: ParsedQuery | None) -> list[str]:
        given = [question.anchor_class] if getattr(question, "anchor_class", "") else []
        given = list(getattr(question, "anchor_classes", []) or given)
        if parsed is not None and len(given) < len(parsed.anchors):
            given += parsed.anchors[len(given) :]
        return given

    def _resolve(self, ev: Evidence, question: Any) -> Resolution:
        parsed = parse_query(question.query)
        target = question.target_class or (parsed.target if parsed else "")
        relation = parsed.relation if parsed else ""
        return ev.resolve(relation, target, self._anchors(question, parsed))

    def _perturb_image(
        self, choice: int | None, inst: Instance | None, n: int, rng: np.random.Generator
    ) -> int | None:
        """Image-choice noise: another index, preferring images that do not show ``inst``."""
        if choice is None or n < 2 or rng.random() >= self.noise.image_choice_error:
            return choice
        others = [i for i in range(n) if i != choice]
        without = [i for i in others if inst is None or i not in inst.views]
        pool = without or others
        return pool[int(rng.integers(len(pool)))]

    def _choose_target_image(self, question: Any) -> q.ImageChoiceAnswer:
        ev = self._evidence(question.images)
        res = self._resolve(ev, question)
        ids = question.image_ids
        if res.winner is not None:
            inst, found, reason = (
                res.winner,
                True,
                "the target-class object that satisfies the relation",
            )
        elif res.candidates:
            inst, found = res.candidates[0], False
            reason = (
                "relation not verifiable here (anchor not seen); best guess: the most visible target-class object"
                if not res.anchors_seen
                else "no seen object satisfies the relation unambiguously; best guess: the most visible one"
            )
        else:
            return q.ImageChoiceAnswer(
                image_id=None, found=False, reason="no object of the target class is visible"
            )
        idx = self._perturb_image(inst.best_frame, inst, len(ids), self._rng(question))
        desc = (
            _describe(question.target_class, question.images[idx], inst.obj_id, ids[idx])
            if idx in inst.views
            else ""
        )
        return q.ImageChoiceAnswer(image_id=ids[idx], found=found, reason=reason, description=desc)

    # -- text questions ------------------------------------------------------------
    def _query_analysis(self, question: q.QueryAnalysis) -> q.Answer:
        parsed = parse_query(question.query)
        if parsed is None:
            return q.QueryAnalysisAnswer(valid=False, error=_UNPARSED)
        return q.QueryAnalysisAnswer(
            target_class=parsed.target,
            anchor_classes=list(parsed.anchors),
            relation=parsed.phrase,
            conditions=[],
        )

    def _classification(self, question: q.QueryClassification) -> q.Answer:
        parsed = parse_query(question.query)
        if parsed is None:
            return q.ClassificationAnswer(valid=False, error=_UNPARSED)
        return q.ClassificationAnswer(verifiable=parsed.verifiable)

    def _relation_parsing(self, question: q.RelationParsing) -> q.Answer:
        parsed = parse_query(question.query)
        if parsed is None:
            return q.RelationParsingAnswer(valid=False, error=_UNPARSED)
        return q.RelationParsingAnswer(direction=parsed.direction)

    def _category_judge(self, question: q.CategoryJudge) -> q.Answer:
        return q.CategoryJudgeAnswer(
            matching=[c for c in question.candidates if same_category(c, question.target_class)]
        )

    # -- memory retrieval ----------------------------------------------------------
    def _unverifiable_retrieval(self, question: q.UnverifiableRetrieval) -> q.Answer:
        ev = self._evidence(question.images)
        ids = question.image_ids
        scores = [(ev.frame_score(i, question.anchor_class), -i) for i in range(len(ids))]
        ranked = [-neg for s, neg in sorted(scores, reverse=True) if s > 0][:TOP_ANCHOR_IMAGES]
        best = ev.most_visible(question.target_class)
        return q.UnverifiableRetrievalAnswer(
            anchor_image_ids=[ids[i] for i in ranked],
            target_class_image_id=None if best is None else ids[best.best_frame],
        )

    def _verifiable_retrieval(self, question: q.VerifiableRetrieval) -> q.Answer:
        ev = self._evidence(question.images)
        ids = question.image_ids
        res = self._resolve(ev, question)
        anchor = ev.most_visible(question.anchor_class)
        best = ev.most_visible(question.target_class)
        target_id = description = None
        if res.winner is not None:
            idx = self._perturb_image(
                res.winner.best_frame, res.winner, len(ids), self._rng(question)
            )
            target_id = ids[idx]
            best_idx = res.winner.best_frame
            description = _describe(
                question.target_class, question.images[best_idx], res.winner.obj_id, ids[best_idx]
            )
        return q.VerifiableRetrievalAnswer(
            found=res.winner is not None,
            target_image_id=target_id,
            anchor_image_id=None if anchor is None else ids[anchor.best_frame],
            description=description or "",
            target_class_image_id=None if best is None else ids[best.best_frame],
        )

    # -- view choices ----------------------------------------------------------------
    def _oss(self, question: q.OSSSelection) -> q.Answer:
        if question.seek == "target":
            return self._choose_target_image(question)
        ev = self._evidence(question.images)
        anchor = ev.most_visible(question.anchor_class)
        if anchor is None:
            return q.ImageChoiceAnswer(
                image_id=None, found=False, reason="the anchor class is not visible"
            )
        idx = self._perturb_image(
            anchor.best_frame, anchor, len(question.image_ids), self._rng(question)
        )
        return q.ImageChoiceAnswer(
            image_id=question.image_ids[idx], found=True, reason="the anchor is most visible"
        )

    def _target_choice(self, question: q.SRASTargetChoice | q.ImageSelection) -> q.Answer:
        return self._choose_target_image(question)

    def _fallback(self, question: q.FallbackChoice) -> q.Answer:
        ev = self._evidence(question.images)
        res = self._resolve(ev, question)
        if res.winner is not None:
            inst, match = res.winner, "query"
        elif res.candidates:
            inst, match = res.candidates[0], "class"
        else:
            return q.FallbackAnswer(image_id=None, match="none")
        idx = self._perturb_image(
            inst.best_frame, inst, len(question.image_ids), self._rng(question)
        )
        return q.FallbackAnswer(image_id=question.image_ids[idx], match=match)

    @staticmethod
    def _good_view_object(ev: Evidence, question: q.GoodViews) -> Instance | None:
        """The object the ring looks at: re-identified from the reference box, else by position."""
        ref = question.reference
        try:  # a reference frame without an instance image is simply not used
            ref_truth = require_truth(ref) if ref is not None else None
        except ValueError:
            ref_truth = None
        if ref_truth is not None and question.reference_box is not None:
            same = ev.instances.get(
                (ref.scan_id, instance_in_box(ref_truth, question.reference_box))
            )
            if same is not None:
                return same
        candidates = ev.of_class(question.target_class)
        if question.target_point is None:
            return candidates[0] if candidates else None
        p = np.asarray(question.target_point, np.float64).reshape(3)
        dist = [
            (float(np.min(np.linalg.norm(c.points - p, axis=1))), i)
            for i, c in enumerate(candidates)
            if len(c.points)
        ]
        dist = [d for d in dist if d[0] <= GOOD_VIEW_RADIUS_M]
        return candidates[min(dist)[1]] if dist else None

    def _good_views(self, question: q.GoodViews) -> q.Answer:
        ev = self._evidence(question.images)
        inst = self._good_view_object(ev, question)
        if inst is None:
            return q.GoodViewsAnswer(image_ids=[])
        per = [
            (ev.per_frame[i].cut.get(inst.obj_id, False), -ev.per_frame[i].pixels[inst.obj_id], i)
            for i in inst.views
        ]
        ranked = [i for _, _, i in sorted(per)][: max(0, question.max_views)]
        return q.GoodViewsAnswer(image_ids=[question.image_ids[i] for i in ranked])

    def _compare(self, question: q.Compare) -> q.Answer:
        before = self._evidence([question.before]).most_visible(question.object_class)
        same = False
        if before is not None and before.centroid is not None:
            after = self._evidence([question.after]).of_class(question.object_class)
            same = any(
                a.centroid is not None
                and np.linalg.norm(a.centroid - before.centroid) <= SAME_POSITION_M
                for a in after
            )
        if (
            self.noise.compare_flip_rate
            and self._rng(question).random() < self.noise.compare_flip_rate
        ):
            same = not same
        return q.CompareAnswer(same_position=bool(same))

    # -- one image, boxes ------------------------------------------------------------
    def _box_choice(self, question: q.BoxChoice) -> q.Answer:
        truth = require_truth(question.image)
        ev = self._evidence([question.image])
        dets = question.detections
        owner: list[Instance | None] = []
        for box in dets.xyxy:
            inst = ev.instances.get((question.image.scan_id, instance_in_box(truth, box)))
            owner.append(
                inst
                if inst is not None and same_category(inst.category, question.target_class)
                else None
            )
        boxes = [i for i, o in enumerate(owner) if o is not None]
        if not boxes:
            return q.BoxChoiceAnswer(box_index=None)
        res = self._resolve(ev, question)
        fe = ev.per_frame[0]
        at = _described_point(question.description)
        if res.winner is not None and any(owner[i] is res.winner for i in boxes):
            mine = [i for i in boxes if owner[i] is res.winner]
            ref = np.asarray(fe.bboxes[res.winner.obj_id], np.float64)
            fit = box_iou_2d(dets.xyxy[mine], ref)[:, 0]
            choice = mine[int(np.argmax(fit))]
        elif at is not None:  # the earlier step's description says where the object is
            h, w = truth.shape
            centres = dets.centers[boxes] / np.array([w, h])
            choice = boxes[int(np.argmin(np.linalg.norm(centres - np.array(at), axis=1)))]
        else:
            choice = max(boxes, key=lambda i: (owner[i].score, float(dets.scores[i]), -i))  # type: ignore[union-attr]
        rng = self._rng(question)
        if len(dets) > 1 and rng.random() < self.noise.box_choice_error:
            others = [i for i in range(len(dets)) if i != choice]
            choice = others[int(rng.integers(len(others)))]
        return q.BoxChoiceAnswer(box_index=int(choice))

    def _size_limit(self, question: q.SizeLimit) -> q.Answer:
        truth = require_truth(question.image)
        h, w = truth.shape
        obj = instance_in_box(truth, question.box)
        fe = frame_evidence(question.image)
        large = is_large_category(question.target_class)
        if obj in fe.pixels:
            label = self.labels.get(question.image.scan_id, {}).get(obj)
            large = large or (label is not None and is_large_category(label))
            pts = fe.points[obj]
            if len(pts) >= 10:
                lo, hi = np.percentile(pts, [2, 98], axis=0)
                large = large or float(np.max(hi - lo)) > LARGE_EXTENT_M
            cut = fe.cut[obj]
        else:
            b = np.asarray(question.box, float).reshape(4)
            cut = bool(b[0] <= 0 or b[1] <= 0 or b[2] >= w - 1 or b[3] >= h - 1)
        return q.SizeLimitAnswer(large=bool(large), cut_off=bool(cut))
