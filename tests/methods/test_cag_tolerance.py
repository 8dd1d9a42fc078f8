"""CAG's change check against another day's reconstruction: measured tolerances and alignment.

Memory is a rescan of a synthetic room under the ``scan`` model (its own noise,
holes, exposure and registration error); today is the reference scan. Both are
rendered from the memory's own poses, and every object seen well enough is
checked: static ones must read unchanged, moved ones changed. The instance
images only pick the test's objects; the check itself sees depth and colour.
"""

from __future__ import annotations

import numpy as np
import pytest

from cgb.frame import Frame
from cgb.geometry import Intrinsics
from cgb.methods.cag.change import CHANGED, UNCHANGED, compare_depth
from cgb.methods.cag.tolerance import Tolerance, calibrate
from cgb.scenes import ChangeStatus
from cgb.scenes.synthetic.generator import generate_scene
from cgb.scenes.synthetic.realism import scan_model


def _views(realism, seed: int = 5, n: int = 10):
    from cgb.benchmark.trajectory import trajectory_for
    from cgb.render.renderer import Renderer

    sc = generate_scene(seed, n_rescans=1, realism=realism)
    memory, today = sc.rescans[0], sc.reference
    status = sc.status(memory.id, today.id)
    k = Intrinsics.scannet().scaled(216, 162)
    poses = trajectory_for(memory, seed=0)
    poses = [poses[i] for i in np.linspace(0, len(poses) - 1, n).astype(int)]
    rm, rt = Renderer(memory, k), Renderer(today, k)
    try:
        pairs = [(rm.render(p), rt.render(p)) for p in poses]
    finally:
        rm.release()
        rt.release()
    return pairs, status


def _checks(pairs, status, measured: bool):
    out = {ChangeStatus.STATIC: [], ChangeStatus.MOVED: []}
    fixed = Tolerance()
    for before, now in pairs:
        tol = calibrate(before.without_truth(), now.without_truth(), fixed) if measured else fixed
        for oid in np.unique(before.truth):
            st = status.get(int(oid))
            if st not in out or (before.truth == oid).sum() < 150:
                continue
            pts = before.intrinsics.backproject(before.depth, before.pose, before.truth == oid)
            out[st].append(compare_depth(pts, before.without_truth(), now.without_truth(), tol).verdict)
    return out


@pytest.fixture(scope="module")
def noisy():
    return _views("scan")


def test_measured_tolerances_keep_static_objects_unchanged_and_catch_moved_ones(noisy):
    pairs, status = noisy
    got = _checks(pairs, status, measured=True)
    static, moved = got[ChangeStatus.STATIC], got[ChangeStatus.MOVED]
    assert len(static) >= 15 and len(moved) >= 2
    assert static.count(UNCHANGED) / len(static) >= 0.8
    assert moved.count(CHANGED) == len(moved)


def test_constants_tuned_to_exact_copies_call_static_objects_moved(noisy):
    pairs, status = noisy
    fixed = _checks(pairs, status, measured=False)[ChangeStatus.STATIC]
    measured = _checks(pairs, status, measured=True)[ChangeStatus.STATIC]
    assert fixed.count(UNCHANGED) / len(fixed) < measured.count(UNCHANGED) / len(measured) - 0.15


def test_alignment_finds_the_registration_error(noisy):
    pairs, _ = noisy
    sc = generate_scene(5, n_rescans=1, realism="scan")
    true = np.asarray(sc.truth["rescans"][sc.rescans[0].id]["registration_error"])
    found = [calibrate(b.without_truth(), n.without_truth(), Tolerance()) for b, n in pairs]
    shifts = [np.linalg.norm((t.to_today @ true)[:3, 3]) for t in found if t.source != "fixed"]
    assert len(shifts) >= len(pairs) // 2
    # memory's world -> today's undoes most of the error (one view constrains it only partly)
    assert np.median(shifts) < 0.5 * np.linalg.norm(true[:3, 3])


def test_exposure_gain_is_measured():
    model = scan_model("clean", {"exposure": (1.3, 1.3)})
    pairs, _ = _views(model, seed=5, n=4)
    # the reference is drawn from the same model: both scans brighter, no gain between them
    gains = [calibrate(b.without_truth(), n.without_truth(), Tolerance()).gain for b, n in pairs]
    assert np.allclose(np.median(gains, axis=0), 1.0, atol=0.03)
    # memory alone darker: its colours times the gain are today's
    for b, n in pairs:
        darker = Frame((b.rgb.astype(float) * 0.8).astype(np.uint8), b.depth, b.pose, b.intrinsics)
        t = calibrate(darker, n.without_truth(), Tolerance())
        assert np.allclose(t.gain, 1.25, atol=0.05)


def test_clean_memory_needs_no_more_than_the_configured_tolerances():
    pairs, status = _views("clean", seed=5, n=6)
    for before, now in pairs:
        t = calibrate(before.without_truth(), now.without_truth(), Tolerance())
        assert t.depth_abs == pytest.approx(0.03) and t.colour == pytest.approx(60.0)
        assert np.allclose(t.to_today, np.eye(4), atol=1e-3)
    got = _checks(pairs, status, measured=True)
    assert got[ChangeStatus.STATIC].count(UNCHANGED) == len(got[ChangeStatus.STATIC])
