"""Templated spatial descriptions ("the chair farthest from the cabinet") of every scan.

For each scan, every (target, relation, anchor) that the Sr3D rules make
unambiguous becomes a ``Description``:

- target classes: classes present in at least ``min_scenes_per_class`` scenes
  of the root, plus every class with an object that changes between two scans
  of its scene; a target needs at most ``max_distractors`` same-class
  distractors in its scan;
- anchor classes: the target classes plus ``EXTRA_ANCHORS``; an anchor is
  the only instance of its class in the scan and differs from the target class;
  excluded anchors per relation family; structure and vague classes never;
- between: the anchor nearer to the target comes first;
- one description per (target class, anchor class(es), direction) in a scan,
  where direction groups relations a reader could confuse (on/above: up,
  supporting/below: down; closest, farthest and between are their own).

Utterances come from ``cgb.benchmark.utterances`` (Sr3D's templates; the
closest "next to" and between "in the middle of" wordings where Sr3D's
conditions hold). ``descriptions.csv`` has Sr3D's columns in Sr3D's encodings
(``cgb.benchmark.sr3d_format``: Python-literal lists, ``tokens``) plus ours
(scene_id, verifiable, target_status, anchor_status); ``reference_type`` is
the fine relation in ``cgb``'s one spelling (``supported_by``).
"""

from __future__ import annotations

import csv
import itertools
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from cgb.benchmark import relations as rel
from cgb.benchmark.record import RELATIONS, RecordError, RelationFacts, not_utf8
from cgb.benchmark.sr3d_format import (
    RELATION_ALIASES,
    SR3D_COLUMNS,
    decode_int_list,
    decode_list,
    encode_list,
    sr3d_row,
    stimulus_id,
)
from cgb.benchmark.utterances import make_utterance
from cgb.csvsafe import safe_row, unquoted_row
from cgb.scenes.categories import (
    EXCLUDED_ANCHORS_HORIZONTAL,
    EXCLUDED_ANCHORS_VERTICAL,
    EXTRA_ANCHORS,
    referable,
)
from cgb.scenes.errors import atomic_open
from cgb.scenes.model import ChangeStatus, ObjectInstance, Scan, SceneHistory

#: Utterance templates of a build unless told otherwise (``utterances.STYLES``).
DEFAULT_STYLE = "sr3d"

#: Direction groups for the uniqueness rule (see module docstring).
DIRECTION = {
    "closest": "closest", "farthest": "farthest", "between": "between",
    "supported_by": "up", "above": "up", "supporting": "down", "below": "down",
}


@dataclass
class Description(RelationFacts):
    """One referential description of a target in one scan (a row of descriptions.csv)."""

    scan_id: str
    scene_id: str
    target_id: int
    target_label: str
    """Target category (ReferIt3D's ``instance_type``)."""
    relation: str
    """Fine relation, one of ``RELATIONS``."""
    anchor_ids: list[int]
    anchor_labels: list[str]
    """Anchor categories (ReferIt3D's ``anchors_types``), same order as ``anchor_ids``."""
    utterance: str
    distractor_ids: list[int] = field(default_factory=list)
    target_status: str = ChangeStatus.STATIC.value
    """Change of the target across the scene's other scans (see ``scan_change_status``)."""
    anchor_status: list[str] = field(default_factory=list)

    @property
    def instance_type(self) -> str:
        return self.target_label

    @property
    def stimulus_id(self) -> str:
        """ReferIt3D form: scan-class-#instances-target-distractors... (``sr3d_format``)."""
        return stimulus_id(self.scan_id, self.target_label, self.target_id, self.distractor_ids)

    @property
    def key(self) -> tuple:
        """Identity of the description within a benchmark."""
        return (self.scan_id, self.target_id, self.relation, tuple(self.anchor_ids))


@dataclass
class Classes:
    """Which categories may be targets and anchors in a root."""

    targets: frozenset[str]
    anchors: frozenset[str]
    status_source: str = "annotated"
    """Where change status came from (``SceneHistory.status``'s ``source``); descriptions use the same."""


