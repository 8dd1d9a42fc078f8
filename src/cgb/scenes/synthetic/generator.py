"""Synthetic changing rooms: entry points of the generator.

``generate_scene(seed)`` furnishes one room (``cgb.scenes.synthetic.rooms``), derives
1-3 rescans with realistic changes (``cgb.scenes.synthetic.changes``) and returns a
``SceneHistory`` in the standardized frame T_s: z up, metres, walls on the x/y
axes, origin at the room's x/y centre, floor at z = 0. Each scan also gets a
random rigid ``to_standard`` (native -> T_s: a yaw within +-40 degrees and an
offset of a few metres), standing for the scanner's own frame, so that a root
written by ``cgb.scenes.rscan_write.write_root`` exercises the reader's
standardization and rescan transforms like real 3RScan data.

Object ids: the room structure is 1 (floor), 2-5 (walls), 6 (ceiling);
furniture and objects follow from 7 and keep their id in every scan; objects
a rescan adds get new ids. Same seed, same scenes, same bytes on disk.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path

import numpy as np

from cgb.geometry import OrientedBox
from cgb.scenes.categories import category_of
from cgb.scenes.model import ChangeStatus, Mesh, ObjectInstance, Scan, SceneHistory
from cgb.scenes.rscan.standardize import standardizing_transform
from cgb.scenes.rscan.writer import write_root
from cgb.scenes.synthetic.changes import Changes, make_rescan, nudge_statics
from cgb.scenes.synthetic.layout import Layout, Placed
from cgb.scenes.synthetic.realism import ScanModel, scan_model
from cgb.scenes.synthetic.reconstruct import misaligned, reconstruct, registration_error
from cgb.scenes.synthetic.rooms import KINDS, furnish
from cgb.scenes.synthetic.shapes import MeshBuilder, shade

#: Bumped whenever the generator's output changes for a given seed.
GENERATOR_VERSION = "cgb-synth-4"
FLOOR_ID, CEILING_ID = 1, 6
WALL_IDS = (2, 3, 4, 5)
FIRST_OBJECT_ID = 7
MAX_YAW = math.radians(40.0)
"""Largest rotation of a scan's native frame about z (the reader folds walls within 45 degrees)."""
MARKER = ".complete"

_FLOORS = {
    "bedroom": (165, 120, 80), "living room": (150, 105, 70), "office": (120, 120, 125),
    "kitchen": (215, 210, 200), "dining room": (175, 130, 90),
}
_WALLS = [(235, 232, 222), (225, 230, 235), (240, 236, 228), (220, 228, 215), (238, 225, 215)]


def _structure(layout: Layout, rng: np.random.Generator, detail: int) -> list[tuple[int, str, MeshBuilder]]:
    """Floor, four walls and ceiling as inward-facing subdivided planes (a closed box)."""
    room, d = layout.room, max(1, detail)
    w, dp, h = room.width, room.depth, room.height
    hx, hy = w / 2, dp / 2

    def cells(length: float, size: float) -> int:
        return max(1, int(math.ceil(length / (size / d))))

    floor_col = np.asarray(_FLOORS[room.kind], float) * rng.uniform(0.9, 1.1)
    wall_col = np.asarray(_WALLS[int(rng.integers(len(_WALLS)))], float)
    parts = []
    b = MeshBuilder()
    # Wooden planks (~1 m x 14 cm, staggered) or square tiles (~28 cm) by room kind.
    pattern = dict(block=(4 * d, 4 * d)) if room.kind == "kitchen" else dict(block=(14 * d, 2 * d), stagger=True)
    b.grid((-hx, -hy, 0), (w, 0, 0), (0, dp, 0), cells(w, 0.07), cells(dp, 0.07), floor_col, jitter=0.1, rng=rng,
           **pattern)
    parts.append((FLOOR_ID, "floor", b))
    walls = (  # origin, u, v: u x v points into the room
        ((-hx, -hy, 0), (0, dp, 0)), ((hx, hy, 0), (0, -dp, 0)),
        ((hx, -hy, 0), (-w, 0, 0)), ((-hx, hy, 0), (w, 0, 0)),
    )
    for oid, (origin, u) in zip(WALL_IDS, walls, strict=True):
        b = MeshBuilder()
        length = float(np.linalg.norm(u))
        b.grid(origin, u, (0, 0, h), cells(length, 0.15), cells(h, 0.15), wall_col, jitter=0.02, rng=rng)
        parts.append((oid, "wall", b))
    b = MeshBuilder()
    b.grid((-hx, -hy, h), (0, dp, 0), (w, 0, 0), cells(dp, 0.5), cells(w, 0.5), (245, 245, 243), jitter=0.01, rng=rng)
    parts.append((CEILING_ID, "ceiling", b))
    return parts


