"""The scan model: every scan its own reconstruction, measured from renders and files, not parameters."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest

from cgb.geometry import Intrinsics
from cgb.scenes import ChangeStatus, load_root
from cgb.scenes.rscan.writer import kabsch, write_root
from cgb.scenes.synthetic.generator import generate_scene, generate_scenes
from cgb.scenes.synthetic.realism import CLEAN, SCAN, option_docs, root_realism, scan_model
from cgb.scenes.synthetic.reconstruct import reconstruct, registration_error

# Meshes, colours, ids, frames and object vertices of seeds 7 and 21 (2 rescans each) as the
# generator wrote them before the scan model existed (commit d3219c9).
CLEAN_DIGEST = "8ed4a3010a39c8cb"


def _digest(realism: str) -> str:
    h = hashlib.sha256()
    for seed in (7, 21):
        sc = generate_scene(seed, n_rescans=2, realism=realism)
        for s in sc.scans:
            m = s.mesh
            for a in (m.vertices, m.faces, m.vertex_colors, m.vertex_object_ids, s.to_standard):
                h.update(np.ascontiguousarray(a).tobytes())
            for oid in sorted(s.objects):
                h.update(np.ascontiguousarray(s.objects[oid].vertices).tobytes())
    return h.hexdigest()[:16]


def test_clean_reproduces_the_rooms_before_the_scan_model():
    assert _digest("clean") == CLEAN_DIGEST
    sc = generate_scene(7, n_rescans=1, realism="clean")
    r = sc.rescans[0]
    for oid, st in sc.status(sc.reference.id, r.id).items():
        if st == ChangeStatus.STATIC:
            assert np.array_equal(sc.reference.objects[oid].vertices, r.objects[oid].vertices)


@pytest.fixture(scope="module")
def noisy():
    return generate_scene(7, n_rescans=2, realism="scan")


def test_scan_static_objects_differ_between_reconstructions(noisy):
    assert _digest("scan") != CLEAN_DIGEST
    ref = noisy.reference
    for r in noisy.rescans:
        static = [o for o, st in noisy.status(ref.id, r.id).items() if st == ChangeStatus.STATIC]
        assert len(static) >= 5
        same_count = sum(len(ref.objects[o].vertices) == len(r.objects[o].vertices) for o in static)
        shifts = [np.linalg.norm(ref.objects[o].box.center - r.objects[o].box.center) for o in static]
        assert same_count < len(static) / 2  # holes cover other parts in each scan
        assert np.median(shifts) > 0.003  # ... and boxes of unchanged objects differ
        # the generator's record decides, whatever the boxes say
        assert noisy.status(ref.id, r.id) == {k: v for k, v in sorted(noisy.annotated[r.id].items())}


def test_every_object_keeps_its_coverage(noisy):
    clean = generate_scene(7, n_rescans=2, realism="clean")
    for a, b in zip(clean.scans, noisy.scans, strict=True):
        assert set(a.objects) == set(b.objects)
        fa = np.bincount(a.mesh.face_object_ids)
        fb = np.bincount(b.mesh.face_object_ids, minlength=len(fa))
        present = fa > 0
        assert np.all(fb[present] >= np.floor(SCAN.min_object_coverage * fa[present]))
        assert 0.6 < fb.sum() / fa.sum() < 0.97  # holes, but most of the room is there


def _render_pair(a, b, poses, size=(160, 120)):
    from cgb.render.renderer import Renderer

    k = Intrinsics.scannet().scaled(*size)
    ra, rb = Renderer(a, k), Renderer(b, k)
    try:
        return [(ra.render(p), rb.render(p)) for p in poses]
    finally:
        ra.release()
        rb.release()


def _poses(scan, n=6):
    from cgb.benchmark.trajectory import trajectory_for

    poses = trajectory_for(scan, seed=0)
    return [poses[i] for i in np.linspace(0, len(poses) - 1, n).astype(int)]


def _only(**options):
    """A model with every effect off but ``options`` (and no holes: pixel-to-pixel comparisons)."""
    return scan_model("clean", options)


def _depth_difference(model, seed=3):
    sc = generate_scene(seed, n_rescans=0, realism="clean")
    exact = sc.reference
    noisy = reconstruct(exact, model, np.random.default_rng(0))
    diffs = []
    for a, b in _render_pair(exact, noisy, _poses(exact)):
        ok = (a.truth == b.truth) & (a.truth > 0) & (a.depth > 0) & (b.depth > 0)
        diffs.append(np.abs(a.depth[ok] - b.depth[ok]))
    return float(np.median(np.concatenate(diffs)))


def test_geometry_noise_is_the_configured_amount_in_renders():
    sigma = 0.01
    big = _depth_difference(_only(noise_base=sigma, noise_max=0.1))
    small = _depth_difference(_only(noise_base=sigma / 5, noise_max=0.1))
    # |N(0, sigma^2)| along the view has median 0.67 sigma; smooth fields interpolate a little
    assert 0.35 * sigma < big < 1.2 * sigma
    assert 3.5 < big / small < 6.5
    assert _depth_difference(CLEAN) == 0.0


def test_colour_change_is_the_configured_amount_in_renders():
    sc = generate_scene(3, n_rescans=0, realism="clean")
    exact = sc.reference
    brighter = reconstruct(exact, _only(exposure=(1.15, 1.15)), np.random.default_rng(0))
    ratios = []
    for a, b in _render_pair(exact, brighter, _poses(exact)):
        x, y = a.rgb.astype(float), b.rgb.astype(float)
        ok = (a.depth > 0) & (x.max(axis=2) < 200) & (x.min(axis=2) > 20)  # not clipped by the gain
        ratios.append(y[ok].sum() / x[ok].sum())
    assert 1.13 < float(np.mean(ratios)) < 1.17
    assert np.array_equal(exact.mesh.vertices, brighter.mesh.vertices)  # colour only


def test_tops_above_reach_are_missing():
    sc = generate_scene(5, n_rescans=0, realism="clean")
    exact = sc.reference
    model = _only(top_drop=(1.0, 1.0), top_height=(1.0, 1.0), min_object_coverage=0.0)
    scan = reconstruct(exact, model, np.random.default_rng(0))

    def tops(s):
        tri = s.mesh.vertices[s.mesh.faces].astype(float)
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        up = n[:, 2] / np.maximum(np.linalg.norm(n, axis=1), 1e-12) > 0.7
        struct = np.isin(s.mesh.face_object_ids, [1, 2, 3, 4, 5, 6])
        return int(np.sum(up & ~struct & (tri.mean(axis=1)[:, 2] > 1.0)))

    assert tops(exact) > 20 and tops(scan) == 0


def test_registration_error_statistics():
    m = scan_model("clean", {"registration_translation": 0.02, "registration_yaw_deg": 1.0,
                             "registration_tilt_deg": 0.2})
    rng = np.random.default_rng(0)
    errs = [registration_error(m, rng) for _ in range(600)]
    t = np.array([e[:3, 3] for e in errs])
    yaw = np.degrees([math.atan2(e[1, 0], e[0, 0]) for e in errs])
    assert np.allclose(t.std(axis=0), 0.02, rtol=0.12) and np.abs(t).max() <= 0.06 + 1e-9
    assert abs(yaw.std() - 1.0) < 0.12 and np.abs(yaw).max() <= 3.0 + 1e-9
    for e in errs[:20]:
        assert np.allclose(e[:3, :3] @ e[:3, :3].T, np.eye(3), atol=1e-9)
    assert np.array_equal(registration_error(CLEAN, rng), np.eye(4))


def test_written_rescan_transform_is_off_by_the_configured_error(tmp_path):
    """Structure cannot move: aligning the rescan's walls and floor onto the reference's (read
    back from disk) recovers the registration error the file carries."""
    model = scan_model("clean", {"registration_translation": 0.02, "registration_yaw_deg": 1.0})
    scenes = generate_scenes(3, 4, n_rescans=2, realism=model)
    write_root(tmp_path, scenes)
    assert root_realism(tmp_path) == "clean*"
    notes = json.loads((tmp_path / "synthetic.json").read_text())
    measured = []
    for sc in load_root(tmp_path):
        ref = sc.reference
        for r in sc.rescans:
            # Same structure vertices in both scans (no holes or noise here): Kabsch is exact.
            ids = [o for o, x in ref.objects.items() if x.label in ("wall", "floor", "ceiling")]
            a = np.concatenate([ref.objects[i].vertices for i in ids]).astype(float)
            b = np.concatenate([r.objects[i].vertices for i in ids]).astype(float)
            err = kabsch(a, b)  # reference structure -> where the rescan puts it
            true = np.asarray(notes["scenes"][sc.id][r.id]["registration_error"])
            assert np.allclose(err, true, atol=2e-4)
            measured.append(err)
    t = np.array([m[:3, 3] for m in measured])
    assert 0.004 < float(np.sqrt((t ** 2).mean())) < 0.06  # centimetres, as configured
    assert all(np.linalg.norm(m[:3, 3]) > 1e-4 for m in measured)


def test_icp_measures_the_registration_of_noisy_scans():
    from cgb.benchmark.disagreement import registration_correction

    sc = generate_scene(4, n_rescans=2, realism="scan")
    for r in sc.rescans:
        true = np.asarray(sc.truth["rescans"][r.id]["registration_error"])
        corr = registration_correction(sc, r.id)  # moves the rescan back onto the reference
        left = corr @ true
        assert np.linalg.norm(left[:3, 3]) < 0.006
        assert math.degrees(math.acos(np.clip((np.trace(left[:3, :3]) - 1) / 2, -1, 1))) < 0.15


def test_unannotated_nudges_stay_below_the_move_tolerance():
    model = scan_model("clean", {"nudge_share": (1.0, 1.0), "nudge_shift": (0.02, 0.03)})
    moved_any = 0
    for seed in (1, 2, 3):
        sc = generate_scene(seed, n_rescans=1, realism=model)
        r = sc.rescans[0]
        nudged = sc.truth["rescans"][r.id]["nudged"]
        moved_any += len(nudged)
        for oid in nudged:
            assert sc.annotated[r.id][oid] == ChangeStatus.STATIC
            shift = np.linalg.norm(sc.reference.objects[oid].box.center - r.objects[oid].box.center)
            assert 0.0 < shift < 0.05
    assert moved_any >= 3


def test_written_annotations_list_only_what_moved(tmp_path, noisy):
    write_root(tmp_path, [noisy])
    index = json.loads((tmp_path / "3RScan.json").read_text())[0]
    for entry in index["scans"]:
        st = noisy.annotated[entry["reference"]]
        assert sorted(r["instance_reference"] for r in entry["rigid"]) == sorted(
            o for o, s in st.items() if s == ChangeStatus.MOVED)
        assert sorted(entry["removed"]) == sorted(o for o, s in st.items() if s == ChangeStatus.REMOVED)
    [back] = load_root(tmp_path)
    for r in back.rescans:
        assert back.status(back.reference.id, r.id) == noisy.status(noisy.reference.id, r.id)
        for oid, m in noisy.motions[r.id].items():
            assert np.allclose(back.motions[r.id][oid], m, atol=1e-5)


@pytest.mark.parametrize(("level", "options", "message"), [
    ("scan", {"foo": 1}, "unknown realism option 'foo'"),
    ("noisy", {}, "unknown realism level"),
    ("scan", {"exposure": "bright"}, "expected a number or lo,hi"),
    ("scan", {"exposure": "1,2,3"}, "expected lo,hi"),
    ("scan", {"noise_base": "1,2"}, "expected one number"),
    ("scan", {"top_drop": "0.9,0.5"}, "0 <= lo <= hi"),
    ("scan", {"top_drop": "0.5,1.5"}, "a share must be <= 1"),
    ("scan", {"noise_base": "-0.01"}, "0 <= lo <= hi"),
    ("scan", {"noise_base": "nan"}, "finite"),
    ("scan", {"nudge_shift": "0.01,0.06"}, "below the 5 cm"),
])
def test_bad_realism_options(level, options, message):
    with pytest.raises(ValueError, match=message):
        scan_model(level, options)


def test_options_parse_and_every_parameter_is_documented():
    m = scan_model("scan", {"exposure": "0.9, 1.1", "noise_base": 0.004, "nudge_share": "0.5"})
    assert m.exposure == (0.9, 1.1) and m.noise_base == 0.004 and m.nudge_share == (0.5, 0.5)
    assert scan_model("clean").is_clean and not SCAN.is_clean
    docs = option_docs()
    assert set(docs) - {"name"} == set(SCAN.effects()) and all(len(v) > 10 for v in docs.values())