def class_sets(scenes: list[SceneHistory], min_scenes_per_class: int = 4, status_source: str = "annotated") -> Classes:
    """Target classes (frequent or changing) and anchor classes (targets + large ones).

    "Changing" follows ``status_source``: the annotations by default, or box geometry.
    """
    scenes_with: dict[str, set[str]] = defaultdict(set)
    changing: set[str] = set()
    for scene in scenes:
        for scan in scene.scans:
            for o in scan.non_structure().values():
                scenes_with[o.category].add(scene.id)
        for other in scene.rescans:
            cats = {**{i: o.category for i, o in scene.reference.non_structure().items()},
                    **{i: o.category for i, o in other.non_structure().items()}}
            for oid, st in scene.status(other.id, scene.reference.id, status_source).items():
                if st != ChangeStatus.STATIC:
                    changing.add(cats[oid])
    targets = {c for c, s in scenes_with.items() if len(s) >= min_scenes_per_class} | changing
    targets = frozenset(c for c in targets if referable(c))
    anchors = frozenset(c for c in targets | EXTRA_ANCHORS if referable(c))
    return Classes(targets, anchors, status_source)


def scan_change_status(scene: SceneHistory, scan_id: str, source: str = "annotated") -> dict[int, str]:
    """Per object of a scan: ``moved`` if it moved w.r.t. any other scan of the
    scene, else ``added`` if some other scan lacks it, else ``static``."""
    scan = scene.scan(scan_id)
    out = {oid: ChangeStatus.STATIC.value for oid in scan.non_structure()}
    for other in scene.scans:
        if other.id == scan_id:
            continue
        for oid, st in scene.status(other.id, scan_id, source).items():
            if oid not in out or st == ChangeStatus.STATIC:
                continue
            if st == ChangeStatus.MOVED or out[oid] == ChangeStatus.STATIC.value:
                out[oid] = st.value
    return out


def _horizontal(targets: list[ObjectInstance], anchor: ObjectInstance) -> list[tuple[str, ObjectInstance]]:
    if len(targets) < 2:
        return []
    dist = dict(zip((t.id for t in targets), rel.min_distances([t.vertices for t in targets], anchor.vertices),
                    strict=True))
    by_id = {t.id: t for t in targets}
    out = []
    for mode in ("closest", "farthest"):
        win = rel.choose_extreme(dist, mode)
        if win is not None:
            out.append((mode, by_id[win]))
    return out


def _vertical(targets: list[ObjectInstance], anchor: ObjectInstance) -> list[tuple[str, ObjectInstance]]:
    found: dict[str, list[tuple[str, ObjectInstance]]] = defaultdict(list)
    for t in targets:
        r = rel.vertical_relation(t.box, anchor.box, t.category, anchor.category)
        if r is not None:
            found[DIRECTION[r]].append((r, t))
    # One instance per direction, else "the pillow on the bed" would be ambiguous.
    return [hits[0] for hits in found.values() if len(hits) == 1]


def _between(targets: list[ObjectInstance], a: ObjectInstance, b: ObjectInstance) -> ObjectInstance | None:
    verdicts = {t.id: rel.between(t.box, a.box, b.box) for t in targets}
    if any(v is None for v in verdicts.values()):
        return None  # an ambiguous instance spoils the combination
    hits = [t for t in targets if verdicts[t.id]]
    if len(hits) != 1:
        return None
    others = [t.box for t in targets if t.id != hits[0].id]
    return hits[0] if rel.far_from_distractors(hits[0].box, others) else None


