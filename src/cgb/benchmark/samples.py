"""Test samples: a description of a reference scan S_c paired with a rescan S_p.

For every scene with at least one rescan, S_c is the reference scan and S_p
one rescan drawn at random (seeded per scene). Candidates are the
descriptions of S_c whose target is within ``max_anchor_distance`` of its
anchor (minimum point-to-point distance; for between, of the first anchor,
which descriptions make the nearer one).

The composition is the paper's (``plan_composition``): ``total`` samples, a
fixed and even number per relation (a relation short of candidates hands its
remainder to the others), of which 0.6 * total rounded are "unique" (the
target is the only instance of its category in S_c) and the rest
"multiple" (250 -> 150 / 100). Closest and farthest targets always have
distractors (Sr3D needs two instances), so the unique samples come from the
other relations. Within each (relation, unique/multiple) cell the draw is
random: anchor and target are static or changed as they come. The plan,
with every shortfall, goes into the manifest; ``sample_mix`` counts a set.
"""

from __future__ import annotations

import csv
import io
import math
import random
from collections import Counter, defaultdict
from pathlib import Path

from cgb.benchmark.descriptions import Description
from cgb.benchmark.protocol import SamplingProtocol
from cgb.benchmark.record import RELATIONS, RecordError, Sample, not_utf8
from cgb.benchmark.relations import min_distance
from cgb.benchmark.sr3d_format import SR3D_COLUMNS, sr3d_row
from cgb.csvsafe import safe_row
from cgb.scenes.errors import atomic_write
from cgb.scenes.model import ChangeStatus, SceneHistory

CGB = SamplingProtocol()
"""cgb's own sampling (``cgb.benchmark.protocol``): every scene, one S_p per scene, the fine relations."""


def quotas(per_relation: dict[str, int] | int | None, total: int,
           groups: tuple[str, ...] = RELATIONS) -> dict[str, int]:
    """Requested samples per quota group (the fine relations, or the protocol's ``groups``):
    a dict as given, an int for each, or ``total`` balanced."""
    if isinstance(per_relation, dict):
        bad = set(per_relation) - set(groups)
        if bad:
            raise ValueError(f"per_relation: unknown relations {sorted(bad)} (expected {', '.join(groups)})")
        return {r: int(per_relation.get(r, 0)) for r in groups}
    if isinstance(per_relation, int):
        return {r: per_relation for r in groups}
    base, extra = divmod(int(total), len(groups))
    return {r: base + (1 if i < extra else 0) for i, r in enumerate(groups)}


def previous_scan_of(scene: SceneHistory, seed: int, key: str = "") -> str | None:
    """The rescan used as S_p (None without rescans): one per scene, or per sample when ``key``
    (a description's identity) is given; depends on (seed, scene, key) only."""
    if not scene.rescans:
        return None
    ids = sorted(s.id for s in scene.rescans)
    return random.Random(f"{seed}|previous|{scene.id}" + (f"|{key}" if key else "")).choice(ids)


def _changed(status: str) -> bool:
    return status != ChangeStatus.STATIC.value


def in_split(scene: SceneHistory, split: str) -> bool:
    """True when the scene's 3RScan.json ``type`` is ``split`` (``all``: always)."""
    return split == "all" or scene.split == split


def candidates(
    scenes: list[SceneHistory], descriptions: list[Description], *, max_anchor_distance: float = 1.5, seed: int = 0,
    status_source: str = "annotated", protocol: SamplingProtocol = CGB,
) -> list[Sample]:
    """Every admissible sample (all relations), in a deterministic order, ids unset.

    Target and anchor status (S_p -> S_c) come from ``status_source`` (``SceneHistory.status``).
    ``protocol`` chooses the scenes (split), S_p (per scene or per sample) and the targets
    (any, or annotated moves only).
    """
    by_scan: dict[str, list[Description]] = defaultdict(list)
    for d in descriptions:
        by_scan[d.scan_id].append(d)
    out: list[Sample] = []
    for scene in sorted(scenes, key=lambda s: s.id):
        if not scene.rescans or not in_split(scene, protocol.split):
            continue
        cur = scene.reference
        statuses: dict[str, dict] = {}
        for d in sorted(by_scan.get(cur.id, []), key=lambda d: d.key):
            prev = previous_scan_of(scene, seed, repr(d.key) if protocol.previous == "sample" else "")
            assert prev is not None
            if prev not in statuses:
                statuses[prev] = scene.status(prev, cur.id, status_source)
            status = statuses[prev]
            if protocol.targets == "moved" and status.get(d.target_id) != ChangeStatus.MOVED:
                continue
            target = cur.objects.get(d.target_id)
            anchors = [cur.objects.get(a) for a in d.anchor_ids]
            if target is None or any(a is None for a in anchors):
                raise ValueError(f"description {d.stimulus_id}: object ids not in scan {cur.id}")
            # The (first) anchor must be near the target; for between it is the nearer one.
            if min_distance(target.vertices, anchors[0].vertices) > max_anchor_distance:
                continue
            out.append(Sample(
                sample_id="", scene_id=scene.id, current_scan=cur.id, previous_scan=prev,
                utterance=d.utterance, target_id=d.target_id, target_label=d.target_label,
                anchor_ids=list(d.anchor_ids), anchor_labels=list(d.anchor_labels), relation=d.relation,
                gt_box=target.box, distractor_ids=list(d.distractor_ids),
                target_status=status[d.target_id].value,
                anchor_status=[status[a].value for a in d.anchor_ids], stimulus_id=d.stimulus_id,
            ))
    return out


