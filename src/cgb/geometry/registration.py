"""Rigid registration of point clouds: point-to-plane ICP, and surface normals of a depth image.

Used on both sides of the benchmark without sharing data: the benchmark measures
a rescan's registration error on walls and floor (``cgb.benchmark.disagreement``),
and CAG aligns a remembered view with today's view of the same pose
(``cgb.methods.cag.tolerance``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from cgb.geometry.camera import Intrinsics
from cgb.geometry.pose import Pose


def icp_point_to_plane(source: np.ndarray, target: np.ndarray, target_normals: np.ndarray, *,
                       iterations: int = 30, max_distance: float = 0.15, trim: float = 1.0) -> np.ndarray:
    """(4, 4) rigid transform moving ``source`` (N, 3) onto the surface of ``target`` (M, 3).

    Point-to-plane ICP with small-angle steps, solved by least squares (a direction
    the surfaces do not constrain, such as sliding along a lone wall, stays
    unmoved: the minimum-norm step). Pairs farther than ``max_distance`` metres
    are ignored (holes, things that moved); ``trim`` < 1 also keeps only that
    share of the closest pairs. ``target_normals`` (M, 3) are unit normals.
    """
    tree = cKDTree(np.asarray(target, np.float64))
    tgt = np.asarray(target, np.float64)
    nrm = np.asarray(target_normals, np.float64)
    total = np.eye(4)
    p = np.asarray(source, np.float64).reshape(-1, 3)
    for _ in range(iterations):
        d, j = tree.query(p, distance_upper_bound=max_distance)
        ok = np.isfinite(d)
        if trim < 1.0 and ok.sum() > 20:
            ok &= d <= np.quantile(d[ok], trim)
        if ok.sum() < 6:
            break
        s, q, n = p[ok], tgt[j[ok]], nrm[j[ok]]
        a = np.c_[np.cross(s, n), n]  # (K, 6): small rotation (rx, ry, rz) and translation
        b = -np.einsum("ij,ij->i", s - q, n)
        x, *_ = np.linalg.lstsq(a, b, rcond=1e-6)
        rx, ry, rz = x[:3]
        u, _, vt = np.linalg.svd(np.array([[1, -rz, ry], [rz, 1, -rx], [-ry, rx, 1]]))
        step = np.eye(4)
        step[:3, :3] = u @ vt  # the nearest rotation
        step[:3, 3] = x[3:]
        p = p @ step[:3, :3].T + step[:3, 3]
        total = step @ total
        if np.linalg.norm(x) < 1e-7:
            break
    return total


def depth_points_and_normals(depth: np.ndarray, intrinsics: Intrinsics, pose: Pose, *,
                             stride: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World points (N, 3), unit normals (N, 3) and (N, 2) pixel (u, v) of a depth image, every ``stride`` px.

    Normals come from the neighbours ``stride`` pixels away (central differences);
    pixels without depth, or with a neighbour without, or on a depth jump of more
    than 10% are left out.
    """
    d = np.asarray(depth, np.float64)
    h, w = d.shape
    vs, us = np.mgrid[stride:h - stride:stride, stride:w - stride:stride]
    z = d[vs, us]
    zl, zr, zu, zd = d[vs, us - stride], d[vs, us + stride], d[vs - stride, us], d[vs + stride, us]
    ok = (z > 0) & (zl > 0) & (zr > 0) & (zu > 0) & (zd > 0)
    ok &= (np.abs(zr - zl) < 0.1 * z) & (np.abs(zd - zu) < 0.1 * z)
    us, vs = us[ok], vs[ok]

    def back(uu: np.ndarray, vv: np.ndarray, zz: np.ndarray) -> np.ndarray:
        return intrinsics.backproject_pixels(uu, vv, zz, pose).astype(np.float64)

    p = back(us, vs, d[vs, us])
    dx = back(us + stride, vs, d[vs, us + stride]) - back(us - stride, vs, d[vs, us - stride])
    dy = back(us, vs + stride, d[vs + stride, us]) - back(us, vs - stride, d[vs - stride, us])
    n = np.cross(dx, dy)
    norm = np.linalg.norm(n, axis=1)
    good = norm > 1e-12
    return p[good], n[good] / norm[good, None], np.c_[us, vs][good]
