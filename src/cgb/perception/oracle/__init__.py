"""The oracle perception: a stand-in for a VLM and detectors that judges from the images it is shown.

What it sees
------------
Only the frames a question hands it: their RGB, depth, pose and intrinsics,
the instance layer (read through ``truth.require_truth``, its one channel to
it) and a label map ``labels[scan_id][objectId] -> category``, which is what
recognising an object's class amounts to. It never reads the scene, its mesh
or object list, the sample, its target or anchor ids, or frames it was not
given, and it imports no benchmark relation or description code (a test
enforces it). It sees each image at the size the VLM would receive it:
stitched into the chat backend's grid for that many views, then shrunk by the
image detail (``evidence.shown_scale``); objects too small at that size are
not recognised.

What it judges, and how
-----------------------
- per image (``evidence``): visible instances, pixels, mask box and centre,
  depth, truncation and occlusion (share of the outline on the border / next
  to a nearer surface), brightness and edge contrast, contact between masks,
  the visible surface back-projected from depth;
- relations (``judgement``): only inside one image, between objects it shows,
  with the oracle's own rules (surface distance for closest / farthest,
  vertical clearance and footprint overlap for above / below, contact in the
  image plus height and cover for support, top-view position on the anchors'
  segment for between); across the images of one question, objects are
  matched by place, never by instance id;
- text (``text``): the query parser ``cgb.perception.query.parse_query``
  (ReferIt3D Sr3D phrasings); verifiable = support or vertical.

Rules per question (``backend.OracleVLM``)
------------------------------------------
- QueryAnalysis / QueryClassification / RelationParsing / CategoryJudge: ``text``.
- ImageSelection, SRASTargetChoice, OSSSelection(seek="target"): the judged
  object's best view, ``found`` when the relation was judged and fits; else
  the best-shown target-class object with ``found=False``; nothing of the
  class recognisable -> ``image_id=None``. ``description`` says where the
  object is in the image ("centred at 23% of the width and 71% of the height").
- OSSSelection(seek="anchor"): the image showing the anchor class best.
- UnverifiableRetrieval: up to 3 images showing the anchor class best;
  ``target_class_image_id`` = the image showing the target class best.
- VerifiableRetrieval: ``found`` when an image shows a target-class object
  fitting the relation; its image, the anchor's best image, a description.
- FallbackChoice: an image where the query fits -> "query"; else the target
  class's best image -> "class"; else "none".
- Compare: the best-shown object of the class in ``before``; same position
  when one of that class in ``after`` has its visible surface's centre within
  0.15 m (class and place, not id).
- GoodViews: the one question answered by re-identifying an object (it is
  shown boxed in ``reference``; a VLM recognises it by appearance); without a
  reference, the target-class object near ``target_point`` per image. Uncut
  views first, then by pixels; at most ``max_views``.
- BoxChoice: among boxes on target-class objects: the one nearest the place
  an earlier answer's ``description`` gives, else the object the relation
  picks in this image, else the most visible one.
- SizeLimit: large = a large category or a visible extent above 1.2 m;
  cut_off = the mask touches the image border.
- ``vision.OracleDetector``: every visible instance of a phrase's category,
  box = its mask's box; ``vision.OracleSegmenter``: the mask the prompt points at.

Errors (``noise``): presets ``none`` (exact), ``paper`` (flat rates, the
continuity preset) and ``vlm`` (error probabilities that grow with the
relational margin, the target's visible fraction and size as shown,
same-class distractors in view, the number of images, low detail, darkness
and low contrast; base rates fitted at the module level, see
``docs/oracle.md``). One seeded draw per question, by content, never by call
order. Answers carry ``Usage(calls=1)`` and no tokens.
"""

from __future__ import annotations

from cgb.perception.oracle.backend import OracleVLM
from cgb.perception.oracle.evidence import FrameEvidence, Seen, frame_evidence, shown_scale
from cgb.perception.oracle.judgement import Choice, Observation, Views, judge, relation_score
from cgb.perception.oracle.noise import PRESETS, Difficulty, NoiseModel, resolve_noise
from cgb.perception.oracle.text import is_large_category
from cgb.perception.oracle.vision import OracleDetector, OracleSegmenter, instance_in_box
from cgb.perception.query import normalize_category, parse_query, same_category
from cgb.truth import require_truth

__all__ = [
    "PRESETS",
    "Choice",
    "Difficulty",
    "FrameEvidence",
    "NoiseModel",
    "Observation",
    "OracleDetector",
    "OracleSegmenter",
    "OracleVLM",
    "Seen",
    "Views",
    "frame_evidence",
    "instance_in_box",
    "is_large_category",
    "judge",
    "normalize_category",
    "parse_query",
    "relation_score",
    "require_truth",
    "resolve_noise",
    "same_category",
    "shown_scale",
]
