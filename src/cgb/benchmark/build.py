"""``cgb build``: a scene root in 3RScan layout -> a benchmark root.

Output (``out``)::

    descriptions.csv      every description of every scan (ReferIt3D columns + ours)
    samples.jsonl         the test samples (S_c = reference scan, S_p = a rescan)
    memory/<scan>/        frames of every S_p (the robot's memory) and of every
                          S_c's own scan sequence (the Wandering baseline)
    build.json            the settings that define the output, written first (``cgb.benchmark.resume``)
    digests.json          size and sha256 of every file above (``cgb.benchmark.digests``; ``cgb verify``)
    manifest.json         schema, seed, config, code version, counts, problems,
                          ``root`` (the scene root, relative to ``out``); written
                          last, so its presence marks a finished build

Resumable: descriptions and samples are recomputed deterministically and
replaced atomically; the memory writer skips frames already on disk. Into a
benchmark of other settings the build refuses unless ``overwrite``. Memory
is rendered per scan in a process pool (spawned workers each read and render
their own scan, so no GL context crosses a fork); descriptions are computed
per scene in forked workers that share the loaded scenes. Problems that do not stop a build
(scans that fail to read, scans without descriptions, unknown labels) are
listed in the manifest and returned.
"""

from __future__ import annotations

import dataclasses
import errno
import json
import os
import shutil
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from cgb.benchmark.descriptions import (
    DEFAULT_STYLE,
    class_sets,
    scan_descriptions,
    write_descriptions_csv,
)
from cgb.benchmark.digests import write_digests
from cgb.benchmark.protocol import SamplingProtocol
from cgb.benchmark.queries import import_queries, imported_composition
from cgb.benchmark.record import RELATIONS, SCHEMA_VERSION
from cgb.benchmark.resume import (
    BuildConflict,
    build_settings,
    check_out,
    remove_orphans,
    start_build,
)
from cgb.benchmark.samples import (
    in_split,
    quotas,
    sample_mix,
    select_samples,
    write_samples,
    write_samples_csv,
)
from cgb.benchmark.scene_loading import full_scan, load_scenes
from cgb.benchmark.trajectory import trajectory_for
from cgb.benchmark.utterances import STYLES
from cgb.geometry import Intrinsics
from cgb.memory.writer import folder_conflicts, write_memory
from cgb.render.threads import limit_render_threads, render_threads_per_worker
from cgb.scenes.categories import UNKNOWN, CategoryTable, default_table, recategorize
from cgb.scenes.errors import atomic_write
from cgb.scenes.model import STATUS_SOURCES, ChangeStatus, Scan, SceneHistory
from cgb.scenes.rscan.reader import read_scan
from cgb.scenes.synthetic.realism import root_realism
from cgb.version import __version__

MANIFEST = "manifest.json"
CATEGORIES_FILE = "categories.tsv"
"""Copy of a ``--categories`` table inside the benchmark root."""
MEMORY_MODES = ("rendered", "real")


@dataclass
class Manifest:
    """What a build produced (``manifest.json``)."""

    schema_version: int
    seed: int
    code_version: str
    category_version: str
    root: str
    config: dict[str, Any]
    counts: dict[str, Any]
    memory: dict[str, Any]
    problems: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0
    diagnostics: dict[str, Any] = field(default_factory=dict)
    """What the build measured but did not act on: per rescan, where the annotated change
    status and box geometry disagree (``status_disagreements``)."""
    digests: dict[str, Any] = field(default_factory=dict)
    """The record of ``digests.json`` (``cgb.benchmark.digests``): its sha256, files and bytes."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def write(self, path: str | Path) -> None:
        atomic_write(path, json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n")

    @classmethod
    def read(cls, path: str | Path) -> Manifest:
        path = Path(path)
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
            return cls(**d)
        except (OSError, json.JSONDecodeError, TypeError) as e:
            raise ValueError(f"{path}: not a valid benchmark manifest ({e})") from None


def parse_size(text: str) -> tuple[int, int]:
    """"648x484" -> (648, 484)."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"memory size must look like WIDTHxHEIGHT, got {text!r}") from None
    if w < 8 or h < 8:
        raise ValueError(f"memory size too small: {text!r}")
    return w, h


