"""Symmetric least-squares refinement of a coarse mesh's vertex positions against its structure.

Quadric decimation fits the coarse mesh to the wrap, not to the structure, and the wrap bridges deep
concavities (fissures). Here structure samples are matched to their closest coarse-surface points and
coarse-surface samples to their closest structure points; with these correspondences fixed (as
barycentric combinations of coarse vertices) one damped linear least-squares solve moves all vertices
(an ICP / Gauss-Newton step), and the matching is redone. Residuals larger than the mean get extra
weight so the worst (Hausdorff) regions move most. Steps that would flip a face, thin an angle or an
edge below a floor, or create a self-intersection are damped, then undone per vertex.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve
from scipy.spatial import cKDTree

from nestcraft.geometry.distance import barycentric, closest_on_triangles
from nestcraft.geometry.measure import edge_lengths, face_normals, triangle_angles
from nestcraft.meshcheck import self_intersecting_faces
from nestcraft.tasks.papermesh.shrinkwrap import SurfaceSample, sample_surface
from nestcraft.tolerances import TOL

EMPHASIS = 3.0  # residual weight 1 + (d / mean d) ** EMPHASIS: larger values chase the Hausdorff distance


def closest_faces(points: np.ndarray, V: np.ndarray, F: np.ndarray, k: int = 6, points_max: float | None = None,
                  normal: np.ndarray | None = None):
    """Closest point on a coarse mesh for many points, among the `k` faces with the nearest centroids.

    Exact for faces of similar size (the coarse meshes refined here); otherwise a close upper bound.
    The candidates are measured nearest centroid first; a candidate whose bounding sphere (about its
    centroid) or plane lies farther than the best distance so far, with `TOL.geometric_eps` of the
    coordinates' scale to spare, cannot be strictly closer and is not measured: the result is the same as
    measuring all `k` (Colin27's hippocampus: 25 % of the candidates skipped by the spheres, 67 % with the
    planes too; its 40 calls 0.97 -> ~0.5 CPU s). `points_max`: `np.abs(points).max()` when the caller knows it
    (the fit asks with the same points every round); `normal`: `face_normals(V, F)` when it does.

    Returns
    -------
    closest : (P, 3) float64
    face : (P,) int64
    """
    k = min(k, len(F))
    tris = V[F]
    centroid = tris.mean(axis=1)
    radius = np.sqrt(((tris - centroid[:, None]) ** 2).sum(axis=2).max(axis=1))
    gap, cand = cKDTree(centroid).query(points, k=k, workers=1)
    cand, gap = cand.reshape(len(points), k), gap.reshape(len(points), k)
    if points_max is None:
        points_max = float(np.abs(points).max(initial=0.0))
    slack = TOL.geometric_eps * (points_max + float(np.abs(V).max(initial=0.0)) + 1.0)
    best = np.full(len(points), np.inf)
    out = np.zeros_like(points)
    face = np.zeros(len(points), np.int64)
    if normal is None:
        normal = face_normals(V, F)  # (0, 0, 0) for a degenerate face: its plane gives no bound
    for j in range(k):
        c = cand[:, j]
        lower = gap[:, j] - radius[c]  # the face's bounding sphere and its plane: both <= its distance
        if j:
            plane = np.abs(np.einsum("ij,ij->i", points - tris[c, 0], normal[c]))
            lower = np.maximum(lower, plane)
        lower -= slack  # despite rounding
        rows = np.flatnonzero(~((lower > 0) & (lower * lower > best)))
        if not len(rows):
            continue
        c = cand[rows, j]
        tri = tris[c]
        p = points[rows]
        q = closest_on_triangles(p, tri[:, 0], tri[:, 1], tri[:, 2])
        d = np.einsum("ij,ij->i", p - q, p - q)
        better = d < best[rows]
        r = rows[better]
        best[r], out[r], face[r] = d[better], q[better], c[better]
    return out, face


def refine_fit(
    vertices: np.ndarray,
    faces: np.ndarray,
    structure: SurfaceSample,
    iterations: int = 8,
    n_structure: int = 10_000,
    min_angle_deg: float = 5.0,
    damping: float = 0.3,
    min_edge: float = 0.0,
    seed: int = 0,
    self_intersections: np.ndarray | None = None,
) -> np.ndarray:
    """Move the vertices of a coarse closed mesh to reduce its symmetric distance to the structure.

    Each iteration fixes the correspondences (structure samples -> closest coarse face point, coarse
    samples -> closest structure point, as barycentric combinations of coarse vertices) and solves the
    weighted linear least-squares problem for all vertex positions at once, damped towards the current
    positions (an ICP / Gauss-Newton step).

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    structure : dense sample of the structure (with closest-point queries)
    iterations : correspondence / solve rounds
    n_structure : structure samples used (a fixed, evenly strided subset)
    min_angle_deg, min_edge : a vertex step that makes an angle or edge of its faces smaller than
        these (or than before, if that was smaller already) is undone
    damping : weight of the current positions relative to the mean data weight per vertex
    self_intersections : (F,) bool, the self-intersecting faces of `vertices` when the caller knows them
        (`meshcheck.self_intersecting_faces`); each round's test of the accepted positions is passed on too

    Returns
    -------
    vertices : (V, 3) float64, same connectivity
    """
    V = np.array(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    step = max(1, len(structure.points) // n_structure)
    S = structure.points[::step]
    floor = np.radians(min_angle_deg)
    si = self_intersections
    S_max = float(np.abs(S).max(initial=0.0))
    measures = None  # face_measures of V, when the last step's test left them
    for it in range(iterations):
        if measures is None:
            measures = face_measures(V, F)
        q, f = closest_faces(S, V, F, points_max=S_max, normal=measures[0])
        own = sample_surface(V, F, max(2000, 40 * len(F)), seed=seed + it + 1, tree=False)
        target, _ = structure.closest(own.points)
        points = np.concatenate([q, own.points])
        face = np.concatenate([f, own.face_index])
        goal = np.concatenate([S, target])
        V, si, measures = _guarded(V, _solve(V, F, points, face, goal, damping), F, floor, min_edge, si, measures)
    return V


def _solve(V, F, points, face, goal, damping):
    """Least-squares vertex positions so that each point's barycentric image moves to its goal."""
    d = np.linalg.norm(goal - points, axis=1)
    w = 1.0 + (d / max(d.mean(), np.finfo(float).tiny)) ** EMPHASIS
    tri = V[F[face]]
    b = barycentric(points, tri[:, 0], tri[:, 1], tri[:, 2])
    b /= np.maximum(b.sum(axis=1, keepdims=True), np.finfo(float).tiny)
    sw = np.sqrt(w)
    rows = np.repeat(np.arange(len(points)), 3)
    A = sp.csr_matrix(((b * sw[:, None]).ravel(), (rows, F[face].ravel())), shape=(len(points), len(V)))
    M = (A.T @ A).tocsc()
    diag = M.diagonal()
    mu = damping * (diag[diag > 0].mean() if (diag > 0).any() else 1.0)
    lhs = M + sp.identity(len(V), format="csc") * mu
    rhs = A.T @ (goal * sw[:, None]) + mu * V
    return np.asarray(spsolve(lhs, rhs)).reshape(V.shape)


