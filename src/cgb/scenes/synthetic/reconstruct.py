"""One scan as its own reconstruction of the room: noise, holes, colour and registration.

``reconstruct(scan, model, rng)`` turns the exact geometry of a furnished
room into what a handheld scan of it gives (``cgb.scenes.synthetic.realism``
lists every effect and where its range comes from):

1. a capture path: a loop ~0.8 m inside the walls at one hand height;
2. geometry noise: every vertex is displaced by two smooth random fields
   (fine and coarse), scaled by sigma(d) of its distance d to the path. The
   fields are functions of position, so the copies of one corner that
   separate flat faces share the same displacement and the mesh stays closed;
3. holes: faces are dropped where the rules say a scanner does not see
   (tops above reach, the floor under furniture and undersides, surfaces
   behind objects close to walls, the ceiling) and in random patches; which
   faces go is decided by a smooth random field, so holes are patches, not
   speckle; every object keeps ``min_object_coverage`` of its faces;
4. colour: tone curve, exposure and white balance, a slow exposure drift
   across the room, a light blur and sensor noise, baked into the vertex colours.

``registration_error`` draws the error of a rescan's alignment and
``misaligned`` applies it: the rescan then sits in the scene frame where its
(imperfect) transform in 3RScan.json puts it. Objects are rebuilt from the
remaining vertices, so a static object's box differs between scans.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from scipy.spatial import cKDTree
from scipy.special import ndtr

from cgb.geometry import OrientedBox
from cgb.scenes.model import Mesh, ObjectInstance, Scan
from cgb.scenes.synthetic.realism import ScanModel

CAPTURE_INSET = 0.8
"""Distance of the capture loop from the walls, metres (a person walking around the room)."""
CAPTURE_HEIGHT = (1.3, 1.6)
"""Height of the scanner on the loop, metres."""
HOLE_LENGTH = 0.15
"""Correlation length of the field that decides which faces a hole takes, metres."""


class SmoothField:
    """A smooth random field R^3 -> R^k, each component ~N(0, 1), correlated over ``length`` metres.

    Random Fourier features of a Gaussian kernel: f(p) = sqrt(2/n) sum_j cos(w_j . p + b_j),
    w_j ~ N(0, I / length^2).
    """

    def __init__(self, rng: np.random.Generator, length: float, k: int = 1, n: int = 24) -> None:
        self.w = rng.normal(0.0, 1.0 / max(length, 1e-6), (k, 3, n)).astype(np.float32)
        self.b = rng.uniform(0.0, 2 * math.pi, (k, n)).astype(np.float32)
        self.scale = math.sqrt(2.0 / n)

    def __call__(self, p: np.ndarray) -> np.ndarray:
        """(N, 3) metres -> (N, k) float64."""
        # float32 is exact enough for a field that varies over centimetres, and twice as fast
        p = np.asarray(p, np.float32).reshape(-1, 3)
        out = np.empty((len(p), len(self.b)))
        for i, (w, b) in enumerate(zip(self.w, self.b, strict=True)):
            for lo in range(0, len(p), 65536):
                chunk = p[lo:lo + 65536]
                out[lo:lo + len(chunk), i] = np.cos(chunk @ w + b).sum(axis=1) * self.scale
        return out


def _draw(rng: np.random.Generator, r: tuple[float, float]) -> float:
    lo, hi = r
    return float(lo) if hi <= lo else float(rng.uniform(lo, hi))


def _room_bounds(scan: Scan) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (3,) of the floor's or, without one, the whole mesh's vertices."""
    floors = [o.vertices for o in scan.objects.values() if o.label == "floor" and len(o.vertices)]
    v = np.concatenate(floors) if floors else scan.mesh.vertices
    return v.min(axis=0).astype(np.float64), v.max(axis=0).astype(np.float64)


def capture_path(scan: Scan, height: float, n: int = 72) -> np.ndarray:
    """(n, 3) points of the capture loop: an ellipse ``CAPTURE_INSET`` inside the walls at ``height``."""
    lo, hi = _room_bounds(scan)
    c = (lo[:2] + hi[:2]) / 2
    half = np.maximum((hi[:2] - lo[:2]) / 2 - CAPTURE_INSET, 0.3)
    a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    return np.c_[c[0] + half[0] * np.cos(a), c[1] + half[1] * np.sin(a), np.full(n, height)]


def noise_sigma(d: np.ndarray, model: ScanModel) -> np.ndarray:
    """Noise sigma (m) at distances ``d`` (m) from the scanner: a + b (d - 0.4)^2, capped."""
    d = np.maximum(np.asarray(d, np.float64) - 0.4, 0.0)
    return np.minimum(model.noise_base + model.noise_quadratic * d * d, model.noise_max)


