"""Test samples from a given query list (``cgb build --queries FILE [--previous-scans FILE]``).

Two kinds of files are read, both CSV with a header line:

- Sr3D-format rows (``sr3d.csv``, a ``descriptions.csv`` or ``samples.csv`` of
  a ``cgb`` build): ``scan_id``, ``target_id``, ``utterance`` and, when
  present, ``instance_type``, ``anchor_ids``, ``anchors_types``,
  ``reference_type``, ``coarse_reference_type``, ``distractor_ids`` and our
  ``previous_scan``;
- the ChangingGrounding authors' paired files: a "today" CSV (``scan_id,
  target_id, utterance, instance_type, anchors_types, coarse_reference_type,
  distractor_ids, tokens, pred_target_class, attributes, conditions``) given
  as ``--queries`` and a "yesterday" CSV of the same shape given as
  ``--previous-scans``, paired by row: row k of yesterday names S_p of row k
  of today (same scene, same target id).

S_c is the row's ``scan_id``. S_p is, in this order: the paired row's
``scan_id``, the row's ``previous_scan``, else the scene's rescan that
sampling would choose (``samples.previous_scan_of``) when S_c is a reference
scan, or the reference scan when S_c is a rescan.

Every row is checked against the root: both scans present and of one scene,
the target present in S_c (not structure) and of the category the row names,
every anchor present (by id, or as the only instance of its named category in
S_c), the relation known (``reference_type``, or the coarse type with the
relation's words in the utterance), and the distractors, when given, those of
S_c. A row that fails is skipped and reported as ``FILE: line N: reason``;
no row is changed to make it fit, and a file with no row that fits is an
error. The utterance is used as written; a cell that ``cgb``'s CSV writers
quoted for spreadsheets (a leading ``'`` before ``=``, ``+``, ``-``, ``@``:
``cgb.csvsafe``) is read back without that quote. List cells are read by
``sr3d_format.decode_list`` (flat, bounded).
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

from cgb.benchmark.descriptions import parse_relation
from cgb.benchmark.record import COARSE_TYPE, RELATIONS, Sample
from cgb.benchmark.samples import previous_scan_of
from cgb.benchmark.sr3d_format import decode_int_list, decode_list, stimulus_id
from cgb.benchmark.utterances import ALL_WORDS
from cgb.csvsafe import unquote_formula
from cgb.scenes.categories import lookup, normalize_label
from cgb.scenes.model import Scan, SceneHistory

REQUIRED = ("scan_id", "target_id", "utterance")


class RowError(ValueError):
    """One query row does not fit the root (the message says why)."""


def read_rows(path: str | Path) -> list[tuple[int, dict[str, str]]]:
    """(line number, row) of a query CSV; ``ValueError`` naming the file when it is not one."""
    path = Path(path)
    try:
        with path.open("r", encoding="utf-8-sig", newline="") as f:
            reader = csv.DictReader(f)
            missing = [c for c in REQUIRED if c not in (reader.fieldnames or ())]
            if missing:
                raise ValueError(f"{path}: not a query file: missing column(s) {missing} "
                                 f"(need {', '.join(REQUIRED)})")
            return [(n, {k: unquote_formula((v or "").strip()) for k, v in row.items() if k is not None})
                    for n, row in enumerate(reader, start=2)]
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise ValueError(f"{path}: cannot read query file ({e})") from None


def _relation(row: dict[str, str]) -> str:
    if row.get("reference_type"):
        try:
            return parse_relation(row["reference_type"])
        except ValueError as e:
            raise RowError(f"field 'reference_type': {e}") from None
    coarse = row.get("coarse_reference_type", "")
    fine = [r for r in RELATIONS if COARSE_TYPE[r] == coarse]
    if not fine:
        raise RowError(f"no reference_type, and coarse_reference_type {coarse!r} is not one of "
                       f"{sorted(set(COARSE_TYPE.values()))}")
    if len(fine) == 1:
        return fine[0]
    text = " " + " ".join(re.sub(r"[^a-z0-9]+", " ", row["utterance"].lower()).split()) + " "
    if coarse == "support" and re.search(r" with .* on (top|its top|their top)\b", text):
        return "supporting"
    hits = [r for r in fine if any(f" {w} " in text for w in ALL_WORDS[r])]
    if len(hits) != 1:
        raise RowError(f"{coarse} relation not named by the utterance ({' or '.join(fine)}?)")
    return hits[0]


def _anchors(row: dict[str, str], scan: Scan, relation: str) -> list[int]:
    objs = scan.non_structure()
    types = [normalize_label(str(t)) for t in _field(decode_list, row, "anchors_types")] \
        if row.get("anchors_types") else []
    if row.get("anchor_ids"):
        ids = _field(decode_int_list, row, "anchor_ids")
        for i, a in enumerate(ids):
            if a not in objs:
                raise RowError(f"anchor {a} not in scan {scan.id}")
            if i < len(types) and not _same(types[i], objs[a].category):
                raise RowError(f"anchor {a} is a {objs[a].category}, the row says {types[i]}")
    elif types:
        ids = []
        for t in types:
            found = [o.id for o in objs.values() if _same(t, o.category)]
            if len(found) != 1:
                raise RowError(f"anchor class {t!r} has {len(found)} instances in scan {scan.id} (need 1)")
            ids += found
    else:
        raise RowError("no anchor_ids and no anchors_types")
    need = 2 if relation == "between" else 1
    if len(ids) != need:
        raise RowError(f"{relation} needs {need} anchor(s), the row has {len(ids)}")
    return ids


def _field(decode, row: dict[str, str], name: str):
    """``decode(row[name])``, a ``RowError`` naming the field when it fails."""
    try:
        return decode(row[name])
    except ValueError as e:
        raise RowError(f"field {name!r}: {e}") from None


def _same(name: str, category: str) -> bool:
    return name == category or lookup(name) == category


def _previous(scene: SceneHistory, current: Scan, given: str, seed: int) -> str:
    if given:
        if given not in {s.id for s in scene.scans}:
            raise RowError(f"previous scan {given} is not a scan of scene {scene.id}")
        if given == current.id:
            raise RowError(f"previous scan {given} is the current scan")
        return given
    if current.id == scene.id:
        prev = previous_scan_of(scene, seed)
        if prev is None:
            raise RowError(f"scene {scene.id} has no rescan to remember")
        return prev
    return scene.id


def sample_of_row(row: dict[str, str], scans: dict[str, tuple[SceneHistory, Scan]], previous: str,
                  seed: int, status_source: str = "annotated") -> Sample:
    """The sample of one query row; ``RowError`` when it does not fit the root."""
    sid = row["scan_id"]
    if sid not in scans:
        raise RowError(f"scan {sid!r} not in the root")
    scene, cur = scans[sid]
    try:
        tid = int(row["target_id"])
    except ValueError:
        raise RowError(f"field 'target_id': not an integer: {row['target_id']!r}") from None
    target = cur.non_structure().get(tid)
    if target is None:
        raise RowError(f"target {tid} not in scan {sid}")
    if row.get("instance_type") and not _same(normalize_label(row["instance_type"]), target.category):
        raise RowError(f"target {tid} is a {target.category}, the row says {row['instance_type']}")
    relation = _relation(row)
    anchors = _anchors(row, cur, relation)
    given_d = _field(decode_int_list, row, "distractor_ids") if row.get("distractor_ids") else None
    if tid in anchors:
        raise RowError(f"target {tid} is also an anchor")
    objs = cur.non_structure()
    distractors = sorted(i for i, o in objs.items() if o.category == target.category and i != tid)
    if given_d is not None and sorted(given_d) != distractors:
        raise RowError(f"distractors {sorted(given_d)} differ from the scan's {target.category}s "
                       f"other than the target: {distractors}")
    prev = _previous(scene, cur, previous, seed)
    status = scene.status(prev, cur.id, status_source)
    return Sample(
        sample_id="", scene_id=scene.id, current_scan=cur.id, previous_scan=prev, utterance=row["utterance"],
        target_id=tid, target_label=target.category, anchor_ids=anchors,
        anchor_labels=[objs[a].category for a in anchors], relation=relation, gt_box=target.box,
        distractor_ids=distractors, target_status=status[tid].value,
        anchor_status=[status[a].value for a in anchors],
        stimulus_id=stimulus_id(cur.id, target.category, tid, distractors),
    )


def import_queries(scenes: list[SceneHistory], queries: str | Path, previous_scans: str | Path | None = None,
                   *, seed: int = 0, status_source: str = "annotated") -> tuple[list[Sample], list[str]]:
    """Samples of every valid row, in file order, and one ``FILE: line N: reason`` per skipped row."""
    rows = read_rows(queries)
    if not rows:
        raise ValueError(f"{queries}: no query rows (only a header line); nothing to build samples from")
    prev_rows = read_rows(previous_scans) if previous_scans is not None else None
    if prev_rows is not None and len(prev_rows) != len(rows):
        raise ValueError(f"{previous_scans}: {len(prev_rows)} rows, but {queries} has {len(rows)} "
                         "(the files pair by row)")
    scans = {s.id: (sc, s) for sc in scenes for s in sc.scans}
    out: list[Sample] = []
    problems: list[str] = []
    for k, (line, row) in enumerate(rows):
        try:
            previous = row.get("previous_scan", "")
            if prev_rows is not None:
                pline, prow = prev_rows[k]
                previous = prow["scan_id"]
                if prow["target_id"] != row["target_id"]:
                    raise RowError(f"paired row {previous_scans}: line {pline} has target {prow['target_id']!r}, "
                                   f"not {row['target_id']!r}")
            s = sample_of_row(row, scans, previous, seed, status_source)
        except RowError as e:
            problems.append(f"{queries}: line {line}: {e}")
            continue
        s.sample_id = f"{len(out):04d}-{s.relation}-{s.current_scan}-{s.target_id}"
        out.append(s)
    if not out:  # a benchmark of no samples is no benchmark: refuse before anything is written
        raise ValueError(f"{queries}: none of its {len(rows)} query rows fits the root (first: "
                         f"{problems[0].split(': ', 1)[1] if problems else '?'})")
    return out, problems


def imported_composition(samples: list[Sample]) -> dict:
    """The composition record of imported samples (the shape of ``samples.plan_composition``'s)."""
    want = {r: {"unique": 0, "multiple": 0} for r in RELATIONS}
    for s in samples:
        want[s.relation]["unique" if s.unique else "multiple"] += 1
    return {"requested": None, "source": "queries", "want": want, "short": {}}
