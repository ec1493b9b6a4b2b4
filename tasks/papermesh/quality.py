"""Quality enforcement on a coarse closed triangle mesh: edge flips, collapses, splits and vertex relaxation.

The operations keep the mesh closed, 2-manifold and of the same genus, and are accepted only when they
do not flip a face. They remove the slivers and short edges a papermesh must not have (every angle
>= TOL.min_angle_deg, every edge >= TOL.min_edge_mm at print scale) while keeping the vertices on
(or at their original offset from) the structure, and they restore the face count with edge splits
after collapses whenever the split edges stay long enough.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from nestcraft.geometry.distance import closest_on_triangles
from nestcraft.geometry.measure import triangle_angles

Project = Callable[[np.ndarray], np.ndarray]  # (N, 3) points -> (N, 3) closest structure points
SPLIT_FACTOR = 2.2  # only edges longer than this many minimum edges are split (halves keep a margin)


@dataclass(frozen=True)
class QualityLog:
    """What `enforce_quality` did."""

    flips: int
    collapses: int
    splits: int
    relaxed: int
    rounds: int


class EditableMesh:
    """A tiny mutable triangle mesh; adjacency is rebuilt on demand (meshes here have ~100s of faces)."""

    def __init__(self, V: np.ndarray, F: np.ndarray):
        self.V = [np.asarray(v, float) for v in V]
        self.F = [tuple(int(x) for x in f) for f in F]
        self.alive = [True] * len(self.F)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        F = np.array([f for f, a in zip(self.F, self.alive, strict=True) if a], np.int64).reshape(-1, 3)
        used, inv = np.unique(F, return_inverse=True)
        return np.array(self.V)[used], inv.reshape(-1, 3)

    def faces(self) -> list[int]:
        return [i for i, a in enumerate(self.alive) if a]

    def edge_faces(self) -> dict[tuple[int, int], list[int]]:
        out: dict[tuple[int, int], list[int]] = {}
        for i in self.faces():
            f = self.F[i]
            for k in range(3):
                u, v = f[k], f[(k + 1) % 3]
                out.setdefault((min(u, v), max(u, v)), []).append(i)
        return out

    def vertex_faces(self) -> dict[int, list[int]]:
        out: dict[int, list[int]] = {}
        for i in self.faces():
            for v in self.F[i]:
                out.setdefault(v, []).append(i)
        return out

    def neighbours(self, vf: dict[int, list[int]], v: int) -> set[int]:
        return {x for i in vf[v] for x in self.F[i]} - {v}


def _normal(p: np.ndarray) -> np.ndarray:
    n = np.cross(p[1] - p[0], p[2] - p[0])
    norm = np.linalg.norm(n)
    return n / norm if norm > 0 else n


def _min_angle(p: np.ndarray) -> float:
    a = triangle_angles(p, np.array([[0, 1, 2]]))
    return float(np.nan_to_num(a, nan=0.0).min())


def _tri(m: EditableMesh, f: tuple[int, int, int], moved: dict[int, np.ndarray] | None = None) -> np.ndarray:
    return np.array([moved[x] if moved and x in moved else m.V[x] for x in f])


def _ok_faces(m, new_faces, old_normal, moved=None, min_dot=0.2):
    """Min angle of `new_faces` if none of them flips against `old_normal`, else -1."""
    worst = np.pi
    for f in new_faces:
        p = _tri(m, f, moved)
        n = _normal(p)
        if np.linalg.norm(n) == 0 or np.dot(n, old_normal) < min_dot:
            return -1.0
        worst = min(worst, _min_angle(p))
    return worst


def _flip_pass(m: EditableMesh, project: Project, fidelity: float, min_angle: float) -> int:
    ef = m.edge_faces()
    vf = m.vertex_faces()
    touched: set[int] = set()
    face_angle: dict[int, float] = {}  # min angle of the faces not flipped yet (vertices stay put in this pass)

    def angle_of(i: int) -> float:
        if i not in face_angle:
            face_angle[i] = _min_angle(_tri(m, m.F[i]))
        return face_angle[i]

    cand = []
    for (u, v), fs in ef.items():
        worst = min(angle_of(i) for i in fs)
        if worst < min_angle:
            cand.append((worst, u, v))
    cand.sort()
    flips = 0
    for _, u, v in cand:
        fs = ef[(u, v)]
        if len(fs) != 2 or fs[0] in touched or fs[1] in touched:
            continue
        f1, f2 = (fs[0], fs[1]) if _has_directed(m.F[fs[0]], u, v) else (fs[1], fs[0])
        a = next(x for x in m.F[f1] if x not in (u, v))
        b = next(x for x in m.F[f2] if x not in (u, v))
        if a == b or b in m.neighbours(vf, a) or len(vf[u]) <= 3 or len(vf[v]) <= 3:
            continue
        new = [(u, b, a), (b, v, a)]
        old_n = _normal(_tri(m, m.F[f1])) + _normal(_tri(m, m.F[f2]))
        old_n /= max(np.linalg.norm(old_n), 1e-300)
        old_worst = min(angle_of(f1), angle_of(f2))  # neither is touched: both as when collected
        new_worst = _ok_faces(m, new, old_n)
        if new_worst <= old_worst + 1e-9:
            continue
        mids = np.array([(m.V[u] + m.V[v]) / 2, (m.V[a] + m.V[b]) / 2])
        d_old, d_new = np.linalg.norm(project(mids) - mids, axis=1)
        if d_new > max(d_old, fidelity):
            continue
        m.F[f1], m.F[f2] = new
        touched.update((f1, f2))
        vf = m.vertex_faces()
        flips += 1
    return flips


def _has_directed(f, u, v) -> bool:
    return any(f[k] == u and f[(k + 1) % 3] == v for k in range(3))


def _collapse(m: EditableMesh, u: int, v: int, project: Project, min_angle_floor: float, fidelity: float) -> bool:
    vf = m.vertex_faces()
    if len(vf) <= 4:
        return False
    shared = [i for i in vf[u] if v in m.F[i]]
    if len(shared) != 2:
        return False
    opp = {x for i in shared for x in m.F[i]} - {u, v}
    if m.neighbours(vf, u) & m.neighbours(vf, v) != opp or any(len(vf[x]) <= 3 for x in opp):
        return False
    ring = sorted(i for i in set(vf[u]) | set(vf[v]) if i not in shared)
    mid = (m.V[u] + m.V[v]) / 2
    offset = mid - project(mid[None])[0]
    anchors = project(np.array([m.V[u], m.V[v]]))
    allowed = max(_local_error(m, ring + shared, {}, project, anchors), fidelity)
    new = [tuple(v if x == u else x for x in m.F[i]) for i in ring]
    best, best_p = -1.0, None
    for p in (project(mid[None])[0] + 0.5 * offset, mid, m.V[u], m.V[v]):
        moved = {u: p, v: p}
        worst = np.pi
        for i, f in zip(ring, new, strict=True):
            w = _ok_faces(m, [f], _normal(_tri(m, m.F[i])), moved, min_dot=0.3)
            worst = min(worst, w)
            if w < 0:
                break
        if worst > best and _tris_error(np.array([_tri(m, f, moved) for f in new]), project, anchors) <= allowed:
            best, best_p = worst, p
    if best < min_angle_floor:
        return False
    m.V[v] = best_p
    for i in ring:
        m.F[i] = tuple(v if x == u else x for x in m.F[i])
    for i in shared:
        m.alive[i] = False
    return True


def _lengthen(m: EditableMesh, u: int, v: int, length: float, min_angle_floor: float) -> bool:
    """Push the endpoints of edge (u, v) apart along it to `length`, if no face flips or gets too thin."""
    d = m.V[v] - m.V[u]
    L = float(np.linalg.norm(d))
    if L == 0 or L >= length:
        return L >= length
    delta = (length - L) / 2 * d / L
    moved = {u: m.V[u] - delta, v: m.V[v] + delta}
    vf = m.vertex_faces()
    ring = sorted(set(vf[u]) | set(vf[v]))
    worst = min(_ok_faces(m, [m.F[i]], _normal(_tri(m, m.F[i])), moved, min_dot=0.3) for i in ring)
    if worst < min_angle_floor:
        return False
    m.V[u], m.V[v] = moved[u], moved[v]
    return True


def _split(m: EditableMesh, u: int, v: int, project: Project, min_angle: float, min_edge: float) -> bool:
    """Split edge (u, v) at its midpoint, moved halfway to the structure; only if the four new faces keep
    every angle >= min_angle and the two new edges >= min_edge."""
    ef = m.edge_faces()
    fs = ef[(min(u, v), max(u, v))]
    if len(fs) != 2:
        return False
    f1, f2 = (fs[0], fs[1]) if _has_directed(m.F[fs[0]], u, v) else (fs[1], fs[0])
    a = next(x for x in m.F[f1] if x not in (u, v))
    b = next(x for x in m.F[f2] if x not in (u, v))
    mid = (m.V[u] + m.V[v]) / 2
    p = project(mid[None])[0]
    p = p + 0.5 * (mid - p)  # a chord's midpoint lies inside convex parts: go halfway to the surface
    if min(np.linalg.norm(p - m.V[a]), np.linalg.norm(p - m.V[b])) < min_edge:
        return False
    k = len(m.V)
    new = [(u, k, a), (k, v, a), (v, k, b), (k, u, b)]
    m.V.append(p)
    n1, n2 = _normal(_tri(m, m.F[f1])), _normal(_tri(m, m.F[f2]))
    if min(_ok_faces(m, new[:2], n1), _ok_faces(m, new[2:], n2)) < min_angle:
        m.V.pop()
        return False
    m.F[f1], m.F[f2] = new[0], new[2]
    m.F.extend([new[1], new[3]])
    m.alive.extend([True, True])
    return True


def _relax_pass(m: EditableMesh, project: Project, vertices: set[int], fidelity: float) -> int:
    """Tangential moves of the given vertices towards their neighbours' centroid, kept when the ring's
    worst angle improves and its two-sided local error stays within max(old error, fidelity)."""
    vf = m.vertex_faces()
    relaxed = 0
    for v in sorted(vertices):
        ring = vf[v]
        c = np.mean([m.V[x] for x in sorted(m.neighbours(vf, v))], axis=0)
        old = m.V[v]
        n = np.sum([_normal(_tri(m, m.F[i])) for i in ring], axis=0)
        n /= max(np.linalg.norm(n), 1e-300)
        anchor = project(old[None])
        old_err = _local_error(m, ring, {}, project, anchor)
        best = min(_min_angle(_tri(m, m.F[i])) for i in ring)
        for t in (1.0, 0.5, 0.25):
            q = old + t * (c - old)
            q = q - np.dot(q - old, n) * n
            w = min(_ok_faces(m, [m.F[i]], _normal(_tri(m, m.F[i])), {v: q}, min_dot=0.5) for i in ring)
            if w > best + 1e-9 and _local_error(m, ring, {v: q}, project, anchor) <= max(old_err, fidelity):
                m.V[v] = q
                relaxed += 1
                break
    return relaxed


def _local_error(m: EditableMesh, ring: list[int], moved: dict, project: Project, anchors: np.ndarray) -> float:
    """Two-sided local error of a face ring: its corners, edge midpoints and centroids to the structure,
    and the `anchors` (structure points) to the ring."""
    return _tris_error(np.array([_tri(m, m.F[i], moved) for i in ring]), project, anchors)


def _tris_error(tri: np.ndarray, project: Project, anchors: np.ndarray) -> float:
    pts = np.concatenate([tri.reshape(-1, 3), (tri + tri[:, [1, 2, 0]]).reshape(-1, 3) / 2, tri.mean(axis=1)])
    out = float(np.linalg.norm(project(pts) - pts, axis=1).max())
    for p in anchors:
        P = np.repeat(p[None], len(tri), axis=0)
        q = closest_on_triangles(P, tri[:, 0], tri[:, 1], tri[:, 2])
        out = max(out, float(np.linalg.norm(P - q, axis=1).min()))
    return out


def enforce_quality(
    vertices: np.ndarray,
    faces: np.ndarray,
    project: Project,
    target_faces: int,
    min_angle_deg: float,
    min_edge: float,
    fidelity: float,
    max_rounds: int = 40,
) -> tuple[np.ndarray, np.ndarray, QualityLog]:
    """Remove slivers and short edges from a closed triangle mesh, keeping its topology.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64, closed 2-manifold
    project : closest points on the structure the mesh approximates
    target_faces : face count to keep (by splitting the longest edges after collapses), never exceeded
    min_angle_deg : smallest allowed triangle angle
    min_edge : shortest allowed edge, model units
    fidelity : distance to the structure (model units) that flips and moves may always reach

    Returns
    -------
    vertices : (V2, 3) float64
    faces : (F2, 3) int64, F2 <= max(F, target_faces)
    log : QualityLog
    """
    m = EditableMesh(vertices, faces)
    min_angle = np.radians(min_angle_deg)
    counts = dict(flips=0, collapses=0, splits=0, relaxed=0)
    rounds = 0
    while rounds < max_rounds:
        rounds += 1
        V, F = _live(m)
        ang = np.nan_to_num(triangle_angles(V, F), nan=0.0).min(axis=1)
        lengths = np.linalg.norm(V[F[:, [1, 2, 0]]] - V[F], axis=2)
        can_split = len(F) + 2 <= target_faces and lengths.max() >= SPLIT_FACTOR * min_edge
        if not (ang < min_angle).any() and not (lengths < min_edge).any() and not can_split:
            break
        changed = 0
        for name, step in (
            ("flips", lambda: _flip_pass(m, project, fidelity, min_angle)),
            ("collapses", lambda: _collapse_pass(m, project, min_angle, min_edge, fidelity)),
            ("relaxed", lambda: _lengthen_pass(m, min_angle, min_edge)),
            ("relaxed", lambda: _relax_bad(m, project, min_angle, fidelity)),
            ("splits", lambda: _split_to(m, target_faces, project, min_angle, min_edge)),
        ):
            n = step()
            counts[name] += n
            changed += n
        if not changed:
            break
    V, F = m.arrays()
    return V, F, QualityLog(counts["flips"], counts["collapses"], counts["splits"], counts["relaxed"], rounds)


def _collapse_pass(m: EditableMesh, project: Project, min_angle: float, min_edge: float, fidelity: float) -> int:
    """Collapse short edges, and the shortest edge of needles (one edge much shorter than the others)."""
    V, F = _live(m)
    ang = np.nan_to_num(triangle_angles(V, F), nan=0.0)
    lengths = np.linalg.norm(V[F[:, [1, 2, 0]]] - V[F], axis=2)
    todo = []
    for fi in np.flatnonzero((ang.min(axis=1) < min_angle) | (lengths.min(axis=1) < min_edge)):
        k = int(lengths[fi].argmin())
        others = np.delete(lengths[fi], k)
        if lengths[fi, k] < min_edge or lengths[fi, k] < 0.6 * others.min():
            todo.append((lengths[fi, k], int(F[fi, k]), int(F[fi, (k + 1) % 3])))
    done = 0
    for _, a, b in sorted(todo):
        alive = {x for i in m.faces() for x in m.F[i]}
        if a in alive and b in alive and _collapse(m, a, b, project, min_angle * 0.5, fidelity):
            done += 1
    return done


def _lengthen_pass(m: EditableMesh, min_angle: float, min_edge: float) -> int:
    """Lengthen short edges that could not be collapsed (e.g. a thin neck between grouped structures)."""
    V, F = _live(m)
    lengths = np.linalg.norm(V[F[:, [1, 2, 0]]] - V[F], axis=2)
    pairs = sorted(
        {(float(lengths[i, k]), *sorted((int(F[i, k]), int(F[i, (k + 1) % 3]))))
         for i, k in zip(*np.nonzero(lengths < min_edge), strict=True)}
    )
    return sum(_lengthen(m, a, b, min_edge * 1.05, min_angle * 0.5) for _, a, b in pairs)


def _relax_bad(m: EditableMesh, project: Project, min_angle: float, fidelity: float) -> int:
    """Relax the corners of faces with an angle under (or just at) the minimum."""
    V, F = _live(m)
    ang = np.nan_to_num(triangle_angles(V, F), nan=0.0).min(axis=1)
    gids = m.faces()
    bad = {m.F[gids[i]][k] for i in np.flatnonzero(ang < min_angle + 0.02) for k in range(3)}
    return _relax_pass(m, project, bad, fidelity)


def _split_to(m: EditableMesh, target_faces: int, project: Project, min_angle: float, min_edge: float) -> int:
    """Restore the face count by splitting the longest edges whose halves stay long enough."""
    done = 0
    while len(m.faces()) + 2 <= target_faces:
        V, F = _live(m)
        lengths = np.linalg.norm(V[F[:, [1, 2, 0]]] - V[F], axis=2)
        gids = m.faces()
        ok = False
        for flat in np.argsort(-lengths, axis=None, kind="stable")[:12]:
            fi, k = np.unravel_index(int(flat), lengths.shape)
            if lengths[fi, k] < SPLIT_FACTOR * min_edge:
                break
            f = m.F[gids[fi]]
            if _split(m, f[k], f[(k + 1) % 3], project, min_angle, min_edge):
                ok = True
                break
        if not ok:
            break
        done += 1
    return done


def _live(m: EditableMesh) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (all, by global index) and live faces with global indices."""
    return np.array(m.V), np.array([m.F[i] for i in m.faces()], np.int64).reshape(-1, 3)
