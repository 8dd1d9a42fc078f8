"""Synthetic changing rooms in memory: realism, changes, determinism."""

from __future__ import annotations

import itertools
import math
from collections import Counter

import numpy as np
import pytest

from cgb.scenes import ChangeStatus
from cgb.scenes.categories import UNKNOWN, category_of
from cgb.scenes.synthetic.changes import move_weight
from cgb.scenes.synthetic.generator import FLOOR_ID, WALL_IDS, generate_scene, generate_scenes
from cgb.scenes.synthetic.rooms import KINDS
from cgb.scenes.synthetic.shapes import MeshBuilder, shade


@pytest.fixture(scope="module")
def scenes():
    # Every room kind at least once; the layout's own rules are checked on exact geometry
    # (tests/scenes/test_realism.py covers the scan model).
    return generate_scenes(6, 0, realism="clean")


def _scans(scenes):
    return [s for sc in scenes for s in sc.scans]


def _support_top_under(scan, support_id: int, child) -> float:
    """Highest upward-facing support face below the child's bottom (+1 cm), over a grid of its footprint."""
    m = scan.mesh
    tri = m.vertices[m.faces[m.face_object_ids == support_id]].astype(np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    up = n[:, 2] > 0.9 * np.linalg.norm(n, axis=1)
    tri = tri[up]
    lo, hi = child.box.min, child.box.max
    zmin, best = float(lo[2]), -np.inf
    for fx, fy in itertools.product(np.linspace(0.25, 0.75, 5), repeat=2):
        p = lo[:2] + (hi[:2] - lo[:2]) * [fx, fy]
        a, b, c = tri[:, 0, :2], tri[:, 1, :2], tri[:, 2, :2]

        def cross(u, v, w):
            return (v[:, 0] - u[:, 0]) * (w[1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (w[0] - u[:, 0])

        d1, d2, d3 = cross(a, b, p), cross(b, c, p), cross(c, a, p)
        inside = ((d1 >= 0) & (d2 >= 0) & (d3 >= 0)) | ((d1 <= 0) & (d2 <= 0) & (d3 <= 0))
        z = tri[inside, :, 2].mean(axis=1)  # flat faces: any corner's height
        z = z[z <= zmin + 0.01]
        if len(z):
            best = max(best, float(z.max()))
    return best


def test_supported_objects_rest_on_their_support(scenes):
    n = 0
    for scan in _scans(scenes):
        for o in scan.non_structure().values():
            if "support" not in o.attributes:
                continue
            sid = int(o.attributes["support"][0])
            assert sid in scan.objects, f"{scan.id}: support {sid} of {o.id} missing"
            top = _support_top_under(scan, sid, o)
            assert abs(top - o.box.min[2]) <= 0.01, f"{scan.id}: {o.label} {o.id} floats above {sid}"
            n += 1
    assert n > 50


def test_no_interpenetration(scenes):
    for scan in _scans(scenes):
        objs = list(scan.non_structure().values())
        for a, b in itertools.combinations(objs, 2):
            sup = {a.attributes.get("support", [""])[0], b.attributes.get("support", [""])[0]}
            if str(a.id) in sup or str(b.id) in sup:
                continue  # an object and what rests on it (a book inside a shelf's box)
            lo, hi = np.maximum(a.box.min, b.box.min), np.minimum(a.box.max, b.box.max)
            inter = float(np.prod(np.clip(hi - lo, 0, None)))
            assert inter <= 0.01 * min(a.box.volume, b.box.volume) + 1e-12, \
                f"{scan.id}: {a.label} {a.id} overlaps {b.label} {b.id}"


def test_everything_inside_the_closed_room(scenes):
    for scan in _scans(scenes):
        structure = [o for o in scan.objects.values() if o.is_structure]
        assert sorted(o.label for o in structure) == ["ceiling", "floor", "wall", "wall", "wall", "wall"]
        room = np.vstack([o.vertices for o in structure])
        lo, hi = room.min(axis=0), room.max(axis=0)
        assert abs(lo[2]) < 1e-6 and 2.5 - 1e-6 <= hi[2] <= 2.8 + 1e-6
        assert np.allclose((lo[:2] + hi[:2]) / 2, 0, atol=1e-5)
        for wid in WALL_IDS:  # each wall spans floor to ceiling along a full side
            w = scan.objects[wid].box
            assert w.size[2] == pytest.approx(hi[2] - lo[2], abs=1e-5)
            assert max(w.size[0], w.size[1]) == pytest.approx(min(hi[0] - lo[0], hi[1] - lo[1]), abs=1e-5) \
                or max(w.size[0], w.size[1]) == pytest.approx(max(hi[0] - lo[0], hi[1] - lo[1]), abs=1e-5)
        for o in scan.non_structure().values():
            assert np.all(o.box.min >= lo - 1e-4) and np.all(o.box.max <= hi + 1e-4), f"{scan.id}: {o.label}"


def test_walls_closed_seen_from_the_start_pose(scenes):
    trimesh = pytest.importorskip("trimesh")
    scan = scenes[0].reference
    m = scan.mesh
    keep = np.isin(m.face_object_ids, [FLOOR_ID, *WALL_IDS, 6])
    tm = trimesh.Trimesh(m.vertices, m.faces[keep], process=False)
    rng = np.random.default_rng(0)
    d = rng.normal(size=(300, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    hit = tm.ray.intersects_any(np.tile([0.0, 0.0, 1.4], (len(d), 1)), d)
    assert hit.all()


def test_rescans_change_the_room(scenes):
    moved_anchor = False
    for sc in scenes:
        assert 1 <= len(sc.rescans) <= 3
        ref = sc.reference
        counts = Counter(o.category for o in ref.non_structure().values())
        movable = [o for o in ref.non_structure().values() if move_weight(o.label) > 0]
        for r in sc.rescans:
            st = sc.status(ref.id, r.id)
            assert st == {k: v for k, v in sc.annotated[r.id].items()}, "geometry and record disagree"
            c = Counter(st.values())
            assert c[ChangeStatus.MOVED] >= 1
            assert c[ChangeStatus.REMOVED] + c[ChangeStatus.ADDED] >= 1
            assert c[ChangeStatus.MOVED] <= max(3, 0.5 * len(movable))
            moved = [i for i, s in st.items() if s == ChangeStatus.MOVED]
            moved_anchor |= any(counts[ref.objects[i].category] == 1 for i in moved)
            for i in moved:  # rigid: same shape, same vertex count, same label
                a, b = ref.objects[i], r.objects[i]
                assert a.label == b.label and len(a.vertices) == len(b.vertices)
                assert np.allclose(np.linalg.norm(a.vertices - a.vertices.mean(0), axis=1),
                                   np.linalg.norm(b.vertices - b.vertices.mean(0), axis=1), atol=1e-4)
            for i, s in st.items():
                if s == ChangeStatus.ADDED:
                    assert i > max(ref.objects)
            for i, o in ref.non_structure().items():  # fixtures never change
                if o.label in ("door", "window", "counter", "refrigerator", "radiator"):
                    assert st[i] == ChangeStatus.STATIC
    assert moved_anchor


def test_categories_groups_and_anchors(scenes):
    cats = set()
    group_sizes, singletons = Counter(), 0
    for scan in _scans(scenes):
        c = Counter(o.category for o in scan.non_structure().values())
        cats |= set(c)
        assert max(c.values()) <= 6, f"{scan.id}: {c.most_common(1)}"
        group_sizes.update(v for v in c.values() if v >= 2)
        singletons += sum(1 for v in c.values() if v == 1)
    assert len(cats) >= 22, sorted(cats)
    assert sum(group_sizes.values()) >= 10 and singletons >= 20
    assert {sc.reference.objects[FLOOR_ID].attributes["room_kind"][0] for sc in scenes} == set(KINDS)


def test_objects_have_front_yaw_obb_and_labels(scenes):
    for scan in _scans(scenes):
        for o in scan.non_structure().values():
            assert o.front_yaw is not None and -math.pi <= o.front_yaw <= math.pi
            assert o.obb is not None and o.label == o.label.lower()
            assert o.category == category_of(o.label) != UNKNOWN  # official 3RScan labels
            c, s = math.cos(o.obb.yaw), math.sin(o.obb.yaw)
            d = o.vertices - o.obb.center
            local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], axis=1)
            assert np.all(np.abs(local) <= o.obb.size / 2 + 1e-4), f"{scan.id}: {o.label} outside its obb"
            assert np.allclose(np.abs(local).max(axis=0), o.obb.size / 2, atol=1e-4)  # and tight
        m = scan.to_standard
        assert np.allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3)) and abs(m[2, 2] - 1) < 1e-9
        assert abs(math.atan2(m[1, 0], m[0, 0])) <= math.radians(40) + 1e-9


def test_ids_stable_and_mesh_ids_consistent(scenes):
    for sc in scenes:
        ref = sc.reference
        for r in sc.rescans:
            for i in ref.objects.keys() & r.objects.keys():
                assert ref.objects[i].label == r.objects[i].label
        for scan in sc.scans:
            ids = set(np.unique(scan.mesh.vertex_object_ids).tolist())
            assert ids == set(scan.objects)
            assert {1, 2, 3, 4, 5, 6} <= ids and min(scan.non_structure()) >= 7


@pytest.mark.parametrize("realism", ["clean", "scan"])
def test_same_seed_same_scene_and_different_seed_differs(realism):
    a, b, c = (generate_scene(s, realism=realism) for s in (11, 11, 12))
    for sa, sb in zip(a.scans, b.scans, strict=True):
        assert sa.id == sb.id
        assert np.array_equal(sa.mesh.vertices, sb.mesh.vertices)
        assert np.array_equal(sa.mesh.vertex_colors, sb.mesh.vertex_colors)
        assert np.array_equal(sa.to_standard, sb.to_standard)
    assert a.reference.mesh.vertices.shape != c.reference.mesh.vertices.shape or \
        not np.array_equal(a.reference.mesh.vertices, c.reference.mesh.vertices)


def test_detail_scales_triangles():
    sc = generate_scene(3, "living room", n_rescans=2, realism="clean")
    n1 = len(sc.reference.mesh.faces)
    assert 5_000 <= n1 <= 80_000
    n2 = len(generate_scene(3, "living room", n_rescans=1, detail=2, realism="clean").reference.mesh.faces)
    assert n2 > 2.5 * n1


def test_baked_shading_differs_per_face():
    b = MeshBuilder()
    b.box((0, 0, 0), (1, 1, 1), (200, 120, 80))
    _, _, cols, normals = b.arrays()
    assert len({tuple(c) for c in shade(cols, normals)}) == 6  # all six faces look different


def test_bad_arguments():
    with pytest.raises(ValueError, match="kind"):
        generate_scene(0, "garage")
    with pytest.raises(ValueError, match="detail"):
        generate_scene(0, detail=0)
    with pytest.raises(ValueError, match="seed"):
        generate_scene(-1)
    with pytest.raises(ValueError, match="n_rescans"):
        generate_scene(0, n_rescans=12)