def _faces(mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    """Centroids (F, 3) and unit normals (F, 3) of the faces."""
    tri = mesh.vertices[mesh.faces].astype(np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return tri.mean(axis=1), n


def _local(obb: OrientedBox, xy: np.ndarray) -> np.ndarray:
    """(N, 2) points in the box's own horizontal axes, relative to its centre."""
    c, s = math.cos(obb.yaw), math.sin(obb.yaw)
    d = xy - obb.center[:2]
    return np.c_[d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c]


def _drop_chance(scan: Scan, model: ScanModel, rng: np.random.Generator, cen: np.ndarray, nrm: np.ndarray,
                 fid: np.ndarray) -> np.ndarray:
    """(F,) chance that a scanner missed each face, from the visibility rules."""
    labels = {oid: o.label for oid, o in scan.objects.items()}
    structure = {oid for oid, o in scan.objects.items() if o.is_structure}
    is_label = {name: np.isin(fid, [i for i, lab in labels.items() if lab == name]) for name in
                ("floor", "wall", "ceiling")}
    things = ~np.isin(fid, list(structure) + [0])
    p = np.zeros(len(fid))
    p_top, p_under, p_behind = (_draw(rng, r) for r in (model.top_drop, model.under_drop, model.behind_drop))
    top = things & (nrm[:, 2] > 0.7) & (cen[:, 2] > _draw(rng, model.top_height))
    p[top] = np.maximum(p[top], p_top)
    p[is_label["ceiling"]] = np.maximum(p[is_label["ceiling"]], _draw(rng, model.ceiling_drop))
    under = (nrm[:, 2] < -0.5) & (cen[:, 2] < 1.0)
    p[under] = np.maximum(p[under], p_under)
    lo, hi = _room_bounds(scan)
    floor = np.flatnonzero(is_label["floor"])
    walls = np.flatnonzero(is_label["wall"])
    # Walls by their inward normal: x = lo (normal +x), x = hi (-x), y = lo (+y), y = hi (-y).
    sides = ((0, lo[0], 1.0), (0, hi[0], -1.0), (1, lo[1], 1.0), (1, hi[1], -1.0))
    for oid, o in scan.objects.items():
        if oid in structure or o.obb is None:
            continue
        box = o.obb
        bottom, top_z = box.center[2] - box.size[2] / 2, box.center[2] + box.size[2] / 2
        if bottom < 0.05 and box.size[2] > 0.15 and len(floor):
            loc = _local(box, cen[floor, :2])
            inside = np.all(np.abs(loc) < box.size[:2] / 2 - 0.05, axis=1)
            p[floor[inside]] = np.maximum(p[floor[inside]], p_under)
        fp = box.footprint()
        for axis, plane, inward in sides:
            gap = (fp[:, axis].min() - plane) if inward > 0 else (plane - fp[:, axis].max())
            if gap > model.behind_gap:
                continue
            other = 1 - axis
            on_wall = walls[(nrm[walls, axis] * inward > 0.7)
                            & (cen[walls, other] > fp[:, other].min() - 0.05)
                            & (cen[walls, other] < fp[:, other].max() + 0.05) & (cen[walls, 2] < top_z)]
            p[on_wall] = np.maximum(p[on_wall], p_behind)
            back = (fid == oid) & (nrm[:, axis] * inward < -0.7)
            p[back] = np.maximum(p[back], p_behind)
    return p


def _holes(scan: Scan, model: ScanModel, rng: np.random.Generator) -> np.ndarray:
    """(F,) bool: the faces this scan keeps."""
    mesh = scan.mesh
    cen, nrm = _faces(mesh)
    fid = mesh.face_object_ids
    chance = _drop_chance(scan, model, rng, cen, nrm, fid)
    fields = SmoothField(rng, HOLE_LENGTH, k=2)(cen)
    u = ndtr(fields)  # (F, 2) uniform-ish and smooth: the same places go together
    keep = (u[:, 0] >= chance) & (u[:, 1] >= _draw(rng, model.patch_share))
    # Every object keeps its share of faces: give back the dropped ones closest to being kept.
    margin = np.minimum(u[:, 0] - chance, u[:, 1])
    order = np.argsort(fid, kind="stable")
    bounds = np.searchsorted(fid[order], np.unique(fid), side="left").tolist() + [len(fid)]
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        idx = order[a:b]
        need = int(math.ceil(model.min_object_coverage * len(idx))) - int(keep[idx].sum())
        if need > 0:
            lost = idx[~keep[idx]]
            keep[lost[np.argsort(-margin[lost], kind="stable")[:need]]] = True
    return keep


def _colours(colors: np.ndarray, pos: np.ndarray, model: ScanModel, rng: np.random.Generator) -> np.ndarray:
    """(V, 3) uint8 colours as this scan's camera and texturing saw them."""
    c = (colors.astype(np.float64) / 255.0) ** _draw(rng, model.gamma)
    wb = 1.0 + rng.uniform(-model.white_balance, model.white_balance, 3)
    drift = 1.0 + model.exposure_drift * np.clip(SmoothField(rng, 1.5)(pos)[:, 0], -2, 2) / 2
    c = c * (_draw(rng, model.exposure) * wb)[None, :] * drift[:, None]
    mix = _draw(rng, model.blur_mix)
    if mix > 0 and model.blur_radius > 0:
        cell = np.floor(pos / model.blur_radius).astype(np.int64) + (1 << 20)  # rooms < 40 km: no overlap
        _, inv = np.unique((cell[:, 0] << 42) | (cell[:, 1] << 21) | cell[:, 2], return_inverse=True)
        count = np.bincount(inv)[:, None]
        mean = np.stack([np.bincount(inv, c[:, k]) for k in range(3)], axis=1) / count
        c = (1 - mix) * c + mix * mean[inv]
    c = c * 255.0 + rng.normal(0.0, model.colour_noise, c.shape) if model.colour_noise > 0 else c * 255.0
    return np.clip(np.rint(c), 0, 255).astype(np.uint8)


def _rebuild(scan: Scan, mesh: Mesh) -> Scan:
    """``scan`` with ``mesh`` and its objects' vertices taken from it (metadata kept)."""
    ids = mesh.vertex_object_ids
    order = np.argsort(ids, kind="stable")
    sorted_ids = ids[order]
    objects = {}
    for oid, o in scan.objects.items():
        lo, hi = np.searchsorted(sorted_ids, [oid, oid + 1])
        if hi > lo:
            objects[oid] = replace(o, vertices=mesh.vertices[np.sort(order[lo:hi])])
    return replace(scan, mesh=mesh, objects=objects)


def reconstruct(scan: Scan, model: ScanModel, rng: np.random.Generator) -> Scan:
    """``scan`` as one handheld reconstruction sees it (see the module docstring); a clean model returns it."""
    if model.is_clean:
        return scan
    mesh = scan.mesh
    if mesh.vertex_colors is None or mesh.vertex_object_ids is None:
        raise ValueError(f"scan {scan.id}: the scan model needs vertex colours and object ids")
    keep = _holes(scan, model, rng)
    used = np.zeros(len(mesh.vertices), bool)
    used[mesh.faces[keep].reshape(-1)] = True
    remap = np.cumsum(used) - 1
    v = mesh.vertices[used].astype(np.float64)
    path = capture_path(scan, _draw(rng, CAPTURE_HEIGHT))
    d, _ = cKDTree(path).query(v)
    sigma = noise_sigma(d, model)
    fine, coarse = (SmoothField(rng, length, k=3)(v) for length in model.noise_wavelength)
    v = v + sigma[:, None] * (0.4 * fine + 0.9 * coarse)  # total variance ~ sigma^2
    colors = _colours(mesh.vertex_colors[used], v, model, rng)
    new = Mesh(v.astype(np.float32), remap[mesh.faces[keep]].astype(np.int32), colors,
               mesh.vertex_object_ids[used], source=mesh.source)
    return _rebuild(scan, new)


def registration_error(model: ScanModel, rng: np.random.Generator) -> np.ndarray:
    """(4, 4) rigid error of a rescan's alignment, in T_s (rotation about the room centre)."""

    def capped(sigma: float, n: int) -> np.ndarray:
        return np.clip(rng.normal(0.0, 1.0, n), -3, 3) * sigma

    t = capped(model.registration_translation, 3)
    yaw = math.radians(float(capped(model.registration_yaw_deg, 1)[0]))
    tx, ty = (math.radians(float(a)) for a in capped(model.registration_tilt_deg, 2))
    cz, sz, cx, sx, cy, sy = math.cos(yaw), math.sin(yaw), math.cos(tx), math.sin(tx), math.cos(ty), math.sin(ty)
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    m = np.eye(4)
    m[:3, :3] = rz @ ry @ rx
    m[:3, 3] = t
    return m


def misaligned(scan: Scan, error: np.ndarray) -> Scan:
    """``scan`` moved by ``error`` (4, 4) in T_s, with ``to_standard`` composed so its files stay native."""
    if np.allclose(error, np.eye(4)):
        return scan
    mesh = scan.mesh.transformed(error)
    yaw = math.atan2(error[1, 0], error[0, 0])
    objects = {}
    for oid, o in scan.objects.items():
        obb = o.obb
        if obb is not None:
            c = error[:3, :3] @ obb.center + error[:3, 3]
            obb = OrientedBox(c, obb.size, math.remainder(obb.yaw + yaw, 2 * math.pi))
        front = None if o.front_yaw is None else math.remainder(o.front_yaw + yaw, 2 * math.pi)
        objects[oid] = ObjectInstance(o.id, o.label, o.category, o.vertices, obb=obb, front_yaw=front,
                                      global_id=o.global_id, attributes=o.attributes)
    out = _rebuild(replace(scan, objects=objects), mesh)
    return replace(out, to_standard=error @ scan.to_standard)