def parse_per_relation(text: str, groups: tuple[str, ...] = RELATIONS) -> dict[str, int] | int:
    """"12" -> 12 for each relation; "closest=10,between=5" -> {"closest": 10, "between": 5}.

    ``groups``: the names a quota may use (the fine relations, or the relation types of a
    protocol whose quota is per type)."""
    text = text.strip()
    if text.isdigit():
        return int(text)
    out: dict[str, int] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        name, sep, num = part.partition("=")
        if not sep or name.strip() not in groups or not num.strip().isdigit():
            raise ValueError(f"per-relation quota must be N or relation=N,...; bad part {part!r} "
                             f"(relations: {', '.join(groups)})")
        out[name.strip()] = int(num)
    return out


def _file_hash(path: str | Path | None) -> str | None:
    """Content hash of an input file (so a build notices a changed query list), None for no file."""
    if path is None:
        return None
    import hashlib

    try:
        return "sha256:" + hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]
    except OSError as e:
        raise ValueError(f"{path}: cannot read ({e.strerror or e})") from None


def _count_frames(d: Path) -> int:
    return sum(1 for _ in d.glob("frame-*.pose.txt")) if d.is_dir() else 0


def _render_scan(scan: Scan, out_dir: Path, intrinsics: Intrinsics, mode: str, seed: int, progress: bool,
                 overwrite: bool = False) -> int:
    poses = trajectory_for(scan, seed)
    conflicts = folder_conflicts(out_dir, scan, poses, intrinsics, mode)
    if conflicts and not overwrite:
        raise BuildConflict(f"{out_dir} holds other frames ({'; '.join(conflicts)}); pass --overwrite to "
                            "render them again")
    if conflicts:
        shutil.rmtree(out_dir)
    write_memory(scan, out_dir, poses, intrinsics, progress=progress, mode=mode)
    return _count_frames(out_dir)


def _memory_task(root: str, scan_id: str, scene_id: str, to_standard: list, out_dir: str,
                 intrinsics: dict, mode: str, seed: int, overwrite: bool) -> tuple[str, int, float]:
    """Pool task: read one scan from the root and write its memory frames."""
    t0 = time.perf_counter()
    scan = read_scan(root, scan_id, np.asarray(to_standard, dtype=np.float64), scene_id=scene_id)
    n = _render_scan(scan, Path(out_dir), Intrinsics.from_dict(intrinsics), mode, seed, False, overwrite)
    return scan_id, n, time.perf_counter() - t0


def _bar(total: int, desc: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="scan", disable=not enabled, leave=False)


_FORK_STATE: dict[str, Any] = {}


def _describe_scene(scene: SceneHistory, classes, max_distractors: int, seed: int, style: str):
    descs, empty, no_objects = [], [], []
    for scan in scene.scans:
        got = scan_descriptions(scene, scan, classes, max_distractors=max_distractors, seed=seed, style=style)
        descs += got
        if not got:
            empty.append(scan.id)
        if not scan.non_structure():
            no_objects.append(scan.id)
    return descs, empty, no_objects


def _describe_task(i: int):
    """Pool task (forked workers share the loaded scenes): descriptions of scene ``i``."""
    st = _FORK_STATE
    return _describe_scene(st["scenes"][i], st["classes"], st["max_distractors"], st["seed"], st["style"])


def _describe_all(scenes: list[SceneHistory], classes, max_distractors: int, seed: int, style: str,
                  workers: int, progress: bool):
    """Descriptions of every scan, scene order kept; per scene in forked workers when ``workers`` > 1."""
    import multiprocessing as mp

    results: list = [None] * len(scenes)
    with _bar(len(scenes), "descriptions", progress) as bar:
        if workers <= 1 or len(scenes) <= 1 or "fork" not in mp.get_all_start_methods():
            for i, scene in enumerate(scenes):
                results[i] = _describe_scene(scene, classes, max_distractors, seed, style)
                bar.update(1)
        else:
            _FORK_STATE.update(scenes=scenes, classes=classes, max_distractors=max_distractors, seed=seed,
                               style=style)
            try:
                with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("fork")) as pool:
                    futs = {pool.submit(_describe_task, i): i for i in range(len(scenes))}
                    for f in as_completed(futs):
                        results[futs[f]] = f.result()
                        bar.update(1)
            finally:
                _FORK_STATE.clear()
    descs, empty, no_objects = [], [], []
    for d, e, n in results:
        descs += d
        empty += e
        no_objects += n
    return descs, empty, no_objects