def _wording(r: str, t: ObjectInstance, anc: list[ObjectInstance], objs: dict[int, ObjectInstance]) -> dict:
    """Sr3D's template conditions of one reference: ``next_to`` (closest), ``in_center`` (between)."""
    if r == "closest":
        d = rel.min_distance(t.vertices, anc[0].vertices)
        others = [o.box for i, o in objs.items() if i not in (t.id, anc[0].id)]
        return {"next_to": rel.next_to(t.box, anc[0].box, d, others)}
    if r == "between":
        return {"in_center": rel.in_center(t.box, anc[0].box, anc[1].box)}
    return {}


def scan_descriptions(
    scene: SceneHistory, scan: Scan, classes: Classes, *, max_distractors: int = 6, seed: int = 0,
    style: str = DEFAULT_STYLE,
) -> list[Description]:
    """Every valid description of one scan, in a deterministic order.

    ``style`` chooses the utterance templates (``cgb.benchmark.utterances.STYLES``).
    """
    objs = scan.non_structure()
    by_cat: dict[str, list[ObjectInstance]] = defaultdict(list)
    for oid in sorted(objs):
        by_cat[objs[oid].category].append(objs[oid])
    anchors = sorted((c for c, v in by_cat.items() if len(v) == 1 and c in classes.anchors))
    status = scan_change_status(scene, scan.id, classes.status_source)
    found: list[tuple[str, ObjectInstance, list[ObjectInstance]]] = []
    for cat in sorted(c for c in by_cat if c in classes.targets):
        targets = by_cat[cat]
        if len(targets) - 1 > max_distractors:
            continue
        stacked = rel.heavily_intersecting([t.box for t in targets])
        for acat in anchors:
            if acat == cat:
                continue
            anchor = by_cat[acat][0]
            if acat not in EXCLUDED_ANCHORS_HORIZONTAL:
                found += [(r, t, [anchor]) for r, t in _horizontal(targets, anchor)]
            if acat not in EXCLUDED_ANCHORS_VERTICAL and not stacked:
                found += [(r, t, [anchor]) for r, t in _vertical(targets, anchor)]
        pair_classes = [a for a in anchors if a != cat and a not in EXCLUDED_ANCHORS_HORIZONTAL]
        for ca, cb in itertools.combinations(pair_classes, 2):
            a, b = by_cat[ca][0], by_cat[cb][0]
            t = _between(targets, a, b)
            if t is not None:
                # Nearer anchor first: agents that use one anchor (MCG) take the first.
                da, db = rel.min_distances([a.vertices, b.vertices], t.vertices)
                found.append(("between", t, [a, b] if da <= db else [b, a]))
    out = []
    for r, t, anc in found:
        distractors = [o.id for o in by_cat[t.category] if o.id != t.id]
        labels = [a.category for a in anc]
        utt = make_utterance(r, t.category, labels, seed=seed, key=f"{scan.id}:{t.id}:{r}:{[a.id for a in anc]}",
                             style=style, **_wording(r, t, anc, objs))
        out.append(Description(
            scan_id=scan.id, scene_id=scene.id, target_id=t.id, target_label=t.category,
            relation=r, anchor_ids=[a.id for a in anc], anchor_labels=labels, utterance=utt,
            distractor_ids=distractors, target_status=status.get(t.id, "static"),
            anchor_status=[status.get(a.id, "static") for a in anc],
        ))
    return out


def generate_descriptions(
    scenes: list[SceneHistory], *, min_scenes_per_class: int = 4, max_distractors: int = 6, seed: int = 0,
    classes: Classes | None = None, style: str = DEFAULT_STYLE,
) -> list[Description]:
    """Descriptions of every scan of every scene (see the module docstring for the rules).

    ``classes`` overrides the target/anchor classes derived from ``scenes``
    (a parallel build computes them once over the whole root).
    """
    classes = classes or class_sets(scenes, min_scenes_per_class)
    out: list[Description] = []
    for scene in scenes:
        for scan in scene.scans:
            out += scan_descriptions(scene, scan, classes, max_distractors=max_distractors, seed=seed, style=style)
    return out


# --- descriptions.csv --------------------------------------------------------------------

