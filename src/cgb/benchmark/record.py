"""The benchmark's records: relation vocabulary and the test ``Sample``.

A sample pairs a current scan S_c (where the target must be found) with a
previous scan S_p (whose memory frames the robot holds). ``samples.jsonl``
holds one ``Sample.to_json()`` per line.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from cgb.benchmark.utterances import ALL_WORDS
from cgb.geometry import Box3D

#: Fine relation names (ReferIt3D/Sr3D minus allocentric), in a fixed order.
RELATIONS = ("closest", "farthest", "above", "below", "supported_by", "supporting", "between")

#: Fine relation -> ReferIt3D's coarse reference type.
COARSE_TYPE = {
    "closest": "horizontal",
    "farthest": "horizontal",
    "above": "vertical",
    "below": "vertical",
    "supported_by": "support",
    "supporting": "support",
    "between": "between",
}

#: Support and vertical relations can be checked from one view of target and
#: anchor; proximity and between need the whole room (paper, query classification).
VERIFIABLE = {r: COARSE_TYPE[r] in ("support", "vertical") for r in RELATIONS}

SCHEMA_VERSION = 1


class RecordError(ValueError):
    """A malformed benchmark record (names the file, line and field)."""


def not_utf8(path: str | Path) -> RecordError:
    """The error for a text file that is not UTF-8, naming its first bad line and byte."""
    with open(path, "rb") as f:
        for n, raw in enumerate(f, start=1):
            try:
                raw.decode("utf-8")
            except UnicodeDecodeError as e:
                return RecordError(f"{path}: line {n}: not UTF-8 text (byte {e.start + 1} of the line is "
                                   f"0x{raw[e.start]:02x}); the file is damaged or in another encoding")
    return RecordError(f"{path}: not UTF-8 text")


class RelationFacts:
    """What follows from a record's fine ``relation`` (shared by samples and descriptions)."""

    relation: str

    @property
    def coarse_type(self) -> str:
        return COARSE_TYPE[self.relation]

    @property
    def verifiable(self) -> bool:
        return VERIFIABLE[self.relation]


@dataclass
class Sample(RelationFacts):
    """One test sample of the benchmark."""

    sample_id: str
    """Stable id, unique in the benchmark."""
    scene_id: str
    """Reference scan id of the scene."""
    current_scan: str
    """S_c: the scan the robot is in today (ground truth lives here)."""
    previous_scan: str
    """S_p: the scan the robot remembers (memory frames)."""
    utterance: str
    """The query D_c."""
    target_id: int
    """objectId of the target in S_c."""
    target_label: str
    """Target category."""
    anchor_ids: list[int]
    """objectIds of the anchor(s) in S_c (two for ``between``)."""
    anchor_labels: list[str]
    """Anchor categories, same order as ``anchor_ids``."""
    relation: str
    """Fine relation, one of ``RELATIONS``."""
    gt_box: Box3D
    """Axis-aligned box of the target's vertices in S_c, standardized frame."""
    distractor_ids: list[int] = field(default_factory=list)
    """Same-category instances in S_c other than the target."""
    target_status: str = "static"
    """Target's change from S_p to S_c (``ChangeStatus`` value)."""
    anchor_status: list[str] = field(default_factory=list)
    """Each anchor's change from S_p to S_c."""
    stimulus_id: str = ""
    """ReferIt3D-style stimulus id of the description."""

    @property
    def unique(self) -> bool:
        """True when the target is the only instance of its category in S_c."""
        return not self.distractor_ids

    def to_json(self) -> str:
        d = asdict(self)
        d["gt_box"] = self.gt_box.to_list()
        return json.dumps(d, sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "sample") -> Sample:
        try:
            d = dict(d)
            d["gt_box"] = Box3D.from_list(d["gt_box"])
            if d["relation"] not in RELATIONS:
                raise RecordError(f"{where}: field 'relation': unknown relation {d['relation']!r}")
            return cls(**d)
        except KeyError as e:
            raise RecordError(f"{where}: missing field {e.args[0]!r}") from None
        except TypeError as e:
            raise RecordError(f"{where}: {e}") from None
        except ValueError as e:
            if isinstance(e, RecordError):
                raise
            raise RecordError(f"{where}: field 'gt_box': {e}") from None

    @classmethod
    def from_json(cls, line: str, where: str = "sample") -> Sample:
        try:
            d = json.loads(line)
        except json.JSONDecodeError as e:
            raise RecordError(f"{where}: invalid JSON ({e.msg} at column {e.colno})") from None
        if not isinstance(d, dict):
            raise RecordError(f"{where}: expected a JSON object")
        return cls.from_dict(d, where)


#: Phrases of earlier ``cgb`` templates, no longer written but still read.
LEGACY_PHRASES: dict[str, tuple[str, ...]] = {
    "supporting": ("holding up", "under and supporting"), "farthest": ("furthest from",),
}

#: Words a reader should take for each relation: what the templates write (Sr3D's
#: and the paper's, every condition; ``cgb.benchmark.utterances.ALL_WORDS``) and
#: ``LEGACY_PHRASES``.
RELATION_PHRASES: dict[str, tuple[str, ...]] = {
    r: ALL_WORDS[r] + LEGACY_PHRASES.get(r, ()) for r in RELATIONS
}
