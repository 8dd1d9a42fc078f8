"""Test samples: a description of a reference scan S_c paired with a rescan S_p.

For every scene with at least one rescan, S_c is the reference scan and S_p
one rescan drawn at random (seeded per scene). Candidates are the
descriptions of S_c whose target is within ``max_anchor_distance`` of its
anchor (minimum point-to-point distance; for between, of the first anchor,
which descriptions make the nearer one). Each relation gets a quota
(balanced to ``total`` by default; a relation short of candidates hands its
remainder to the others). Within a relation, picks rotate over strata of
(target changed?, unique?, anchor changed?) so that static and changed,
unique and multiple targets all appear; the mix is reported by ``sample_mix``.
"""

from __future__ import annotations

import random
from collections import Counter, defaultdict
from pathlib import Path

from cgb.benchmark.descriptions import Description
from cgb.benchmark.record import RELATIONS, RecordError, Sample
from cgb.benchmark.relations import min_distance
from cgb.scenes.errors import atomic_write
from cgb.scenes.model import ChangeStatus, SceneHistory


def quotas(per_relation: dict[str, int] | int | None, total: int) -> dict[str, int]:
    """Requested samples per relation: a dict as given, an int for each, or ``total`` balanced."""
    if isinstance(per_relation, dict):
        bad = set(per_relation) - set(RELATIONS)
        if bad:
            raise ValueError(f"per_relation: unknown relations {sorted(bad)}")
        return {r: int(per_relation.get(r, 0)) for r in RELATIONS}
    if isinstance(per_relation, int):
        return {r: per_relation for r in RELATIONS}
    base, extra = divmod(int(total), len(RELATIONS))
    return {r: base + (1 if i < extra else 0) for i, r in enumerate(RELATIONS)}


def previous_scan_of(scene: SceneHistory, seed: int) -> str | None:
    """The rescan used as S_p for a scene (None without rescans); depends on (seed, scene) only."""
    if not scene.rescans:
        return None
    ids = sorted(s.id for s in scene.rescans)
    return random.Random(f"{seed}|previous|{scene.id}").choice(ids)


def _changed(status: str) -> bool:
    return status != ChangeStatus.STATIC.value


def candidates(
    scenes: list[SceneHistory], descriptions: list[Description], *, max_anchor_distance: float = 1.5, seed: int = 0
) -> list[Sample]:
    """Every admissible sample (all relations), in a deterministic order, ids unset."""
    by_scan: dict[str, list[Description]] = defaultdict(list)
    for d in descriptions:
        by_scan[d.scan_id].append(d)
    out: list[Sample] = []
    for scene in sorted(scenes, key=lambda s: s.id):
        prev = previous_scan_of(scene, seed)
        if prev is None:
            continue
        cur = scene.reference
        status = scene.status(prev, cur.id)
        for d in sorted(by_scan.get(cur.id, []), key=lambda d: d.key):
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


def _stratum(s: Sample) -> tuple[bool, bool, bool]:
    return (_changed(s.target_status), s.unique, any(_changed(a) for a in s.anchor_status))


def _pick(pool: list[Sample], n: int, rng: random.Random) -> list[Sample]:
    """``n`` samples rotating over strata (shuffled within each)."""
    strata: dict[tuple, list[Sample]] = defaultdict(list)
    for s in pool:
        strata[_stratum(s)].append(s)
    order = sorted(strata)
    for k in order:
        rng.shuffle(strata[k])
    rng.shuffle(order)
    out: list[Sample] = []
    while len(out) < n and any(strata[k] for k in order):
        for k in order:
            if strata[k] and len(out) < n:
                out.append(strata[k].pop())
    return out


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
    want = quotas(per_relation, total)
    pools: dict[str, list[Sample]] = defaultdict(list)
    for s in candidates(scenes, descriptions, max_anchor_distance=max_anchor_distance, seed=seed):
        pools[s.relation].append(s)
    rng = random.Random(f"{seed}|samples")
    chosen = {r: _pick(pools[r], want[r], rng) for r in RELATIONS}
    if per_relation is None:
        # Balanced default: hand the shortfall of scarce relations to the others.
        short = total - sum(len(v) for v in chosen.values())
        while short > 0:
            spare = [r for r in RELATIONS if len(pools[r]) > len(chosen[r])]
            if not spare:
                break
            for r in spare:
                if short == 0:
                    break
                taken = {id(s) for s in chosen[r]}
                rest = [s for s in pools[r] if id(s) not in taken]
                chosen[r] += _pick(rest, 1, rng)
                short -= 1
    out: list[Sample] = []
    for r in RELATIONS:
        for s in chosen[r]:
            s.sample_id = f"{len(out):04d}-{r}-{s.current_scan}-{s.target_id}"
            out.append(s)
    return out


def sample_mix(samples: list[Sample]) -> dict[str, dict[str, int]]:
    """Counts by relation, unique/multiple, target status, changed/static anchors."""
    return {
        "relation": dict(Counter(s.relation for s in samples)),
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


def read_samples(path: str | Path) -> list[Sample]:
    """Read ``samples.jsonl``; a bad line raises ``RecordError`` naming the file and line."""
    path = Path(path)
    out: list[Sample] = []
    seen: set[str] = set()
    with path.open("r", encoding="utf-8") as f:
        for n, line in enumerate(f, start=1):
            if not line.strip():
                continue
            s = Sample.from_json(line, where=f"{path}: line {n}")
            if s.sample_id in seen:
                raise RecordError(f"{path}: line {n}: duplicate sample_id {s.sample_id!r}")
            seen.add(s.sample_id)
            out.append(s)
    return out