#: Sr3D's columns (``cgb.benchmark.sr3d_format``), then ours.
CSV_COLUMNS = (*SR3D_COLUMNS, "scene_id", "verifiable", "target_status", "anchor_status")


def _row(i: int, d: Description) -> dict[str, str]:
    return {
        **sr3d_row(i, scan_id=d.scan_id, stimulus=d.stimulus_id, instance_type=d.instance_type,
                   target_id=d.target_id, distractor_ids=d.distractor_ids, utterance=d.utterance,
                   anchor_ids=d.anchor_ids, relation=d.relation, coarse_type=d.coarse_type,
                   anchors_types=d.anchor_labels),
        "scene_id": d.scene_id, "verifiable": str(d.verifiable), "target_status": d.target_status,
        "anchor_status": encode_list(d.anchor_status),
    }


def write_descriptions_csv(path: str | Path, descs: list[Description]) -> None:
    """Write ``descriptions.csv`` atomically (temp file + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "w", encoding="utf-8", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_COLUMNS, lineterminator="\n")
        w.writeheader()
        for i, d in enumerate(descs):
            w.writerow(safe_row(_row(i, d)))


def parse_relation(text: str) -> str:
    """A relation name as written in a CSV (Sr3D's "supported-by" too); ``ValueError`` if unknown."""
    r = RELATION_ALIASES.get(text.strip(), text.strip())
    if r not in RELATIONS:
        raise ValueError(f"unknown relation {text!r} (expected one of {', '.join(RELATIONS)})")
    return r


def read_descriptions_csv(path: str | Path) -> list[Description]:
    """Read ``descriptions.csv``; a bad row raises ``RecordError`` naming file, line and field."""
    path = Path(path)
    try:
        with path.open("r", encoding="utf-8", newline="") as f:
            return _read_descriptions(path, csv.DictReader(f))
    except UnicodeDecodeError:
        raise not_utf8(path) from None


def _read_descriptions(path: Path, reader: csv.DictReader) -> list[Description]:
    out: list[Description] = []
    try:
        missing = [c for c in CSV_COLUMNS if c not in (reader.fieldnames or ())]
        if missing:
            raise RecordError(f"{path}: missing columns {missing}")
        for line, row in enumerate(reader, start=2):
            row = unquoted_row(row)
            if None in row or None in row.values():  # csv's marks of a long and a short row
                have = sum(k is not None and v is not None for k, v in row.items()) + len(row.get(None) or ())
                raise RecordError(f"{path}: line {line}: {have} fields, the header has "
                                  f"{len(reader.fieldnames or ())} (a truncated or damaged file?)")
            field_name = ""
            try:
                field_name = "reference_type"
                relation = parse_relation(row["reference_type"])
                field_name = "target_id"
                tid = int(row["target_id"])
                field_name = "distractor_ids"
                distractors = decode_int_list(row["distractor_ids"])
                field_name = "anchor_ids"
                anchor_ids = decode_int_list(row["anchor_ids"])
                field_name = "anchors_types"
                anchor_labels = [str(x) for x in decode_list(row["anchors_types"])]
                if len(anchor_ids) != len(anchor_labels):
                    raise ValueError("anchor_ids and anchors_types differ in length")
                field_name = "anchor_status"
                anchor_status = [str(x) for x in decode_list(row["anchor_status"])]
            except (ValueError, TypeError) as e:
                raise RecordError(f"{path}: line {line}: field {field_name!r}: {e}") from None
            out.append(Description(
                scan_id=row["scan_id"], scene_id=row["scene_id"], target_id=tid,
                target_label=row["instance_type"], relation=relation, anchor_ids=anchor_ids,
                anchor_labels=anchor_labels, utterance=row["utterance"], distractor_ids=distractors,
                target_status=row["target_status"], anchor_status=anchor_status,
            ))
    except csv.Error as e:
        raise RecordError(f"{path}: line {reader.line_num}: not CSV ({e})") from None
    return out