def _object_arrays(p: Placed) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World vertices (V, 3), faces (F, 3) and shaded colours (V, 3) of a placed object."""
    m = p.matrix()
    v = p.shape.vertices @ m[:3, :3].T + m[:3, 3]
    n = p.shape.normals @ m[:3, :3].T
    return v, p.shape.faces, shade(p.shape.colors, n)


def build_scan(layout: Layout, scan_id: str, scene_id: str, structure: list, to_standard: np.ndarray) -> Scan:
    """A ``Scan`` (mesh and objects in T_s) of a layout plus the scene's room structure."""
    verts, faces, cols, ids = [], [], [], []
    objects: dict[int, ObjectInstance] = {}
    count = 0

    def append(oid: int, v: np.ndarray, f: np.ndarray, c: np.ndarray) -> np.ndarray:
        nonlocal count
        verts.append(v.astype(np.float32))
        faces.append(f.astype(np.int64) + count)
        cols.append(c)
        ids.append(np.full(len(v), oid, np.int32))
        count += len(v)
        return verts[-1]

    for oid, label, arrays in structure:
        v = append(oid, *arrays)
        attrs = {"room_kind": [layout.room.kind]} if label == "floor" else {}
        objects[oid] = ObjectInstance(oid, label, label, v, attributes=attrs)
    for oid in sorted(layout.objects):
        p = layout.objects[oid]
        v = append(oid, *_object_arrays(p))
        attrs: dict = {}
        if p.mount == "on" and p.support is not None:
            attrs["support"] = [str(p.support)]
        elif p.mount in ("wall", "ceiling"):
            attrs["mounted"] = [p.mount]
        sx, sy, sz = p.shape.size
        obb = OrientedBox((p.x, p.y, p.z + sz / 2), (sx, sy, sz), math.remainder(p.yaw, 2 * math.pi))
        objects[oid] = ObjectInstance(oid, p.category, category_of(p.category), v, obb=obb, front_yaw=obb.yaw,
                                      attributes=attrs)
    mesh = Mesh(np.concatenate(verts), np.concatenate(faces).astype(np.int32), np.concatenate(cols),
                np.concatenate(ids), source=f"synthetic:{scan_id}")
    return Scan(scan_id, scene_id, mesh, objects, np.asarray(to_standard, np.float64))


def native_transform(rng: np.random.Generator) -> np.ndarray:
    """A random rigid native -> T_s map: yaw in [-40, 40] degrees, x/y offsets of up to 3 m, z up to 1.5 m."""
    a = float(rng.uniform(-MAX_YAW, MAX_YAW))
    m = np.eye(4)
    m[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    m[:3, 3] = [rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-1.5, 1.5)]
    return m


def _status(ch: Changes, reference: Layout, rescan: Layout) -> dict[int, ChangeStatus]:
    out = {oid: ChangeStatus.STATIC for oid in reference.objects if oid in rescan.objects}
    out.update({i: ChangeStatus.MOVED for i in ch.moved})
    out.update({i: ChangeStatus.REMOVED for i in ch.removed})
    out.update({i: ChangeStatus.ADDED for i in ch.added})
    return dict(sorted(out.items()))


