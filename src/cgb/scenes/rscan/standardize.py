"""The standardized scene frame T_s, estimated from a reference scan's mesh.

Assumption: the native frame is already gravity aligned with z up (true for
3RScan and for our synthetic roots), so only a rotation about z and a
translation are estimated:

- yaw: walls rotated onto the x/y axes. Faces whose normal is nearly
  horizontal vote with their area for their normal's heading folded modulo
  90 degrees; the peak of the (circular) histogram is refined with the
  area-weighted circular mean of the votes near it (+-2, then +-0.5 degrees). The rotation applied is
  in [-45, 45) degrees.
- origin x/y: centre of the rotated mesh's axis-aligned bounding box.
- origin z: the floor, the area-weighted median height of upward-facing faces
  in a 10 cm band above their robust minimum (2nd area percentile); vertex z's
  1st percentile when the mesh has no upward faces.
"""

from __future__ import annotations

import math

import numpy as np

from cgb.geometry.pose import rot_z

HORIZONTAL_NORMAL_MAX_Z = 0.2
"""|n_z| below which a unit face normal counts as horizontal (a wall-like face)."""
UP_NORMAL_MIN_Z = 0.9
"""n_z above which a face counts as upward facing (floor-like)."""
FLOOR_BAND = 0.10
"""Height band (metres) above the robust minimum searched for the floor."""


def _face_normals(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit normals (F, 3), areas (F,) and centroids (F, 3) of the triangles."""
    tri = np.asarray(vertices, dtype=np.float64)[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-12
    unit = np.zeros_like(n)
    unit[ok] = n[ok] / norm[ok, None]
    return unit, norm / 2, tri.mean(axis=1)


def wall_yaw(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Dominant wall heading folded into [-45, 45) degrees, in radians."""
    unit, area, _ = _face_normals(vertices, faces)
    sel = (np.abs(unit[:, 2]) < HORIZONTAL_NORMAL_MAX_Z) & (area > 0)
    if not np.any(sel):
        return 0.0
    heading = np.arctan2(unit[sel, 1], unit[sel, 0])
    w = area[sel] * np.hypot(unit[sel, 0], unit[sel, 1])
    folded = 4.0 * heading  # period 90 degrees -> period 360 degrees
    bins = 720
    hist, edges = np.histogram(np.mod(folded, 2 * np.pi), bins=bins, range=(0, 2 * np.pi), weights=w)
    smooth = hist + 0.5 * (np.roll(hist, 1) + np.roll(hist, -1))
    peak = (edges[np.argmax(smooth)] + edges[np.argmax(smooth) + 1]) / 2
    est = peak
    # Refine: area-weighted circular mean of the votes within +-2, then +-0.5 degrees (unfolded)
    # of the estimate, so slightly turned furniture does not pull the walls' direction.
    for half_width_deg in (2.0, 0.5):
        near = np.abs(np.angle(np.exp(1j * (folded - est)))) < math.radians(4 * half_width_deg)
        if np.any(near):
            est = float(np.angle(np.sum(w[near] * np.exp(1j * folded[near]))))
    angle = est / 4.0  # in (-45, 45] degrees
    return _wrap_quarter(angle)


def _wrap_quarter(angle: float) -> float:
    """Fold ``angle`` (radians) into [-pi/4, pi/4)."""
    q = math.pi / 2
    return (angle + q / 2) % q - q / 2


def floor_height(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Height of the floor (metres) in the mesh's own z."""
    unit, area, cent = _face_normals(vertices, faces)
    up = (unit[:, 2] > UP_NORMAL_MIN_Z) & (area > 0)
    if not np.any(up):
        return float(np.percentile(np.asarray(vertices)[:, 2], 1.0))
    z, w = cent[up, 2], area[up]
    order = np.argsort(z)
    z, w = z[order], w[order]
    cum = np.cumsum(w) / w.sum()
    z_lo = z[np.searchsorted(cum, 0.02)]
    band = (z >= z_lo) & (z <= z_lo + FLOOR_BAND)
    zb, wb = z[band], w[band]
    cb = np.cumsum(wb) / wb.sum()
    return float(zb[np.searchsorted(cb, 0.5)])


def standardizing_transform(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(4, 4) float64 map from the mesh's native frame to T_s (rotation about z + shift)."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    yaw = wall_yaw(v, faces)
    r = rot_z(-yaw)  # turn the walls onto the axes
    rv = v @ r.T
    lo, hi = rv.min(axis=0), rv.max(axis=0)
    floor = floor_height(rv, faces)
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = [-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -floor]
    return m


def z_yaw(m: np.ndarray) -> float:
    """Rotation of a 4x4 transform about z, radians (heading of its x axis)."""
    return math.atan2(float(m[1, 0]), float(m[0, 0]))