def _render_memory(root: Path, jobs: list[Scan], mem_dir: Path, intrinsics: Intrinsics, mode: str,
                   seed: int, workers: int, progress: bool,
                   overwrite: bool = False) -> tuple[dict[str, int], dict[str, str]]:
    """Memory of each job scan: frames written per scan id, and the error of each scan that failed.

    A failing scan (e.g. no room for a trajectory) is reported, not fatal;
    ``_fatal`` errors (frames of other settings in the way, a full or read-only
    output folder), ``KeyboardInterrupt`` and other non-``Exception`` errors
    still stop the build.
    """
    frames: dict[str, int] = {}
    failed: dict[str, str] = {}
    if workers <= 1 or len(jobs) <= 1:
        for scan in jobs:
            try:
                frames[scan.id] = _render_scan(full_scan(root, scan), mem_dir / scan.id, intrinsics, mode,
                                               seed, progress, overwrite)
            except Exception as e:  # noqa: BLE001 - one bad scan must not stop the build
                if _fatal(e):
                    raise
                failed[scan.id] = f"{type(e).__name__}: {e}"
        return frames, failed
    ctx = get_context("spawn")  # fresh interpreters: no inherited GL state
    pool_kw = {"initializer": limit_render_threads, "initargs": (render_threads_per_worker(workers),)}
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, **pool_kw) as pool, \
            _bar(len(jobs), "memory", progress) as bar:
        futs = {pool.submit(_memory_task, str(root), s.id, s.scene_id, s.to_standard.tolist(),
                            str(mem_dir / s.id), intrinsics.to_dict(), mode, seed, overwrite): s.id for s in jobs}
        for f in as_completed(futs):
            try:
                sid, n, _ = f.result()
                frames[sid] = n
            except Exception as e:  # noqa: BLE001
                if _fatal(e):
                    pool.shutdown(wait=False, cancel_futures=True)  # queued scans would fail the same way
                    raise
                failed[futs[f]] = f"{type(e).__name__}: {e}"
            bar.update(1)
    return dict(sorted(frames.items())), failed


def _first_problem(bad: list[str]) -> str:
    return f"; {len(bad)} scan(s) could not be read, first: {bad[0]}" if bad else ""


_OUTPUT_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM})


def _fatal(e: Exception) -> bool:
    """Errors that are no scan's fault and stop the build: frames of other settings in the way, a
    full, read-only or forbidden output folder (leaving scans out would only hide it)."""
    return isinstance(e, BuildConflict) or (isinstance(e, OSError) and e.errno in _OUTPUT_ERRNOS)


def _without(scenes: list[SceneHistory], excluded: set[str]) -> list[SceneHistory]:
    """Scenes minus the excluded scans (a scene whose reference is excluded goes entirely)."""
    out = []
    for sc in scenes:
        if sc.reference.id in excluded:
            continue
        keep = [r for r in sc.rescans if r.id not in excluded]
        out.append(sc if len(keep) == len(sc.rescans) else dataclasses.replace(sc, rescans=keep))
    return out


def _roles(samples) -> dict[str, list[str]]:
    roles: dict[str, set[str]] = {}
    for s in samples:
        roles.setdefault(s.previous_scan, set()).add("previous")
        roles.setdefault(s.current_scan, set()).add("current")
    return {k: sorted(v) for k, v in sorted(roles.items())}


def status_disagreements(scenes: list[SceneHistory]) -> dict[str, dict[str, Any]]:
    """Per rescan with annotations: objects annotated static that geometry calls moved, and the reverse.

    Two reconstructions of a static object never have the same box, so the first
    kind is expected on real data; the second means a small annotated move.
    """
    out: dict[str, dict[str, Any]] = {}
    for sc in scenes:
        for r in sc.rescans:
            pairs = sc.status_disagreements(sc.reference.id, r.id)
            if not pairs:
                continue
            out[r.id] = {
                "static_but_geometry_moved": sorted(o for o, a, g in pairs if a == ChangeStatus.STATIC),
                "moved_but_geometry_static": sorted(o for o, a, g in pairs if a == ChangeStatus.MOVED),
                "other": sorted(o for o, a, g in pairs if a not in (ChangeStatus.STATIC, ChangeStatus.MOVED)),
            }
    return dict(sorted(out.items()))


