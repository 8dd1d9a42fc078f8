"""The oracle perception: a backend with stated rules, for offline runs and upper bounds.

What it is
----------
The oracle recognises perfectly what is visible in the frames it is given and
nothing more. It reads only those frames (RGB-D, pose, intrinsics and the
instance-id image ``Frame.truth``) and a label map ``labels[scan_id][objectId]
-> category``. It never reads the scene, its mesh or object list, nor the
sample's target id. Spatial relations are resolved from 3D evidence: each
visible instance's truth mask back-projected with the frame's depth and pooled
over all frames of one question (same scan and objectId = the same object).
When the evidence is absent it says so ("not found", ``image_id=None``).

Shared definitions (``cgb.perception.oracle.evidence``)
-------------------------------------------------------
- *visible*: at least 0.05% of the image's pixels in the truth mask.
- *visibility* of an instance in a frame: its pixel count, halved when the
  mask touches the image border; an instance's *best frame* maximises it.
- *category match*: names equal after normalisation
  (``cgb.perception.oracle.text``).
- *relation resolution*: per scan, the anchor of each anchor class is its most
  visible instance; the benchmark's Sr3D rules (``cgb.benchmark.relations.
  resolve``: 0.2 m margin on minimum point distances, support / vertical on the
  clouds' axis-aligned boxes, between via the anchors' footprint hull) pick the
  one target-class instance satisfying the relation, or none when none does or
  it is ambiguous; for closest/farthest a single seen candidate is the answer.

Rules per question
------------------
- QueryAnalysis: the templated utterance is split at the longest relation
  phrase (``RELATION_PHRASES``); target before, anchor(s) after ("X and Y" for
  between); no conditions. Unknown wording -> invalid answer.
- QueryClassification: verifiable = support or vertical relation (``VERIFIABLE``).
- RelationParsing: supported_by/above -> up, supporting/below -> down,
  closest -> near, farthest -> far, between -> between.
- ImageSelection, OSSSelection(seek="target"), SRASTargetChoice: the
  target-class instance that satisfies the relation -> its best frame,
  ``found=True``; ``description`` says where it is in the image. Target-class
  objects seen but the relation not resolvable (anchor unseen, or no
  unambiguous winner) -> a best guess, as a real VLM makes: the most visible
  target-class instance's best frame with ``found=False`` (``reason`` says
  which case). Nothing of the target class seen -> ``image_id=None``.
- OSSSelection(seek="anchor"): best frame of the most visible anchor-class
  instance; none -> not found.
- UnverifiableRetrieval: up to 3 frames ranked by the best anchor-class
  visibility in them; ``target_class_image_id`` = best frame of the most
  visible target-class instance (None if none).
- VerifiableRetrieval: ``found`` when a target-class instance satisfies the
  relation; ``target_image_id`` its best frame (else None); ``anchor_image_id``
  the anchor's best frame; a short description (where in the image);
  ``target_class_image_id`` as above.
- Compare(object_class, before, after): the most visible instance of the class
  in ``before``; same position when an instance of that class in ``after`` has
  its visible points' centroid within 0.15 m of the before-centroid (by class
  and 3D position, not by id). Not visible in ``before`` (or no depth) -> False.
- FallbackChoice: a frame where the query resolves -> match "query"; else the
  most visible target-class instance's best frame -> "class"; else "none".
- GoodViews: the object is the instance under ``reference_box`` in
  ``reference`` when that frame is of the same scan as the views (re-
  identification), else the target-class instance with a visible point nearest
  ``target_point`` (within 1 m; without a point: the most visible one); the
  frames showing it, uncut views first, then by pixel count; at most
  ``max_views``. Not seen -> empty list.
- BoxChoice: each box -> the instance whose mask's bounding box fits it best
  (``instance_in_box``); among boxes of target-class instances: the one of the
  instance resolving the query in this image, else the one nearest the place
  the ``description`` of an earlier oracle answer gives ("centred at 23% of the
  width and 71% of the height"), else the box of the most visible target-class
  instance. No target-class box -> None.
- SizeLimit: large = a large category (``is_large_category``) or the visible
  extent (2nd-98th percentile of its points) above 1.2 m; cut_off = its mask
  touches the image border.
- CategoryJudge: candidates whose normalised name equals the target class's.
- OracleDetector: every visible instance of a phrase's category, box = the
  bounding box of its mask, score 0.9, label = the phrase.
- OracleSegmenter: the mask of the instance the box (and point) prompts for,
  within the box plus 3 px (``cgb.perception.oracle.vision``).

Answers carry ``Usage(calls=1)`` and no tokens. Noise: ``NoiseModel`` with
presets ``none`` (exact) and ``paper`` (``cgb.perception.oracle.noise``):
detector misses 8%, 0.1 false boxes per phrase, 6 px box jitter, masks
bleeding 0-8 px (at 1296 px width), 20% wrong image choices, 10% wrong box
choices (asked only when there are several boxes), 5% flipped Compare
answers; set so that the module success rates in a method's pipeline land
near the paper's (detection 89%, box choice 96%, image choice 80%).
Every draw is seeded by ``seed`` and the question's content (including
``repeat``), never by call order.
"""

from __future__ import annotations

from cgb.perception.oracle.backend import OracleVLM
from cgb.perception.oracle.evidence import (
    RELATION_SOURCE,
    Evidence,
    FrameEvidence,
    Instance,
    frame_evidence,
)
from cgb.perception.oracle.noise import PRESETS, NoiseModel, resolve_noise
from cgb.perception.oracle.text import (
    is_large_category,
    normalize_category,
    parse_query,
    same_category,
)
from cgb.perception.oracle.vision import OracleDetector, OracleSegmenter, instance_in_box

__all__ = [
    "PRESETS",
    "RELATION_SOURCE",
    "Evidence",
    "FrameEvidence",
    "Instance",
    "NoiseModel",
    "OracleDetector",
    "OracleSegmenter",
    "OracleVLM",
    "frame_evidence",
    "instance_in_box",
    "is_large_category",
    "normalize_category",
    "parse_query",
    "resolve_noise",
    "same_category",
]