#: Share of unique-target samples (the paper: 150 of 250).
UNIQUE_SHARE = 0.6
KINDS = ("unique", "multiple")


def unique_count(n: int) -> int:
    """Unique samples of ``n``: 0.6 n rounded half up (250 -> 150)."""
    return int(math.floor(UNIQUE_SHARE * n + 0.5))


def _water_fill(total: int, caps: dict[str, int]) -> dict[str, int]:
    """Split ``total`` over relations as evenly as ``caps`` allow (fixed order breaks ties)."""
    q = dict.fromkeys(caps, 0)
    order = list(caps)
    for _ in range(total):
        open_ = [r for r in order if q[r] < caps[r]]
        if not open_:
            break
        q[min(open_, key=lambda r: (q[r], order.index(r)))] += 1
    return q


def plan_composition(avail: dict[str, dict[str, int]], total: int,
                     per_relation: dict[str, int] | int | None = None,
                     groups: tuple[str, ...] = RELATIONS) -> dict:
    """How many unique and multiple samples to draw per relation.

    ``avail`` gives the candidates per relation and kind. Relations get a
    fixed, even number (``quotas``; the shortfall of a scarce relation goes
    to the others when no explicit ``per_relation`` is given), then 60% of
    all samples are unique and the rest multiple, spread so that every
    relation's unique share is as even as its candidates allow. Returns
    ``{"want": {relation: {"unique": n, "multiple": m}}, "requested": ...,
    "short": ...}`` (``short``: relations and kinds that ran short, with the
    number missing).
    """
    requested = quotas(per_relation, total, groups)
    caps = {r: avail[r]["unique"] + avail[r]["multiple"] for r in groups}
    if per_relation is None:
        q = _water_fill(total, caps)
    else:
        q = {r: min(requested[r], caps[r]) for r in groups}
    n = sum(q.values())
    lo = {r: max(0, q[r] - avail[r]["multiple"]) for r in groups}
    hi = {r: min(q[r], avail[r]["unique"]) for r in groups}
    want_u = unique_count(sum(requested.values()))
    u_target = min(max(unique_count(n), sum(lo.values())), sum(hi.values()))
    x = dict(lo)
    for _ in range(u_target - sum(lo.values())):
        room = [r for r in groups if x[r] < hi[r]]
        r = min(room, key=lambda r: (x[r] / q[r], groups.index(r)))
        x[r] += 1
    want = {r: {"unique": x[r], "multiple": q[r] - x[r]} for r in groups}
    short: dict[str, dict[str, int]] = {}
    for r in groups:
        if q[r] < requested[r]:
            short.setdefault(r, {})["samples"] = requested[r] - q[r]
    got_u = sum(x.values())
    if got_u < want_u:
        short.setdefault("all", {})["unique"] = want_u - got_u
    if n - got_u < sum(requested.values()) - want_u:
        short.setdefault("all", {})["multiple"] = sum(requested.values()) - want_u - (n - got_u)
    return {
        "requested": {"samples": sum(requested.values()), "unique": want_u,
                      "multiple": sum(requested.values()) - want_u, "per_relation": requested},
        "available": {r: dict(avail[r]) for r in groups},
        "want": want, "short": short,
    }