def generate_scene(seed: int, kind: str | None = None, *, detail: int = 1, n_rescans: int | None = None,
                   name: str | None = None, realism: str | ScanModel = "scan") -> SceneHistory:
    """One synthetic scene: a furnished room of ``kind`` (random when None) and its rescans.

    ``detail`` (>= 1) multiplies the facets of round parts and the
    subdivision of floor and walls (~20k triangles per room at 1). Scan ids
    are ``<name>-ref`` and ``<name>-r1`` ... (``name`` defaults to
    ``synth-<seed>``); ``annotated`` records the changes the generator made
    and ``motions`` the moved objects' transforms. ``realism`` (a level of
    ``cgb.scenes.synthetic.realism`` or a ``ScanModel``) makes every scan its
    own reconstruction; ``clean`` gives exact copies of unchanged objects. The
    room, its changes and the scans' native frames do not depend on it.
    """
    model = scan_model(realism)
    if int(seed) < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    if not isinstance(detail, int) or detail < 1:
        raise ValueError(f"detail must be an integer >= 1, got {detail!r}")
    if kind is not None and kind not in KINDS:
        raise ValueError(f"unknown room kind {kind!r}; expected one of {list(KINDS)}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0]))
    kind = kind or KINDS[int(rng.integers(len(KINDS)))]
    n = int(rng.integers(1, 4)) if n_rescans is None else int(n_rescans)
    if not 0 <= n <= 9:
        raise ValueError(f"n_rescans must be in 0..9, got {n_rescans!r}")
    name = name or f"synth-{seed:03d}"
    for attempt in range(1, 9):  # a cramped room may fail to change: furnish it anew
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), attempt]))
        reference, next_id = furnish(kind, rng, FIRST_OBJECT_ID, detail)
        try:
            rescans = []
            for _ in range(n):
                lay, ch, next_id = make_rescan(reference, rng, next_id, detail)
                rescans.append((lay, ch))
        except RuntimeError:
            continue
        break
    else:
        raise RuntimeError(f"synthetic scene {name}: could not make {n} rescans of a {kind}")
    structure = []
    for oid, label, b in _structure(reference, rng, detail):
        v, f, c, nrm = b.arrays()
        structure.append((oid, label, (v, f, shade(c, nrm))))
    ref_id = f"{name}-ref"

    def own_rng(k: int, part: int) -> np.random.Generator:  # apart from ``rng``: clean stays as it was
        return np.random.default_rng(np.random.SeedSequence([int(seed), 1000 + k, part]))

    ref = reconstruct(build_scan(reference, ref_id, ref_id, structure, native_transform(rng)), model, own_rng(0, 0))
    scans, annotated, motions, truth = [], {}, {}, {}
    for k, (lay, ch) in enumerate(rescans, start=1):
        sid = f"{name}-r{k}"
        nudged = nudge_statics(lay, reference, ch, own_rng(k, 1), model.nudge_share, model.nudge_shift,
                               model.nudge_yaw_deg)
        scan = reconstruct(build_scan(lay, sid, ref_id, structure, native_transform(rng)), model, own_rng(k, 0))
        error = registration_error(model, own_rng(k, 2))
        scans.append(misaligned(scan, error))
        annotated[sid] = _status(ch, reference, lay)
        motions[sid] = {oid: lay.objects[oid].matrix() @ np.linalg.inv(reference.objects[oid].matrix())
                        for oid in ch.moved}
        truth[sid] = {"registration_error": error, "nudged": nudged}
    if not model.is_clean:
        ref, scans, motions, truth = _restandardize(ref, scans, motions, truth)
    for t in truth.values():
        t["registration_error"] = np.asarray(t["registration_error"]).tolist()
    return SceneHistory(ref, scans, annotated, motions, {"realism": model.to_dict(), "rescans": truth})


def _restandardize(ref: Scan, scans: list[Scan], motions: dict, truth: dict) -> tuple:
    """Everything re-expressed in the frame the reader derives from the reconstructed reference.

    A reconstruction's floor and bounding box are not exactly the room's, so the
    standardized frame T_s of a noisy reference differs from the generator's by
    millimetres; moving to it now makes the scene in memory equal to the one read
    back from disk. Registration errors and motions are conjugated into it.
    """
    native = ref.mesh.transformed(np.linalg.inv(ref.to_standard))
    c = standardizing_transform(native.vertices, native.faces) @ np.linalg.inv(ref.to_standard)
    c_inv = np.linalg.inv(c)
    motions = {sid: {oid: c @ m @ c_inv for oid, m in ms.items()} for sid, ms in motions.items()}
    truth = {sid: {**t, "registration_error": c @ np.asarray(t["registration_error"]) @ c_inv}
             for sid, t in truth.items()}
    return misaligned(ref, c), [misaligned(s, c) for s in scans], motions, truth


