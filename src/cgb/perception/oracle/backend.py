"""``OracleVLM``: answers every typed question from the frames it is given.

The rules per question are listed in ``cgb.perception.oracle``'s docstring;
the judgement of relations is ``cgb.perception.oracle.judgement``, the errors
``cgb.perception.oracle.noise``.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import fields, is_dataclass
from typing import Any, cast

import numpy as np

from cgb.frame import Frame
from cgb.perception import questions as q
from cgb.perception.detections import Detections2D, box_iou_2d
from cgb.perception.oracle import text
from cgb.perception.oracle.evidence import frame_evidence, shown_scale
from cgb.perception.oracle.judgement import Choice, Observation, Views, judge, same_place
from cgb.perception.oracle.noise import NoiseModel, frame_key, question_rng, resolve_noise
from cgb.perception.oracle.vision import instance_in_box, seen_difficulty
from cgb.perception.query import ParsedQuery, parse_query, same_category
from cgb.truth import require_truth

SAME_POSITION_M = 0.15
"""Compare: centres of the visible surfaces closer than this are the same position."""
GOOD_VIEW_RADIUS_M = 1.0
"""GoodViews: the object must have a visible point within this distance of ``target_point``."""
LARGE_EXTENT_M = 1.2
"""SizeLimit: a visible extent above this (metres, 2nd-98th percentile) makes an object large."""
TOP_ANCHOR_IMAGES = 3
DETAILS = ("low", "high")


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


def _where(u: float, v: float) -> str:
    col = "left" if u < 1 / 3 else "right" if u > 2 / 3 else "centre"
    row = "top" if v < 1 / 3 else "bottom" if v > 2 / 3 else "middle"
    return "centre" if (row, col) == ("middle", "centre") else f"{row} {col}"


_AT = re.compile(r"centred at (\d+)% of the width and (\d+)% of the height")


def describe(target_class: str, obs: Observation, shape: tuple[int, int], image_id: int) -> str:
    """Where the object is in the image, in words and as shares of width / height of its centre."""
    h, w = shape
    b = obs.seen.bbox
    u, v = (b[0] + b[2]) / 2 / w, (b[1] + b[3]) / 2 / h
    cut = ", cut by the image border" if obs.seen.cut else ""
    return (
        f"The {target_class} is in the {_where(u, v)} of image {image_id}, "
        f"centred at {round(100 * u)}% of the width and {round(100 * v)}% of the height{cut}."
    )


def described_point(description: str) -> tuple[float, float] | None:
    """The (u, v) image fractions an oracle description gives, if it gives them."""
    m = _AT.search(description or "")
    return None if m is None else (int(m.group(1)) / 100, int(m.group(2)) / 100)


class OracleVLM:
    """A stand-in for a VLM that judges from the images it is shown, with seeded errors."""

    def __init__(
        self, labels: dict[str, dict[int, str]], *, noise: str | NoiseModel = "none", seed: int = 0,
        detail: str = "high",
    ) -> None:
        if detail not in DETAILS:
            raise ValueError(f"OracleVLM: detail must be one of {', '.join(DETAILS)}, got {detail!r}")
        self.labels = labels
        """scan id -> objectId -> category: what each visible instance is."""
        self.noise = resolve_noise(noise)
        self.seed = int(seed)
        self.detail = detail
        """Image detail the oracle is shown (``low`` shrinks every image to 512 px)."""
        self.name = f"oracle/{self.noise.name}" + ("/low" if detail == "low" else "")
        self._handlers: dict[type[q.Question], Callable[[Any], q.Answer]] = {
            q.QueryAnalysis: text.query_analysis,
            q.QueryClassification: text.classification,
            q.RelationParsing: text.relation_parsing,
            q.CategoryJudge: text.category_judge,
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
        }

    # -- entry point ---------------------------------------------------------
    def ask(self, question: q.Question[q.A]) -> q.A:
        """Answer ``question`` (usage: one call, no tokens)."""
        handler = self._handlers.get(type(question))
        if handler is None:
            raise TypeError(f"OracleVLM cannot answer {type(question).__name__}")
        answer = handler(question)
        answer.usage = q.Usage(calls=1)
        return cast(q.A, answer)  # the handler of this question's type answers it

    # -- helpers -----------------------------------------------------------------
    def _rng(self, question: q.Question) -> np.random.Generator:
        assert is_dataclass(question)
        parts = [question.kind] + [
            f"{f.name}={_content(getattr(question, f.name))}" for f in fields(question) if f.name != "feedback"
        ]
        return question_rng(self.seed, *parts)

    def _views(self, frames: list[Frame], scale: float | None = None) -> Views:
        return Views(frames, self.labels, detail=self.detail, scale=scale)

    @staticmethod
    def _anchors(question: Any, parsed: ParsedQuery | None) -> list[str]:
        given = [question.anchor_class] if getattr(question, "anchor_class", "") else []
        given = list(getattr(question, "anchor_classes", []) or given)
        if parsed is not None and len(given) < len(parsed.anchors):
            given += parsed.anchors[len(given):]
        return given

    def _judge(self, views: Views, question: Any) -> tuple[Choice, str]:
        parsed = parse_query(question.query)
        target = question.target_class or (parsed.target if parsed else "")
        relation = parsed.relation if parsed else None
        return judge(views, relation, target, self._anchors(question, parsed)), target

    def _difficulty(self, views: Views, obs: Observation, target: str, margin: float | None) -> Any:
        return seen_difficulty(
            obs.seen, obs.scale, margin_m=margin, views=len(views), low_detail=self.detail == "low",
            distractors=max(0, len(views.of_class(obs.frame, target)) - 1),
        )

    def _noisy_view(
        self, question: q.Question, views: Views, view: Observation, target: str,
        margin: float | None = None, runner_up: Observation | None = None,
    ) -> tuple[int, Observation | None]:
        """The image (and object) named after the question's one error draw.

        An error names the runner-up object when there is one (half of the
        time when other images exist too), else an image that does not show
        the object at that place.
        """
        rng = self._rng(question)
        p = self.noise.error_probability(self.noise.image_choice_error,
                                         self._difficulty(views, view, target, margin))
        others = [
            i for i in range(len(views))
            if i != view.frame and not any(same_place(view, o) for o in views.of_class(i, target))
        ] or [i for i in range(len(views)) if i != view.frame]
        if rng.random() >= p or (runner_up is None and not others):
            return view.frame, view
        if runner_up is not None and (not others or rng.random() < 0.5):
            return runner_up.frame, runner_up
        i = others[int(rng.integers(len(others)))]
        shown = views.of_class(i, target)
        return i, shown[0] if shown else None

    def _answer_image(self, question: Any, views: Views, choice: Choice, target: str) -> tuple[int, str]:
        assert choice.view is not None
        runner = choice.ranked[1].best_view if choice.found and len(choice.ranked) > 1 else None
        idx, obs = self._noisy_view(question, views, choice.view, target, choice.margin_m, runner)
        ids = question.image_ids
        desc = describe(target, obs, views.frames[idx].shape, ids[idx]) if obs is not None else ""
        return idx, desc

    # -- image choices -------------------------------------------------------------
    def _target_choice(self, question: Any) -> q.Answer:
        views = self._views(question.images)
        choice, target = self._judge(views, question)
        if choice.view is None:
            return q.ImageChoiceAnswer(image_id=None, found=False, reason=choice.reason)
        idx, desc = self._answer_image(question, views, choice, target)
        return q.ImageChoiceAnswer(image_id=question.image_ids[idx], found=choice.found, reason=choice.reason,
                                   description=desc)

    def _oss(self, question: q.OSSSelection) -> q.Answer:
        if question.seek == "target":
            return self._target_choice(question)
        views = self._views(question.images)
        ranked = views.frames_by_class(question.anchor_class)
        if not ranked:
            return q.ImageChoiceAnswer(image_id=None, found=False, reason="the anchor class is not recognisable")
        idx, _ = self._noisy_view(question, views, ranked[0], question.anchor_class)
        return q.ImageChoiceAnswer(image_id=question.image_ids[idx], found=True, reason="the anchor is shown best")

    def _unverifiable_retrieval(self, question: q.UnverifiableRetrieval) -> q.Answer:
        views = self._views(question.images)
        ids = question.image_ids
        ranked = [o.frame for o in views.frames_by_class(question.anchor_class)]
        if ranked:
            first, _ = self._noisy_view(question, views, views.frames_by_class(question.anchor_class)[0],
                                        question.anchor_class)
            ranked = [first] + [i for i in ranked if i != first]
        best = views.best_of_class(question.target_class)
        return q.UnverifiableRetrievalAnswer(
            anchor_image_ids=[ids[i] for i in ranked[:TOP_ANCHOR_IMAGES]],
            target_class_image_id=None if best is None else ids[best.frame],
        )

    def _verifiable_retrieval(self, question: q.VerifiableRetrieval) -> q.Answer:
        views = self._views(question.images)
        ids = question.image_ids
        choice, target = self._judge(views, question)
        anchor = views.best_of_class(question.anchor_class)
        best = views.best_of_class(question.target_class)
        target_id, desc = None, ""
        if choice.found and choice.view is not None:
            idx, desc = self._answer_image(question, views, choice, target)
            target_id = ids[idx]
        return q.VerifiableRetrievalAnswer(
            found=target_id is not None, target_image_id=target_id,
            anchor_image_id=None if anchor is None else ids[anchor.frame], description=desc,
            target_class_image_id=None if best is None else ids[best.frame],
        )

    def _fallback(self, question: q.FallbackChoice) -> q.Answer:
        views = self._views(question.images)
        choice, target = self._judge(views, question)
        if choice.view is None:
            return q.FallbackAnswer(image_id=None, match="none")
        idx, _ = self._answer_image(question, views, choice, target)
        return q.FallbackAnswer(image_id=question.image_ids[idx], match="query" if choice.found else "class")

    # -- views of one object -----------------------------------------------------------
    def _good_views(self, question: q.GoodViews) -> q.Answer:
        """Views showing the object: re-identified by appearance when the reference shows it boxed.

        This is the one question answered by recognising the same object in
        other images: it shows the object itself (boxed in the reference
        image) and asks for views of it, which a VLM answers from its
        appearance. Without a usable reference, the object is the one at the
        place the ring looks at (``target_point``), per image, by place.
        """
        views = self._views(question.images)
        obj = None
        ref = question.reference
        if ref is not None and question.reference_box is not None and ref.scan_id == views.evidence[0].scan_id:
            try:  # a reference frame without an instance image is simply not used
                obj = instance_in_box(require_truth(ref), question.reference_box) or None
            except ValueError:
                obj = None
        point = None if question.target_point is None else np.asarray(question.target_point, float).reshape(3)
        per: list[tuple[bool, float, int]] = []
        for i in range(len(views)):
            for o in views.of_class(i, question.target_class):
                if obj is not None:
                    hit = o.seen.obj_id == obj
                elif point is not None:
                    hit = len(o.seen.points) > 0 and float(
                        np.min(np.linalg.norm(o.seen.points - point, axis=1))) <= GOOD_VIEW_RADIUS_M
                else:
                    hit = True
                if hit:
                    per.append((o.seen.cut, -o.seen.pixels, i))
                    break
        ranked = [i for _, _, i in sorted(per)][: max(0, question.max_views)]
        return q.GoodViewsAnswer(image_ids=[question.image_ids[i] for i in ranked])

    def _compare(self, question: q.Compare) -> q.Answer:
        """Same position: an object of the class today within ``SAME_POSITION_M`` of the remembered one."""
        scale = shown_scale(question.before.shape, 1, self.detail)
        before = self._views([question.before], scale).best_of_class(question.object_class)
        same = False
        if before is not None and before.centre is not None:
            after = self._views([question.after], scale).of_class(0, question.object_class)
            same = any(a.centre is not None and np.linalg.norm(a.centre - before.centre) <= SAME_POSITION_M
                       for a in after)
        d = None if before is None else seen_difficulty(before.seen, scale, low_detail=self.detail == "low")
        if self._rng(question).random() < self.noise.error_probability(self.noise.compare_flip_rate, d):
            same = not same
        return q.CompareAnswer(same_position=bool(same))

    # -- one image, boxes ------------------------------------------------------------
    def _box_choice(self, question: q.BoxChoice) -> q.Answer:
        truth = require_truth(question.image)
        scale = shown_scale(question.image.shape, 1, self.detail)
        views = self._views([question.image], scale)
        dets = question.detections
        fe = views.evidence[0]
        owners: list[int] = []
        for box in dets.xyxy:
            obj = instance_in_box(truth, box)
            cat = views.category(0, obj) if obj in fe.seen else None
            owners.append(obj if cat is not None and same_category(cat, question.target_class) else 0)
        boxes = [i for i, o in enumerate(owners) if o]
        if not boxes:
            return q.BoxChoiceAnswer(box_index=None)
        choice, _ = self._judge(views, question)
        at = described_point(question.description)
        margin = None
        h, w = truth.shape
        if at is not None:  # the step that chose the image said where the object is
            dist = np.linalg.norm(dets.centers[boxes] / np.array([w, h]) - np.array(at), axis=1)
            order = np.argsort(dist, kind="stable")
            pick = boxes[int(order[0])]
            if len(order) > 1 and owners[boxes[int(order[1])]] != owners[pick]:
                depth = fe.seen[owners[pick]].depth or 1.0
                margin = float(dist[order[1]] - dist[order[0]]) * w * depth / question.image.intrinsics.fx
        elif choice.found and choice.view is not None and choice.view.seen.obj_id in {owners[i] for i in boxes}:
            mine = [i for i in boxes if owners[i] == choice.view.seen.obj_id]
            fit = box_iou_2d(dets.xyxy[mine], np.asarray(choice.view.seen.bbox, np.float64))[:, 0]
            pick, margin = mine[int(np.argmax(fit))], choice.margin_m
        else:
            shown = {o.seen.obj_id: o.quality for o in views.of_class(0, question.target_class)}
            pick = max(boxes, key=lambda i: (shown.get(owners[i], 0.0), float(dets.scores[i]), -i))
        rng = self._rng(question)
        seen = fe.seen[owners[pick]]
        d = seen_difficulty(seen, scale, margin_m=margin, low_detail=self.detail == "low",
                            distractors=len({owners[i] for i in boxes}) - 1)
        if len(dets) > 1 and rng.random() < self.noise.error_probability(self.noise.box_choice_error, d):
            others = [i for i in boxes if owners[i] != owners[pick]] or [i for i in range(len(dets)) if i != pick]
            pick = others[int(rng.integers(len(others)))]
        return q.BoxChoiceAnswer(box_index=int(pick))

    def _size_limit(self, question: q.SizeLimit) -> q.Answer:
        truth = require_truth(question.image)
        h, w = truth.shape
        obj = instance_in_box(truth, question.box)
        fe = frame_evidence(question.image)
        large = text.is_large_category(question.target_class)
        if obj in fe.seen:
            label = self.labels.get(question.image.scan_id, {}).get(obj)
            large = large or (label is not None and text.is_large_category(label))
            pts = fe.seen[obj].points
            if len(pts) >= 10:
                lo, hi = np.percentile(pts, [2, 98], axis=0)
                large = large or float(np.max(hi - lo)) > LARGE_EXTENT_M
            cut = fe.seen[obj].cut
        else:
            b = np.asarray(question.box, float).reshape(4)
            cut = bool(b[0] <= 0 or b[1] <= 0 or b[2] >= w - 1 or b[3] >= h - 1)
        return q.SizeLimitAnswer(large=bool(large), cut_off=bool(cut))