def build_benchmark(
    root: str | Path,
    out: str | Path,
    *,
    n_samples: int = 250,
    per_relation: dict[str, int] | int | None = None,
    workers: int = 1,
    seed: int = 0,
    memory: str = "rendered",
    min_scenes_per_class: int | None = None,
    max_distractors: int = 6,
    max_anchor_distance: float = 1.5,
    intrinsics: Intrinsics | None = None,
    progress: bool = True,
    scenes: list[SceneHistory] | None = None,
    overwrite: bool = False,
    categories: str | Path | None = None,
    templates: str = DEFAULT_STYLE,
    queries: str | Path | None = None,
    previous_scans: str | Path | None = None,
    change_status: str = "annotated",
    protocol: SamplingProtocol | None = None,
) -> Manifest:
    """Build (or resume) a benchmark root from a scene root; see the module docstring.

    ``min_scenes_per_class`` None means min(4, number of scenes). ``scenes``
    may pass the already loaded root (it must be the root's content); by
    default the root is read lean (``cgb.benchmark.scene_loading``).
    Into an existing benchmark of other settings the build refuses
    (``BuildConflict``) unless ``overwrite`` (``cgb.benchmark.resume``).
    ``categories`` is a label -> category table to use instead of the
    paper's (``CategoryTable.read``: tab-separated, ``Label`` and ``category``
    columns); it is copied to ``OUT/categories.tsv``. ``templates`` is the
    utterance style (``cgb.benchmark.utterances.STYLES``). ``queries`` (and
    ``previous_scans``) build the samples from a given query list instead of
    sampling (``cgb.benchmark.queries``); rows that do not fit the root are
    skipped and listed in ``problems.bad_queries``. ``change_status`` says what decides
    whether an object changed (``annotated``: the dataset's 3RScan.json lists, as the
    authors' sampler; ``geometric``: box geometry); target classes, descriptions'
    status and samples follow it, and ``diagnostics.status_disagreements`` counts,
    per rescan, the objects where the two disagree. ``protocol`` says how samples
    are drawn (``cgb.benchmark.protocol``: cgb's default, or the paper's reading:
    validation scenes, S_p per sample, a quota per relation type).
    """
    protocol = protocol or SamplingProtocol()
    t0 = time.perf_counter()
    root, out = Path(root), Path(out)
    if memory not in MEMORY_MODES:
        raise ValueError(f"memory must be one of {MEMORY_MODES}, not {memory!r}")
    if change_status not in STATUS_SOURCES:
        raise ValueError(f"change_status must be one of {STATUS_SOURCES}, not {change_status!r}")
    if templates not in STYLES:
        raise ValueError(f"templates must be one of {STYLES}, not {templates!r}")
    intrinsics = intrinsics or Intrinsics.scannet()
    table = CategoryTable.read(categories) if categories is not None else default_table()
    requested = {"n_samples": n_samples, "per_relation": per_relation, "min_scenes_per_class": min_scenes_per_class,
                 "max_distractors": max_distractors, "max_anchor_distance": max_anchor_distance,
                 "templates": templates, "queries": _file_hash(queries),
                 "previous_scans": _file_hash(previous_scans), "change_status": change_status,
                 "protocol": protocol.to_dict()}
    settings = build_settings(schema_version=SCHEMA_VERSION, seed=seed, category_version=table.version,
                              root=os.path.relpath(root.resolve(), out.resolve()), config=requested,
                              mode=memory, intrinsics=intrinsics)
    diffs = check_out(out, settings, overwrite=overwrite)  # before the (long) read of the root
    bad: list[str] = []
    if scenes is None:
        scenes, bad = load_scenes(root, workers=workers, progress=progress)
    if not scenes:
        raise ValueError(f"{root}: no readable scenes")
    if queries is None and not any(in_split(sc, protocol.split) for sc in scenes):
        have = Counter(sc.split or "(none)" for sc in scenes)
        raise ValueError(f"{root}: no scene of split {protocol.split!r} (3RScan.json 'type'; the root has "
                         + ", ".join(f"{k} {v}" for k, v in sorted(have.items())) + "); choose another --split")
    if memory == "real" and not any(s.sequence_dir is not None for sc in scenes for s in sc.scans):
        raise ValueError(f"{root}: memory 'real' needs scans with a sequence/ folder and none has one "
                         "(synthetic roots have none); use memory 'rendered'")
    if queries is None and sum(quotas(per_relation, n_samples, protocol.groups).values()) > 0 and \
            not any(sc.rescans for sc in scenes):
        raise ValueError(f"{root}: no scene has a readable rescan, and every test sample needs one "
                         f"(a reference scan and a rescan of it){_first_problem(bad)}")
    min_scenes = min(4, len(scenes)) if min_scenes_per_class is None else int(min_scenes_per_class)
    if categories is not None:
        recategorize(scenes, table)
    # A query list is read (and every row checked) before anything is written.
    imported, bad_queries = (import_queries(scenes, queries, previous_scans, seed=seed, status_source=change_status)
                             if queries is not None else ([], []))
    start_build(out, settings, diffs)
    if categories is not None:
        atomic_write(out / CATEGORIES_FILE, Path(categories).read_bytes())

    classes = class_sets(scenes, min_scenes, change_status)
    descs, empty, no_objects = _describe_all(scenes, classes, max_distractors, seed, templates, workers,
                                             progress)
    write_descriptions_csv(out / "descriptions.csv", descs)
    by_id = {s.id: s for sc in scenes for s in sc.scans}
    # Sample, render the memory the samples need, and re-sample without scans
    # whose memory cannot be made until every sample has its memory.
    frames: dict[str, int] = {}
    failed: dict[str, str] = {}
    while True:
        if queries is not None:
            samples = [s for s in imported if not {s.current_scan, s.previous_scan} & set(failed)]
            plan = imported_composition(samples)
        else:
            samples, plan = select_samples(_without(scenes, set(failed)), descs, per_relation=per_relation,
                                           total=n_samples, max_anchor_distance=max_anchor_distance, seed=seed,
                                           status_source=change_status, protocol=protocol)
        roles = _roles(samples)
        jobs = [by_id[k] for k in roles if k not in frames]
        if memory == "real":
            for scan in [j for j in jobs if j.sequence_dir is None]:
                failed[scan.id] = "memory 'real' needs the scan's sequence/ folder"
            jobs = [j for j in jobs if j.id not in failed]
        if not jobs and not set(roles) & set(failed):
            break
        got, bad_now = _render_memory(root, jobs, out / "memory", intrinsics, memory, seed, workers, progress,
                                      overwrite)
        frames.update(got)
        failed.update(bad_now)
        if not bad_now and not set(roles) & set(failed):
            break
    frames = {k: frames[k] for k in roles}
    write_samples(out / "samples.jsonl", samples)
    write_samples_csv(out / "samples.csv", samples)
    remove_orphans(out / "memory", set(roles))  # a finished build holds exactly the memory it lists

    unknown = Counter(o.label for sc in scenes for s in sc.scans for o in s.objects.values()
                      if o.category == UNKNOWN)
    manifest = Manifest(
        schema_version=SCHEMA_VERSION, seed=seed, code_version=__version__,
        category_version=table.version, root=os.path.relpath(root.resolve(), out.resolve()),
        config={"n_samples": n_samples, "per_relation": per_relation, "workers": workers,
                "memory": memory, "min_scenes_per_class": min_scenes, "max_distractors": max_distractors,
                "max_anchor_distance": max_anchor_distance, "templates": templates,
                "queries": str(queries) if queries is not None else None,
                "previous_scans": str(previous_scans) if previous_scans is not None else None,
                "change_status": change_status, "realism": root_realism(root),
                "protocol": protocol.describe() if queries is None else "queries", "sampling": protocol.to_dict()},
        counts={
            "scenes": len(scenes), "scans": len(by_id), "descriptions": len(descs),
            "descriptions_by_relation": {r: sum(d.relation == r for d in descs) for r in RELATIONS},
            "target_classes": len(classes.targets), "anchor_classes": len(classes.anchors),
            "samples": len(samples), "sample_mix": sample_mix(samples), "composition": plan,
            "memory_scans": len(frames), "memory_frames": sum(frames.values()),
        },
        memory={"mode": memory, "width": intrinsics.width, "height": intrinsics.height,
                "intrinsics": intrinsics.to_dict(), "dir": "memory", "frames": frames, "roles": roles},
        problems={"bad_scans": bad, "memory_failed": dict(sorted(failed.items())),
                  "scans_without_descriptions": empty,
                  "scans_without_objects": no_objects, "unknown_labels": dict(sorted(unknown.items())),
                  "bad_queries": bad_queries},
        diagnostics={"status_disagreements": status_disagreements(scenes)},
    )
    # Digests of every file written above, then the manifest that records their digest: a finished
    # build is one whose every byte `cgb verify` can check.
    manifest.digests = write_digests(out, workers=max(2, workers))
    manifest.seconds = round(time.perf_counter() - t0, 3)
    manifest.write(out / MANIFEST)
    return manifest