def select_samples(
    scenes: list[SceneHistory],
    descriptions: list[Description],
    *,
    per_relation: dict[str, int] | int | None = None,
    total: int = 250,
    max_anchor_distance: float = 1.5,
    seed: int = 0,
    status_source: str = "annotated",
    protocol: SamplingProtocol = CGB,
) -> tuple[list[Sample], dict]:
    """Test samples and their composition plan (``plan_composition``); deterministic.

    Within each (quota group, unique/multiple) cell the samples are a seeded
    random draw: target and anchor are static or changed as they come. The
    quota groups are the fine relations, or with ``protocol.quota == "type"`` the
    four relation types (then a type's samples mix its relations as they come).
    """
    pools: dict[tuple[str, str], list[Sample]] = defaultdict(list)
    for s in candidates(scenes, descriptions, max_anchor_distance=max_anchor_distance, seed=seed,
                        status_source=status_source, protocol=protocol):
        pools[(protocol.group(s.relation), "unique" if s.unique else "multiple")].append(s)
    groups = protocol.groups
    avail = {g: {k: len(pools[(g, k)]) for k in KINDS} for g in groups}
    plan = plan_composition(avail, total, per_relation, groups)
    rng = random.Random(f"{seed}|samples")
    out: list[Sample] = []
    for g in groups:
        for k in KINDS:
            for s in rng.sample(pools[(g, k)], plan["want"][g][k]):
                s.sample_id = f"{len(out):04d}-{s.relation}-{s.current_scan}-{s.target_id}"
                out.append(s)
    return out, plan


def make_samples(
    scenes: list[SceneHistory],
    descriptions: list[Description],
    *,
    per_relation: dict[str, int] | int | None = None,
    total: int = 250,
    max_anchor_distance: float = 1.5,
    seed: int = 0,
) -> list[Sample]:
    """Test samples (see the module docstring); same inputs and seed -> same samples."""
    return select_samples(scenes, descriptions, per_relation=per_relation, total=total,
                          max_anchor_distance=max_anchor_distance, seed=seed)[0]


def sample_mix(samples: list[Sample]) -> dict[str, dict]:
    """Counts by relation, unique/multiple (overall and per relation), target status, anchors."""
    per: dict[str, dict[str, int]] = {}
    for s in samples:
        cell = per.setdefault(s.relation, dict.fromkeys(KINDS, 0))
        cell["unique" if s.unique else "multiple"] += 1
    return {
        "relation": dict(Counter(s.relation for s in samples)),
        "relation_instance": {r: per[r] for r in RELATIONS if r in per},
        "instance": dict(Counter("unique" if s.unique else "multiple" for s in samples)),
        "target_status": dict(Counter(s.target_status for s in samples)),
        "target": dict(Counter("changed" if _changed(s.target_status) else "static" for s in samples)),
        "anchor": dict(Counter("changed" if any(_changed(a) for a in s.anchor_status) else "static"
                               for s in samples)),
    }


def write_samples(path: str | Path, samples: list[Sample]) -> None:
    """``samples.jsonl`` (one ``Sample.to_json()`` a line), written atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ids = [s.sample_id for s in samples]
    if len(set(ids)) != len(ids):
        raise ValueError(f"{path}: duplicate sample ids")
    atomic_write(path, "".join(s.to_json() + "\n" for s in samples))


#: ``samples.csv``: Sr3D's columns, then the sample's own.
SAMPLES_CSV_COLUMNS = (*SR3D_COLUMNS, "previous_scan", "scene_id", "sample_id")


def write_samples_csv(path: str | Path, samples: list[Sample]) -> None:
    """The samples as Sr3D-format rows plus ``previous_scan`` (``cgb build --queries`` reads them back)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SAMPLES_CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    for i, s in enumerate(samples):
        w.writerow(safe_row({
            **sr3d_row(i, scan_id=s.current_scan, stimulus=s.stimulus_id, instance_type=s.target_label,
                       target_id=s.target_id, distractor_ids=s.distractor_ids, utterance=s.utterance,
                       anchor_ids=s.anchor_ids, relation=s.relation, coarse_type=s.coarse_type,
                       anchors_types=s.anchor_labels),
            "previous_scan": s.previous_scan, "scene_id": s.scene_id, "sample_id": s.sample_id,
        }))
    atomic_write(path, buf.getvalue())


def read_samples(path: str | Path) -> list[Sample]:
    """Read ``samples.jsonl``; a bad line raises ``RecordError`` naming the file and line."""
    path = Path(path)
    out: list[Sample] = []
    seen: set[str] = set()
    with path.open("rb") as f:
        for n, raw in enumerate(f, start=1):
            try:
                line = raw.decode("utf-8")
            except UnicodeDecodeError:
                raise not_utf8(path) from None
            if not line.strip():
                continue
            s = Sample.from_json(line, where=f"{path}: line {n}")
            if s.sample_id in seen:
                raise RecordError(f"{path}: line {n}: duplicate sample_id {s.sample_id!r}")
            seen.add(s.sample_id)
            out.append(s)
    return out
