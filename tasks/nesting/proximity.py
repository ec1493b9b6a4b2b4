"""Exact proximity kernels for triangle surfaces (float64): point-mesh distance, surface-surface
distance, winding numbers. Candidate pairs are pruned with KD-trees and a proven upper bound, so the
results are exact (up to floating point) yet fast for papermeshes of hundreds to thousands of faces.
"""

from __future__ import annotations

from itertools import chain

import numpy as np
from scipy.spatial import cKDTree

from nestcraft.geometry.distance import closest_on_triangles
from nestcraft.geometry.measure import cross
from nestcraft.meshcheck import triangles_intersect
from nestcraft.tolerances import TOL

_CHUNK = 200_000  # pair rows per vectorised batch
_UB_SLACK = 1e-9  # relative room of a vertex-pair distance as an upper bound of a face-pair distance
_LB_ROOM = 1e-9  # room (relative to the coordinates) of a sphere gap as a lower bound of a computed distance
_FIRST_PAIRS = 64  # pairs with the closest spheres whose distances bound the gap before the others are pruned


def _face_spheres(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tri = V[F]
    center = tri.mean(axis=1)
    radius = np.linalg.norm(tri - center[:, None], axis=2).max(axis=1)
    return center, radius


class PointMeshQuery:
    """Exact closest points on one triangle mesh, for many queries: the KD-trees and face spheres are built once.

    V : (V, 3) float64; F : (F, 3) int64. Calling it gives what `point_mesh_distance` gives for that mesh.
    """

    def __init__(self, V: np.ndarray, F: np.ndarray):
        self.V, self.F = V, F
        center, radius = _face_spheres(V, F)
        self.vertex_tree = cKDTree(V[np.unique(F)])  # a vertex is a surface point: an upper bound
        self.center_tree = cKDTree(center)
        self.reach = radius.max() * (1 + TOL.search_slack)

    def __call__(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        V, F = self.V, self.F
        points = np.asarray(points, np.float64).reshape(-1, 3)
        ub, _ = self.vertex_tree.query(points, workers=1)
        lists = self.center_tree.query_ball_point(points, ub + self.reach + 1e-300, workers=1)
        counts = np.fromiter(map(len, lists), np.int64, len(points))
        pi = np.repeat(np.arange(len(points)), counts)
        fi = np.fromiter(chain.from_iterable(lists), np.int64, counts.sum())
        best = np.full(len(points), np.inf)
        closest = np.zeros_like(points)
        face = np.zeros(len(points), np.int64)
        order = np.lexsort((fi, pi))
        pi, fi = pi[order], fi[order]
        for lo in range(0, len(pi), _CHUNK):
            p, f = pi[lo : lo + _CHUNK], fi[lo : lo + _CHUNK]
            tri = V[F[f]]
            q = closest_on_triangles(points[p], tri[:, 0], tri[:, 1], tri[:, 2])
            d = np.linalg.norm(points[p] - q, axis=1)
            # per point minimum within this chunk (stable: first of equal distances)
            o = np.lexsort((d, p))
            first = np.concatenate([[True], p[o][1:] != p[o][:-1]])
            sel = o[first]
            better = d[sel] < best[p[sel]]
            tgt = p[sel][better]
            best[tgt], closest[tgt], face[tgt] = d[sel][better], q[sel][better], f[sel][better]
        return best, closest, face


def point_mesh_distance(points: np.ndarray, V: np.ndarray, F: np.ndarray):
    """Exact closest points on a triangle mesh (`PointMeshQuery` to query one mesh many times).

    Parameters
    ----------
    points : (P, 3) float64
    V : (V, 3) float64
    F : (F, 3) int64

    Returns
    -------
    distance : (P,) float64
    closest : (P, 3) float64
    face : (P,) int64, the face the closest point lies on
    """
    return PointMeshQuery(V, F)(points)


def winding_number(points: np.ndarray, V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(P,) float64 generalized winding number (1 inside, 0 outside an outward closed surface)."""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    out = np.zeros(len(points))
    tri = V[F]
    step = max(1, _CHUNK // max(len(F), 1))
    for lo in range(0, len(points), step):
        a = tri[None, :, 0] - points[lo : lo + step, None]
        b = tri[None, :, 1] - points[lo : lo + step, None]
        c = tri[None, :, 2] - points[lo : lo + step, None]
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        det = np.einsum("pfi,pfi->pf", a, cross(b, c))
        den = la * lb * lc + np.einsum("pfi,pfi->pf", a, b) * lc + np.einsum("pfi,pfi->pf", a, c) * lb
        den += np.einsum("pfi,pfi->pf", b, c) * la
        out[lo : lo + step] = 2 * np.arctan2(det, den).sum(axis=1) / (4 * np.pi)
    return out


def _segment_closest(p1, q1, p2, q2):
    """Closest points of segments p1q1 and p2q2 ((N, 3) each; Ericson 5.1.9, clamped): (N,) distance and the
    (N, 3) points on the first and on the second segment."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    tiny = np.finfo(float).tiny
    denom = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > TOL.parallel_eps * np.maximum(a * e, tiny), np.clip((b * f - c * e) / denom, 0, 1), 0.0)
        t = (b * s + f) / np.maximum(e, tiny)
        s_lo = np.clip(-c / np.maximum(a, tiny), 0, 1)
        s_hi = np.clip((b - c) / np.maximum(a, tiny), 0, 1)
        s = np.where(t < 0, s_lo, np.where(t > 1, s_hi, s))
        t = np.clip(t, 0, 1)
    c1, c2 = p1 + d1 * s[:, None], p2 + d2 * t[:, None]
    return np.linalg.norm(c1 - c2, axis=1), c1, c2


def _segment_distance(p1, q1, p2, q2):
    """(N,) float64: distance between segments p1q1 and p2q2."""
    return _segment_closest(p1, q1, p2, q2)[0]


# the 6 vertex-triangle and 9 edge-edge queries of a triangle pair, stacked so that each kernel runs once on
# 6N or 9N rows (per-call overhead dominated the repair's many small batches); the minimum over the stacked
# rows is taken in the plain loop's order, so ties pick the same closest points
_VT = [(k, side) for k in range(3) for side in (0, 1)]  # (corner, 0: a corner on b, 1: b corner on a)
_EE = [(k, j) for k in range(3) for j in range(3)]
_EA = np.array([k for k, _ in _EE])
_EB = np.array([j for _, j in _EE])


def _stacked_queries(ta: np.ndarray, tb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(15, N) distances and (15, N, 3) points on a and on b of every vertex-triangle and edge-edge query, in
    the order of the plain loop (per corner k: a's corner on b, b's corner on a, then a's edge k on b's edges)."""
    n = len(ta)
    at, bt = ta.transpose(1, 0, 2), tb.transpose(1, 0, 2)  # (3, N, 3) corners
    x = np.stack([at, bt], axis=1).reshape(6 * n, 3)  # corner k of a, corner k of b, ...
    t = np.stack([np.broadcast_to(tb, (3, n, 3, 3)), np.broadcast_to(ta, (3, n, 3, 3))], axis=1).reshape(6 * n, 3, 3)
    q = closest_on_triangles(x, t[:, 0], t[:, 1], t[:, 2])
    d_vt = np.linalg.norm(x - q, axis=1).reshape(3, 2, n)
    x, q = x.reshape(3, 2, n, 3), q.reshape(3, 2, n, 3)
    d_ee, c1, c2 = _segment_closest(at[_EA].reshape(-1, 3), at[(_EA + 1) % 3].reshape(-1, 3),
                                    bt[_EB].reshape(-1, 3), bt[(_EB + 1) % 3].reshape(-1, 3))
    d_ee, c1, c2 = d_ee.reshape(3, 3, n), c1.reshape(3, 3, n, 3), c2.reshape(3, 3, n, 3)
    d = np.concatenate([d_vt, d_ee], axis=1).reshape(15, n)
    on_a = np.concatenate([np.stack([x[:, 0], q[:, 1]], axis=1), c1], axis=1).reshape(15, n, 3)
    on_b = np.concatenate([np.stack([q[:, 0], x[:, 1]], axis=1), c2], axis=1).reshape(15, n, 3)
    return d, on_a, on_b


def triangle_pair_closest(ta: np.ndarray, tb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest points of triangles ta[i] and tb[i] ((N, 3, 3) each).

    Returns
    -------
    distance : (N,) float64, 0 where the triangles meet
    on_a, on_b : (N, 3) float64, a closest pair of points (for meeting triangles, the closest vertex-triangle
        or edge-edge pair, which is not a point they share)
    """
    ta, tb = np.asarray(ta, np.float64), np.asarray(tb, np.float64)
    n = len(ta)
    if n == 0:
        return np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))
    d, on_a, on_b = _stacked_queries(ta, tb)
    k = d.argmin(axis=0)  # the first of equal distances, as the plain loop's strict `<` keeps
    rows = np.arange(n)
    best = d[k, rows]
    return np.where(triangles_intersect(ta, tb), 0.0, best), on_a[k, rows], on_b[k, rows]


def close_face_pairs(VA: np.ndarray, FA: np.ndarray, VB: np.ndarray, FB: np.ndarray, reach: float):
    """Every face pair of surfaces A and B closer than `reach`, with its closest points.

    Returns
    -------
    face_a, face_b : (P,) int64
    distance : (P,) float64
    on_a, on_b : (P, 3) float64
    """
    ia, ib = _candidate_pairs(VA, FA, VB, FB, reach)
    d, pa, pb = triangle_pair_closest(VA[FA[ia]], VB[FB[ib]])
    near = d < reach
    return ia[near], ib[near], d[near], pa[near], pb[near]


def _candidate_pairs(VA: np.ndarray, FA: np.ndarray, VB: np.ndarray, FB: np.ndarray, reach: float,
                     with_bound: bool = False):
    """Face pairs (ia, ib) whose bounding spheres come within `reach`: a superset of the pairs closer than it,
    in (ia, ib) order; with `with_bound` also their spheres' gap (a lower bound of their distance)."""
    ca, ra = _face_spheres(VA, FA)
    cb, rb = _face_spheres(VB, FB)
    lists = cKDTree(cb).query_ball_point(ca, reach + ra + rb.max() * (1 + TOL.search_slack) + 1e-300, workers=1)
    counts = np.fromiter(map(len, lists), np.int64, len(FA))
    ia = np.repeat(np.arange(len(FA)), counts)
    ib = np.fromiter(chain.from_iterable(lists), np.int64, counts.sum())
    gap = np.linalg.norm(ca[ia] - cb[ib], axis=1) - ra[ia] - rb[ib]
    keep = gap <= reach * (1 + TOL.search_slack)
    if with_bound:
        return ia[keep], ib[keep], gap[keep]
    return ia[keep], ib[keep]


def _pair_distances(ta: np.ndarray, tb: np.ndarray) -> np.ndarray:
    """(N,) float64: `triangle_pair_distance` without the intersection test (the closest vertex-triangle or
    edge-edge distance)."""
    n = len(ta)
    at, bt = ta.transpose(1, 0, 2), tb.transpose(1, 0, 2)
    x = np.concatenate([at, bt]).reshape(6 * n, 3)
    t = np.concatenate([np.broadcast_to(tb, (3, n, 3, 3)), np.broadcast_to(ta, (3, n, 3, 3))]).reshape(6 * n, 3, 3)
    d_vt = np.linalg.norm(x - closest_on_triangles(x, t[:, 0], t[:, 1], t[:, 2]), axis=1).reshape(6, n)
    d_ee = _segment_distance(at[_EA].reshape(-1, 3), at[(_EA + 1) % 3].reshape(-1, 3),
                             bt[_EB].reshape(-1, 3), bt[(_EB + 1) % 3].reshape(-1, 3)).reshape(9, n)
    return np.minimum(d_vt.min(axis=0), d_ee.min(axis=0))


def triangle_pair_distance(ta: np.ndarray, tb: np.ndarray) -> np.ndarray:
    """(N,) float64: distance between triangles ta[i] and tb[i] ((N, 3, 3) each); 0 when they meet."""
    ta, tb = np.asarray(ta, np.float64), np.asarray(tb, np.float64)
    if len(ta) == 0:
        return np.zeros(0)
    return np.where(triangles_intersect(ta, tb), 0.0, _pair_distances(ta, tb))


def surface_gap(VA: np.ndarray, FA: np.ndarray, VB: np.ndarray, FB: np.ndarray) -> tuple[float, int, int]:
    """Exact minimum distance between two triangle surfaces and the face pair that attains it.

    Returns
    -------
    distance : 0.0 when the surfaces intersect or touch
    face_a, face_b : indices of a closest face pair
    """
    VA, VB = np.asarray(VA, np.float64), np.asarray(VB, np.float64)
    FA, FB = np.asarray(FA, np.int64), np.asarray(FB, np.int64)
    # any upper bound of the gap gives the same answer (the candidates are a superset of the pairs within it, in
    # the same (face_a, face_b) order, so the first closest pair is the same): the closest vertex pair's
    # distance, with room for rounding, is cheaper than the two point-mesh distances and nearly as tight
    ub = float(cKDTree(VB[np.unique(FB)]).query(VA[np.unique(FA)], workers=1)[0].min()) * (1 + _UB_SLACK)
    ia, ib, lb = _candidate_pairs(VA, FA, VB, FB, ub, with_bound=True)
    if len(ia) == 0:
        return np.inf, 0, 0
    d = np.full(len(ia), np.inf)  # the pairs' `triangle_pair_distance`, where it can be the smallest
    hit = np.zeros(len(ia), bool)
    for lo in range(0, len(ia), _CHUNK // 16):
        a, b = ia[lo : lo + _CHUNK // 16], ib[lo : lo + _CHUNK // 16]
        hit[lo : lo + len(a)] = triangles_intersect(VA[FA[a]], VB[FB[b]])
    # the distance kernels only where a pair's sphere gap does not rule it out: first the closest spheres, then
    # every pair whose gap is under the best distance found plus room for rounding (a skipped pair's distance
    # exceeds it), so the smallest distance and its first pair in (face_a, face_b) order are those of all pairs
    room = _LB_ROOM * max(float(np.abs(VA).max()), float(np.abs(VB).max()), np.finfo(float).tiny)
    d[hit] = 0.0
    if hit.any():  # the first pair at distance 0: a hit, or an earlier pair whose distance is exactly 0
        todo = np.flatnonzero((np.arange(len(ia)) < hit.argmax()) & (lb <= room))
        d[todo] = _chunked_distances(VA, FA, VB, FB, ia[todo], ib[todo])
    else:
        todo = np.argsort(lb, kind="stable")[: max(_FIRST_PAIRS, len(ia) // 8)]
        d[todo] = _chunked_distances(VA, FA, VB, FB, ia[todo], ib[todo])
        todo = np.flatnonzero(np.isinf(d) & (lb <= float(d.min()) + room))
        d[todo] = _chunked_distances(VA, FA, VB, FB, ia[todo], ib[todo])
    k = int(d.argmin())
    return float(d[k]), int(ia[k]), int(ib[k])


def _chunked_distances(VA, FA, VB, FB, ia: np.ndarray, ib: np.ndarray) -> np.ndarray:
    """(P,) `_pair_distances` of face pairs (ia, ib), in batches of bounded memory."""
    out = np.empty(len(ia))
    for lo in range(0, len(ia), _CHUNK // 16):
        a, b = ia[lo : lo + _CHUNK // 16], ib[lo : lo + _CHUNK // 16]
        out[lo : lo + len(a)] = _pair_distances(VA[FA[a]], VB[FB[b]])
    return out
