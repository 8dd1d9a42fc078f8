"""Writer for the 3RScan layout (the synthetic generator's output format).

``write_root`` writes what ``cgb.scenes.rscan.load_root`` reads. Each scan is
written in its NATIVE coordinates (``inverse(scan.to_standard)`` applied to
its T_s vertices); the rescan transform in ``3RScan.json`` is
``inv(reference.to_standard) @ rescan.to_standard`` (column-major; for a
synthetic rescan that includes its registration error). Per rescan, ``rigid``
lists the objects annotated as moved with their motion (object in the
reference -> in the rescan, in the reference's native frame), ``removed`` the
annotated removals; objects that did not move are left out (static), and
added objects simply appear in the rescan. A scene without annotations gets
them from geometry (``_geometric_rigid``). ``objects.json`` carries
``front_yaw`` (radians, in the scan's native frame) and ``attributes`` as
3RScan's ``{key: [str, ...]}`` (values that are not lists become one-item
lists of ``str``). Every file is written atomically.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np

from cgb.scenes.errors import atomic_write
from cgb.scenes.model import ChangeStatus, Scan, SceneHistory
from cgb.scenes.rscan.objio import write_obj
from cgb.scenes.rscan.plyio import write_ply
from cgb.scenes.rscan.reader import (
    INDEX_FILE,
    LABELS_FILE,
    MESH_FILE,
    OBJECTS_FILE,
    SEMSEG_FILE,
    SYNTHETIC_FILE,
    is_identity,
    validate_scan_id,
)
from cgb.scenes.rscan.standardize import z_yaw

MTL_FILE = "mesh.refined.mtl"

TEXTURE_FILE = "mesh.refined_0.png"


def column_major(m: np.ndarray) -> list[float]:
    """16 numbers in 3RScan's order (the inverse of ``np.array(t).reshape(4, 4).T``)."""
    return [float(x) for x in np.asarray(m, dtype=np.float64).T.reshape(-1)]


def kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """(4, 4) rigid transform minimising |R src + t - dst| over corresponding (N, 3) points."""
    a, b = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = cb - r @ ca
    return m


def instance_color(oid: int) -> tuple[int, int, int]:
    """Deterministic, well spread instance colour for an objectId (golden-ratio hue)."""
    import colorsys

    h = (oid * 0.6180339887) % 1.0
    r, g, b = colorsys.hsv_to_rgb(h, 0.65, 0.95)
    return int(r * 255), int(g * 255), int(b * 255)