def scene_seed(seed: int, index: int) -> int:
    """Seed of scene ``index`` of a root generated with ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


def generate_scenes(n_scenes: int, seed: int, *, detail: int = 1, n_rescans: int | None = None,
                    kinds: list[str] | None = None, realism: str | ScanModel = "scan") -> list[SceneHistory]:
    """``n_scenes`` scenes ``synth-000`` ...; room kinds cycle through ``kinds`` (all kinds by default)."""
    if n_scenes < 0:
        raise ValueError(f"n_scenes must be >= 0, got {n_scenes}")
    kinds = list(kinds or KINDS)
    return [generate_scene(scene_seed(seed, i), kinds[i % len(kinds)], detail=detail, n_rescans=n_rescans,
                           name=f"synth-{i:03d}", realism=realism) for i in range(n_scenes)]


def generate_root(out: Path, n_scenes: int, seed: int, **kw: object) -> list[str]:
    """Generate scenes (``generate_scenes`` keywords) and write them as a 3RScan-layout root.

    Returns the reference scan ids. The files depend only on the arguments.
    """
    scenes = generate_scenes(n_scenes, seed, **kw)  # type: ignore[arg-type]
    write_root(Path(out), scenes)
    return [s.id for s in scenes]


def room_kind(scene: SceneHistory) -> str:
    """The room kind recorded on the reference scan's floor (``unknown`` for other data)."""
    for o in scene.reference.objects.values():
        if o.label == "floor" and o.attributes.get("room_kind"):
            v = o.attributes["room_kind"]
            return str(v[0] if isinstance(v, list | tuple) else v)
    return "unknown"


def summarize(scenes: list[SceneHistory]) -> dict:
    """Counts of a list of scenes: scans, objects per category, room kinds, changes per rescan."""
    categories: Counter[str] = Counter()
    kinds: Counter[str] = Counter()
    tris, changes, n_objects = [], [], 0
    for sc in scenes:
        kinds[room_kind(sc)] += 1
        objs = sc.reference.non_structure()
        n_objects += len(objs)
        categories.update(o.category for o in objs.values())
        tris.extend(len(s.mesh.faces) for s in sc.scans)
        for r in sc.rescans:
            st = Counter(v.value for v in sc.status(sc.reference.id, r.id).values())
            changes.append({"scene": sc.id, "rescan": r.id, **{k.value: st.get(k.value, 0) for k in ChangeStatus},
                            "geometry_disagrees": len(sc.status_disagreements(sc.reference.id, r.id))})
    realisms = sorted({str(sc.truth.get("realism", {}).get("name", "?")) for sc in scenes if sc.truth})
    return {
        "scenes": len(scenes),
        "realism": realisms[0] if len(realisms) == 1 else realisms,
        "scans": sum(len(s.scans) for s in scenes),
        "objects": n_objects,
        "kinds": dict(sorted(kinds.items())),
        "categories": dict(sorted(categories.items(), key=lambda kv: (-kv[1], kv[0]))),
        "triangles_per_scan": {"mean": float(np.mean(tris)) if tris else 0.0, "max": int(max(tris, default=0))},
        "changes": changes,
    }


def generator_fingerprint() -> str:
    """Hash of the generator's and writer's source, so a reused root always matches the code."""
    import hashlib
    import importlib

    h = hashlib.sha256()
    for name in ("synthetic.shapes", "synthetic.furniture", "synthetic.props", "synthetic.decor", "synthetic.layout",
                 "synthetic.rooms", "synthetic.changes", "synthetic.realism", "synthetic.reconstruct",
                 "synthetic.generator", "rscan.writer",
                 "rscan.objio", "rscan.plyio"):
        mod = importlib.import_module(f"cgb.scenes.{name}")
        h.update(Path(mod.__file__ or "").read_bytes())
    return h.hexdigest()[:16]


def demo_root(out: Path, *, n_scenes: int = 8, seed: int = 0, detail: int = 1, realism: str = "scan") -> Path:
    """The fixed demo root at ``out``; reused when a complete one with the same settings exists.

    The marker file ``.complete`` (settings and ``generator_fingerprint``) is
    written last, so an interrupted run or changed generator code regenerates.
    """
    out = Path(out)
    settings = {"generator": GENERATOR_VERSION, "fingerprint": generator_fingerprint(), "scenes": n_scenes,
                "seed": seed, "detail": detail, "realism": realism}
    marker = out / MARKER
    if marker.is_file():
        try:
            if json.loads(marker.read_text(encoding="utf-8")) == settings:
                return out
        except (OSError, ValueError):
            pass
        marker.unlink()
    generate_root(out, n_scenes, seed, detail=detail, realism=realism)
    marker.write_text(json.dumps(settings, sort_keys=True), encoding="utf-8")
    return out