def face_measures(X: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(F, 3) unit normals, (F,) smallest angle (0 where degenerate) and (F,) shortest edge of each face: what
    `_guarded` tests of a step, and what the next step's test and `closest_faces` reuse."""
    return (face_normals(X, F), np.nan_to_num(triangle_angles(X, F), nan=0.0).min(axis=1),
            edge_lengths(X, F).min(axis=1))


def _guarded(old: np.ndarray, new: np.ndarray, F: np.ndarray, floor: float, min_edge: float = 0.0,
             si_old: np.ndarray | None = None, old_measures: tuple | None = None
             ) -> tuple[np.ndarray, np.ndarray | None, tuple | None]:
    """Damp, then undo, the moves of vertices whose faces would flip, get an angle under `floor` or an
    edge under `min_edge` (or under their old value, if that was smaller) or newly self-intersect.

    `si_old`: the self-intersecting faces of `old`, if known (else tested when first needed); `old_measures`:
    its `face_measures`, if known. Returns the positions, their self-intersecting faces when tested on the
    returned positions (else None) and their `face_measures` when known (else None): the next step's `si_old`
    and `old_measures` (Colin27's head, hippocampus and striatum: 14 % less CPU in this test; measuring only
    the halved vertices' faces again saved nothing more on meshes this small)."""
    n_old, old_min, old_edge = face_measures(old, F) if old_measures is None else old_measures
    tested: dict[str, np.ndarray] = {} if si_old is None else {"old": si_old}
    measured: list = [None]  # face_measures of the positions last tested

    def bad_faces(X):
        measured[0] = face_measures(X, F)
        normals, ang, edge = measured[0]
        flip = np.einsum("ij,ij->i", n_old, normals) < 0.5
        short = edge < np.minimum(min_edge, old_edge)
        bad = flip | short | (ang < np.minimum(floor, old_min))
        tested.pop("new", None)
        if bad.any():  # the cheap tests first; the intersection test only for an otherwise valid step
            return bad
        if "old" not in tested:
            tested["old"] = self_intersecting_faces(old, F)
        tested["new"] = self_intersecting_faces(X, F)
        return tested["new"] & ~tested["old"]

    for _ in range(8):
        bad = bad_faces(new)
        if not bad.any():
            return new, tested.get("new"), measured[0]
        idx = np.unique(F[bad])
        new[idx] = 0.5 * (new[idx] + old[idx])
    idx = np.unique(F[bad_faces(new)])
    new[idx] = old[idx]
    return new, None, None


def untangle(vertices: np.ndarray, faces: np.ndarray, rounds: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Smooth the vertices of self-intersecting faces (and their neighbours) towards their neighbours'
    mean until no face intersects; may leave intersections after `rounds`."""
    V = np.array(vertices, float)
    F = np.asarray(faces, np.int64)
    e = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    A = sp.csr_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(V), len(V)))
    A = sp.diags(1.0 / np.maximum(np.asarray(A.sum(axis=1)).ravel(), 1)) @ A
    for _ in range(rounds):
        hit = self_intersecting_faces(V, F)
        if not hit.any():
            break
        ring = np.unique(F[np.isin(F, np.unique(F[hit])).any(axis=1)])
        V[ring] = 0.5 * V[ring] + 0.5 * (A @ V)[ring]
    return V, F