def _apply(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    return np.asarray(p, np.float64) @ m[:3, :3].T + m[:3, 3]


def _attributes(attrs: dict) -> dict[str, list[str]]:
    out = {}
    for k, v in attrs.items():
        vals = v if isinstance(v, list | tuple) else [v]
        out[str(k)] = [str(x) for x in vals]
    return out


def _obb_json(scan: Scan, oid: int, to_native: np.ndarray) -> dict:
    o = scan.objects[oid]
    if o.obb is not None:
        center, size, yaw = o.obb.center, o.obb.size, o.obb.yaw
    else:
        center, size, yaw = o.box.center, o.box.size, 0.0
    c, s = math.cos(yaw), math.sin(yaw)
    axes_std = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # rows: local x, y, z
    axes = axes_std @ to_native[:3, :3].T
    return {
        "centroid": [float(x) for x in _apply(to_native, center[None])[0]],
        "axesLengths": [float(x) for x in size],
        "normalizedAxes": [float(x) for x in axes.reshape(-1)],
    }


def _write_scan(folder: Path, scan: Scan) -> None:
    to_native = np.linalg.inv(scan.to_standard)
    mesh = scan.mesh
    v = _apply(to_native, mesh.vertices)
    ids = mesh.vertex_object_ids if mesh.vertex_object_ids is not None else np.zeros(len(v), np.int32)
    if len(ids) and (ids.min() < 0 or ids.max() > 65535):
        raise ValueError(f"scan {scan.id}: objectIds must fit in 0..65535 for {LABELS_FILE}")
    textured = mesh.texture is not None and mesh.face_uv is not None
    if textured:
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(mesh.texture).save(buf, format="PNG")
        atomic_write(folder / TEXTURE_FILE, buf.getvalue())
        atomic_write(folder / MTL_FILE, f"newmtl material_0\nKd 1 1 1\nmap_Kd {TEXTURE_FILE}\n")
    write_obj(folder / MESH_FILE, v, mesh.faces, colors=None if textured else mesh.vertex_colors,
              face_uv=mesh.face_uv if textured else None, mtllib=MTL_FILE if textured else None)

    palette = np.array([instance_color(i) for i in range(int(ids.max(initial=0)) + 1)], np.uint8).reshape(-1, 3)
    col = palette[ids]
    col[ids == 0] = 0
    gid = np.zeros(len(v), np.uint16)
    for oid, o in scan.objects.items():
        if o.global_id is not None:
            gid[ids == oid] = o.global_id
    zeros = np.zeros(len(v), np.uint8)
    write_ply(folder / LABELS_FILE, {
        "x": v[:, 0].astype(np.float32), "y": v[:, 1].astype(np.float32), "z": v[:, 2].astype(np.float32),
        "red": col[:, 0], "green": col[:, 1], "blue": col[:, 2],
        "objectId": ids.astype(np.uint16), "globalId": gid, "NYU40": zeros, "Eigen13": zeros, "RIO27": zeros,
    }, mesh.faces)

    groups = [{
        "id": int(oid), "objectId": int(oid), "label": o.label, "partId": int(oid), "index": k,
        "segments": [], "obb": _obb_json(scan, oid, to_native),
    } for k, (oid, o) in enumerate(sorted(scan.objects.items()))]
    semseg = {"scan_id": scan.id, "segGroups": groups, "segmentsFile": "", "sceneId": f"cgb.{scan.id}"}
    atomic_write(folder / SEMSEG_FILE, json.dumps(semseg, indent=1))


def _objects_entry(scan: Scan) -> dict:
    yaw0 = z_yaw(scan.to_standard)
    objs = []
    for oid, o in sorted(scan.objects.items()):
        rgb = instance_color(oid)
        e = {"id": str(oid), "global_id": str(o.global_id) if o.global_id is not None else "",
             "label": o.label, "ply_color": "#{:02x}{:02x}{:02x}".format(*rgb),
             "attributes": _attributes(o.attributes), "affordances": [], "state_affordances": [],
             "symmetry": 0}
        if o.front_yaw is not None:
            e["front_yaw"] = float(math.remainder(o.front_yaw - yaw0, 2 * math.pi))
        objs.append(e)
    return {"scan": scan.id, "objects": objs}


def _geometric_rigid(reference: Scan, rescan: Scan) -> list[tuple[int, np.ndarray]]:
    """(objectId, T_s motion) of objects whose geometry moved, for scenes without annotations.

    Kabsch on the vertices when their counts match (an exact copy that moved), else the
    box-centre translation.
    """
    a, b = reference.objects, rescan.objects
    out = []
    for oid in sorted(a.keys() & b.keys()):
        oa, ob = a[oid], b[oid]
        if len(oa.vertices) == len(ob.vertices) and len(oa.vertices) >= 3:
            m = kabsch(oa.vertices, ob.vertices)
        else:
            m = np.eye(4)
            m[:3, 3] = ob.box.center - oa.box.center
        if not is_identity(m):
            out.append((oid, m))
    return out


def _rescan_entry(scene: SceneHistory, rescan: Scan, transform: np.ndarray) -> dict:
    """The rescan's entry of ``3RScan.json``: what the dataset's annotators would write.

    With annotations (``scene.annotated``, as the generator records them), ``rigid``
    lists exactly the annotated moved objects with their annotated motion
    (``scene.motions``, T_s, written in the reference's native frame), and
    ``removed`` the annotated removals: objects that only look different in this
    reconstruction, or were nudged unnoticed, are not listed. Without
    annotations (a hand-made scene), geometry decides.
    """
    reference = scene.reference
    ref_std, ref_native = reference.to_standard, np.linalg.inv(reference.to_standard)
    status = scene.annotated.get(rescan.id)
    if status is None:
        moves = _geometric_rigid(reference, rescan)
        removed = sorted(reference.non_structure().keys() - rescan.objects.keys())
    else:
        motions = scene.motions.get(rescan.id, {})
        moves = []
        for oid in sorted(i for i, st in status.items() if st == ChangeStatus.MOVED):
            m = motions.get(oid)
            if m is None:
                m = np.eye(4)
                m[:3, 3] = rescan.objects[oid].box.center - reference.objects[oid].box.center
            moves.append((oid, np.asarray(m, np.float64)))
        removed = sorted(i for i, st in status.items() if st == ChangeStatus.REMOVED)
    rigid = [{"instance_reference": int(oid), "instance_rescan": int(oid), "symmetry": 0,
              "transform": column_major(ref_native @ m @ ref_std)} for oid, m in moves]
    return {"reference": rescan.id, "transform": column_major(transform), "rigid": rigid,
            "removed": [int(i) for i in removed], "nonrigid": [], "ambiguity": []}


def write_root(root: Path, scenes: list[SceneHistory], *, splits: dict[str, str] | None = None) -> None:
    """Write ``scenes`` as a 3RScan-layout root at ``root`` (created if needed).

    ``splits``: reference scan id -> ``type`` (train / validation / test);
    scenes not listed get their ``split``, else ``"train"``.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    splits = splits or {}
    index, objects = [], []
    for scene in scenes:
        ref = scene.reference
        validate_scan_id(ref.id, root, "reference scan id")
        _write_scan(root / ref.id, ref)
        objects.append(_objects_entry(ref))
        entries = []
        for rescan in scene.rescans:
            validate_scan_id(rescan.id, root, f"rescan id of scene {ref.id}")
            _write_scan(root / rescan.id, rescan)
            objects.append(_objects_entry(rescan))
            t = np.linalg.inv(ref.to_standard) @ rescan.to_standard
            entries.append(_rescan_entry(scene, rescan, t))
        index.append({"reference": ref.id, "type": splits.get(ref.id, scene.split or "train"), "scans": entries,
                      "ambiguity": []})
    truths = {scene.id: scene.truth for scene in scenes if scene.truth}
    if truths:
        # Not part of 3RScan: what only the generator knows, for ``cgb inspect`` and provenance.
        realism = sorted({json.dumps(t.get("realism"), sort_keys=True) for t in truths.values()})
        doc = {"realism": json.loads(realism[0]) if len(realism) == 1 else [json.loads(r) for r in realism],
               "scenes": {sid: t.get("rescans", {}) for sid, t in truths.items()}}
        atomic_write(root / SYNTHETIC_FILE, json.dumps(doc, indent=1))
    atomic_write(root / INDEX_FILE, json.dumps(index, indent=1))
    atomic_write(root / OBJECTS_FILE, json.dumps({"scans": objects}, indent=1))
