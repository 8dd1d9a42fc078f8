"""How much a rescan disagrees with its reference where nothing changed, measured from the data.

Two reconstructions of an unchanged room never agree exactly; how much they
disagree is what a method comparing memory with today must tolerate.
``measure(scene, rescan_id)`` finds it the way a user of real 3RScan could:

- surfaces: both scans are rendered from the same poses (along the
  reference's capture trajectory) and compared on the pixels where both show
  the same object that the annotations call static: the median absolute
  depth difference (metres) and the median colour difference (mean absolute
  RGB difference, 0-255), and the ratio of mean colours (an exposure or
  white-balance change shows as a gain away from 1);
- registration: the rescan's walls and floor are aligned onto the
  reference's by point-to-plane ICP; the rigid correction found is the
  error of the rescan transform (translation in metres, rotation in degrees).

Nothing here reads the generator's parameters; for a synthetic root, the
true registration error (``SceneHistory.truth``) can be compared with it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from cgb.benchmark.trajectory import trajectory_for
from cgb.geometry import Intrinsics
from cgb.geometry.registration import icp_point_to_plane
from cgb.render.renderer import Renderer
from cgb.scenes.model import ChangeStatus, SceneHistory

STRUCTURE_FOR_ICP = ("wall", "floor")
"""Labels of the surfaces that cannot move: the registration is measured on them."""


@dataclass(frozen=True)
class Disagreement:
    """Static-surface disagreement of one rescan with its reference."""

    rescan: str
    depth_median: float
    """Median |depth difference| on static objects seen by both at the same pixel, metres."""
    colour_median: float
    """Median per-pixel mean |RGB difference| there, grey levels (0-255)."""
    colour_gain: tuple[float, float, float]
    """Mean colour of the rescan / of the reference there, per channel."""
    pixels: int
    """Pixels compared."""
    transform_translation: float
    """Size of the registration correction found by ICP on walls and floor, metres."""
    transform_rotation_deg: float
    """Its rotation angle, degrees."""

    def to_dict(self) -> dict:
        d = asdict(self)
        return {k: (round(v, 5) if isinstance(v, float) else [round(x, 4) for x in v] if isinstance(v, tuple)
                    else v) for k, v in d.items()}


def _structure_points(scan, labels: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Face centroids (N, 3) and unit normals (N, 3) of the scan's faces of ``labels``."""
    ids = [oid for oid, o in scan.objects.items() if o.label in labels]
    m = scan.mesh
    keep = np.isin(m.face_object_ids, ids)
    tri = m.vertices[m.faces[keep]].astype(np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-12
    return tri.mean(axis=1)[ok], n[ok] / norm[ok, None]


def _angle_deg(m: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip((np.trace(m[:3, :3]) - 1) / 2, -1, 1))))


def registration_correction(scene: SceneHistory, rescan_id: str, *, max_points: int = 40000) -> np.ndarray:
    """(4, 4) ICP correction of the rescan onto the reference, measured on walls and floor."""
    ref, res = scene.reference, scene.scan(rescan_id)
    tgt, tgt_n = _structure_points(ref, STRUCTURE_FOR_ICP)
    src, _ = _structure_points(res, STRUCTURE_FOR_ICP)
    if len(tgt) < 6 or len(src) < 6:
        return np.eye(4)
    rng = np.random.default_rng(0)
    if len(src) > max_points:
        src = src[rng.choice(len(src), max_points, replace=False)]
    return icp_point_to_plane(src, tgt, tgt_n)


def measure(scene: SceneHistory, rescan_id: str, *, n_poses: int = 8, size: tuple[int, int] = (160, 120),
            seed: int = 0) -> Disagreement:
    """The static-surface disagreement of ``rescan_id`` with the reference (see the module docstring)."""
    ref, res = scene.reference, scene.scan(rescan_id)
    status = scene.status(rescan_id, ref.id)
    static = np.array(sorted(oid for oid, st in status.items() if st == ChangeStatus.STATIC), np.int64)
    poses = trajectory_for(ref, seed=seed)
    poses = [poses[i] for i in np.linspace(0, len(poses) - 1, min(n_poses, len(poses))).astype(int)]
    k = Intrinsics.scannet().scaled(*size)
    r_ref, r_res = Renderer(ref, k), Renderer(res, k)
    dd, dc, ca, cb = [], [], [], []
    try:
        for pose in poses:
            a, b = r_ref.render(pose), r_res.render(pose)
            both = (a.truth == b.truth) & np.isin(a.truth, static) & (a.depth > 0) & (b.depth > 0)
            if not both.any():
                continue
            dd.append(np.abs(a.depth[both] - b.depth[both]))
            x, y = a.rgb[both].astype(np.float64), b.rgb[both].astype(np.float64)
            dc.append(np.abs(x - y).mean(axis=1))
            ca.append(x)
            cb.append(y)
    finally:
        r_ref.release()
        r_res.release()
    corr = registration_correction(scene, rescan_id)
    if not dd:
        return Disagreement(rescan_id, math.nan, math.nan, (math.nan,) * 3, 0, float(np.linalg.norm(corr[:3, 3])),
                            _angle_deg(corr))
    x, y = np.concatenate(ca), np.concatenate(cb)
    gain = tuple(float(v) for v in y.mean(axis=0) / np.maximum(x.mean(axis=0), 1e-9))
    return Disagreement(rescan_id, float(np.median(np.concatenate(dd))), float(np.median(np.concatenate(dc))),
                        gain, int(sum(len(v) for v in dd)), float(np.linalg.norm(corr[:3, 3])), _angle_deg(corr))
