"""The section of a closed papermesh by a plane, as a sharp rim that the quality repair keeps.

`section_surface` returns the same closed surface with the plane section inserted as a chain of edges
(the rim): vertices near the plane are first snapped onto it (when that moves the surface by at most
`fidelity`), then the faces the plane crosses are split. Every face then lies on one side of the plane
(its corners are on the plane or strictly on that side). The cut leaves slivers and short edges where
the plane passes near vertices; edge flips, collapses and vertex moves remove them under constraints:
rim vertices stay exactly on the plane and merge only along the rim, no face mixes the two sides or lies
in the plane, the surface stays within `fidelity` of the uncut surface, and optional keep-out meshes
(the child inside a cavity) stay at a distance. The two halves then share the rim exactly.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from nestcraft.errors import BudgetError, NestingError
from nestcraft.tasks.cut.repair import move_within_limits, repair, rim_problems
from nestcraft.tasks.cut.rim import Limits, Reference, RimMesh, min_angle, min_edge

SNAP_REACH = 1.3  # a vertex is snapped when the plane crosses one of its edges this many min edges from it
SNAP_HEIGHT = 0.2  # ... or when it lies within this many min edges of the plane
LIFT = 0.25  # a lone vertex just through the plane is moved back this many min edges (or half way to its ring)
SPLIT_POSITIONS = (0.5, 0.4, 0.6, 0.33, 0.67)  # where a rim edge is split for the cap, along it
SLIDE_STEPS = (0.15, 0.25, 0.35, 0.45)  # how far (in rim edges) a rim vertex may slide away from a cap neighbour
SLIDE_MARGIN = 1.05  # ... to this many min edges from it


@dataclass(frozen=True)
class Section:
    """A closed surface with the plane section inserted and repaired."""

    vertices: np.ndarray  # (V, 3) float64; on-plane vertices satisfy n . x == offset to rounding
    faces: np.ndarray  # (F, 3) int64, orientation of the input
    on_plane: np.ndarray  # (V,) bool
    face_side: np.ndarray  # (F,) int8, +1 or -1
    loops: tuple[np.ndarray, ...]  # rim loops as vertex indices (closed, first vertex not repeated)
    snapped: int  # vertices moved onto the plane (or a dimple vertex back off it) before the cut
    log: dict  # counts of flips, collapses, moves, rounds
    min_angle_deg: float  # of the whole surface after the repair
    min_edge: float


def section_surface(ref: Reference, name: str) -> Section:
    """Insert the section by the plane of `ref` into its closed surface and repair the quality
    (`insert_section`, which raises, then `repair_section`, which does not).

    Parameters
    ----------
    ref : the uncut surface ((V, 3) float64, (F, 3) int64, closed, 2-manifold), the plane, the limits
    name : the surface, for error messages

    Raises
    ------
    NestingError
        the plane misses the surface, touches it at a vertex or along an edge, or contains a face.
    BudgetError
        the plane clips the surface: a section loop too short for three edges of the minimum length.
    """
    return repair_section(insert_section(ref, name))


@dataclass(frozen=True)
class Inserted:
    """A surface with the plane section inserted, not yet repaired (`insert_section`)."""

    mesh: RimMesh  # repaired in place by `repair_section`
    ref: Reference
    snapped: np.ndarray  # (V,) bool: input vertices moved onto the plane


def insert_section(ref: Reference, name: str) -> Inserted:
    """The checks and the cut of `section_surface`: every error it raises, before the (costly) repair."""
    V0, F0, n, offset, limits = ref.V0, ref.F0, ref.n, ref.c, ref.limits
    V, on, snapped = _snap(V0, F0, n, offset, limits, ref)
    while True:
        m = _cut(V, F0, on, n, offset, name)
        bad = rim_problems(m)
        if not bad:
            break
        moved = [v for v in bad if v < len(V0) and snapped[v]]
        if not moved:
            raise NestingError(f"the cut plane touches the surface at a vertex ({len(bad)} vertices)", name)
        V[moved] = V0[moved]
        snapped[moved] = on[moved] = False
    Vc, Fc, plane = _compact(m)
    for lp in _loops(Fc, plane):
        perimeter = float(np.linalg.norm(Vc[lp] - Vc[np.roll(lp, -1)], axis=1).sum())
        if perimeter < 3 * limits.min_edge:
            raise BudgetError(f"the plane clips the surface: a section loop is {perimeter * limits.mm_per_unit:.1f} "
                              f"mm around, too short for three {limits.min_edge * limits.mm_per_unit:.1f} mm edges",
                              name)
    return Inserted(m, ref, snapped)


def repair_section(inserted: Inserted) -> Section:
    """Repair the quality around the inserted section (in place) and return the Section."""
    m, snapped = inserted.mesh, inserted.snapped
    log = repair(m, inserted.ref)
    Vr, Fr, plane = _compact(m)
    side = np.array([m.face_side(i) for i in m.faces()], np.int8)
    tris = Vr[Fr]
    return Section(Vr, Fr, plane, side, _loops(Fr, plane), int(snapped.sum()), log,
                   float(np.degrees(min_angle(tris))), min_edge(tris))


def _snap(V0, F0, n, c, limits: Limits, ref: Reference):
    """Move vertices near the plane onto it (perpendicularly, with an outward offset if keep-outs need one),
    nearest first, when the surface moves by at most the fidelity and no face would lie in the plane; a
    vertex whose neighbours all lie across the plane (a dimple) is moved back across instead."""
    V = V0.copy()
    d = V @ n - c
    scale = max(float(np.abs(V).max()), 1e-300)
    exact = np.abs(d) <= 1e-12 * scale
    V[exact] -= d[exact, None] * n
    d[exact] = 0.0
    snapped = np.zeros(len(V), bool)
    vf: dict[int, list[int]] = {}
    for i, f in enumerate(F0):
        for v in f:
            vf.setdefault(int(v), []).append(i)
    reach = np.full(len(V), np.inf)
    e = np.concatenate([F0[:, [0, 1]], F0[:, [1, 2]], F0[:, [2, 0]]])
    cross = d[e[:, 0]] * d[e[:, 1]] < 0
    for a, b in e[cross]:
        t = d[a] / (d[a] - d[b])
        L = np.linalg.norm(V[b] - V[a])
        reach[a] = min(reach[a], t * L)
        reach[b] = min(reach[b], (1 - t) * L)
    cand = np.flatnonzero(((reach < SNAP_REACH * limits.min_edge) | (np.abs(d) < SNAP_HEIGHT * limits.min_edge))
                          & (d != 0))
    for v in cand[np.argsort(np.abs(d[cand]), kind="stable")]:
        ring = vf[int(v)]
        nd = d[np.setdiff1d(np.unique(F0[ring]), [v])]
        nd = nd[nd != 0]
        lift = len(nd) > 0 and bool((np.sign(nd) == -np.sign(d[v])).all())  # a dimple through the plane
        if not lift and any(sum(d[x] == 0 for x in F0[i] if x != v) == 2 for i in ring):
            continue  # a face would lie in the plane
        target = -np.sign(d[v]) * min(LIFT * limits.min_edge, 0.5 * np.abs(nd).min()) if lift else 0.0
        nu = np.sum([_face_normal(V[F0[i]]) for i in ring], axis=0)
        nu -= (nu @ n) * n
        nu /= max(float(np.linalg.norm(nu)), 1e-300)
        for shift in (0.0, *ref.shifts):
            p = V[v] + shift * nu
            p -= (p @ n - c - target) * n
            tris = V[F0[ring]]
            tris[F0[ring] == v] = p
            if ref.error(tris, V0[v][None]) <= limits.fidelity and ref.clear(tris):
                V[v], d[v] = p, target
                snapped[v] = True
                break
    return V, d == 0, snapped


def _face_normal(t: np.ndarray) -> np.ndarray:
    nn = np.cross(t[1] - t[0], t[2] - t[0])
    return nn / max(float(np.linalg.norm(nn)), 1e-300)


def _cut(V, F, on, n, c, name) -> RimMesh:
    """Split the faces the plane crosses (`on`: vertices on it); new vertices lie on it, orientation is kept."""
    d = np.where(on, 0.0, V @ n - c)
    if (d > 0).sum() == 0 or (d < 0).sum() == 0:
        raise NestingError("the cut plane does not cross the surface", name)
    Vl = [v for v in V]
    plane = list(d == 0)
    cache: dict[tuple[int, int], int] = {}

    def point(u, v):
        key = (min(u, v), max(u, v))
        if key not in cache:
            p = V[u] + d[u] / (d[u] - d[v]) * (V[v] - V[u])
            cache[key] = len(Vl)
            Vl.append(p - (p @ n - c) * n)
            plane.append(True)
        return cache[key]

    out = []
    for f in F:
        s = np.sign(d[f])
        if s.min() >= 0 or s.max() <= 0:
            if (s == 0).all():
                raise NestingError("the cut plane contains a face of the surface", name)
            out.append(tuple(f))
            continue
        k0 = next(k for k in range(3) if s[k] == 0) if (s == 0).any() else None
        if k0 is not None:  # through a vertex: two triangles
            a, b, cc = f[k0], f[(k0 + 1) % 3], f[(k0 + 2) % 3]
            p = point(b, cc)
            out += [(a, b, p), (a, p, cc)]
            continue
        k = next(k for k in range(3) if s[k] != s[(k + 1) % 3] and s[k] != s[(k + 2) % 3])  # the lone corner
        a, b, cc = f[k], f[(k + 1) % 3], f[(k + 2) % 3]
        p, q = point(a, b), point(a, cc)
        out.append((a, p, q))
        out += _best_split(Vl, p, b, cc, q)
    return RimMesh(Vl, out, plane, n, c)


def _best_split(V, p, b, c, q):
    """The diagonal of quad (p, b, c, q) that gives the larger smallest angle."""
    one = [(p, b, c), (p, c, q)]
    two = [(p, b, q), (q, b, c)]
    worst = [min_angle(np.array([[V[x] for x in t] for t in opt])) for opt in (one, two)]
    return one if worst[0] >= worst[1] else two


def _compact(m: RimMesh):
    F = np.array([m.F[i] for i in m.faces()], np.int64).reshape(-1, 3)
    used, inv = np.unique(F, return_inverse=True)
    return np.array(m.V)[used], inv.reshape(-1, 3), np.array(m.plane)[used]


def _loops(F: np.ndarray, plane: np.ndarray) -> tuple[np.ndarray, ...]:
    """Rim loops: chains of edges with both ends on the plane, each vertex once, lowest index first."""
    e = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    e = np.unique(e[plane[e[:, 0]] & plane[e[:, 1]]], axis=0)
    nbr: dict[int, list[int]] = {}
    for a, b in e:
        nbr.setdefault(int(a), []).append(int(b))
        nbr.setdefault(int(b), []).append(int(a))
    seen: set[int] = set()
    loops = []
    for start in sorted(nbr):
        if start in seen:
            continue
        loop, prev, cur = [start], -1, start
        seen.add(start)
        while True:
            nxt = min(x for x in nbr[cur] if x != prev) if prev >= 0 else min(nbr[cur])
            if nxt == start:
                break
            loop.append(nxt)
            seen.add(nxt)
            prev, cur = cur, nxt
        loops.append(np.array(loop, np.int64))
    return tuple(loops)


def split_rim_edge(section: Section, a: int, b: int, limits: Limits) -> Section | None:
    """Insert a vertex on rim edge (a, b) and split its two side faces there, if the four new faces meet
    the angle and edge limits (tried at the middle, then off-centre). The rim edge is straight, so the
    surface does not change. None when no position works."""
    V, F = section.vertices, section.faces
    two = np.flatnonzero((F == a).any(axis=1) & (F == b).any(axis=1))
    if len(two) != 2 or not (section.on_plane[a] and section.on_plane[b]):
        return None
    new_index = len(V)
    for t in SPLIT_POSITIONS:
        p = (1 - t) * V[a] + t * V[b]
        Vn = np.vstack([V, p])
        rows = []
        for i in two:
            f = list(F[i])
            k = next(j for j in range(3) if {f[j], f[(j + 1) % 3]} == {a, b})
            u, w, x = f[k], f[(k + 1) % 3], f[(k + 2) % 3]
            rows += [(u, new_index, x), (new_index, w, x)]
        tris = Vn[np.array(rows)]
        if np.degrees(min_angle(tris)) >= limits.min_angle_deg and min_edge(tris) >= limits.min_edge:
            keep = np.ones(len(F), bool)
            keep[two] = False
            Fn = np.vstack([F[keep], np.array(rows, np.int64)])
            side = np.r_[section.face_side[keep], np.repeat(section.face_side[two], 2)].astype(np.int8)
            plane = np.r_[section.on_plane, True]
            loops = tuple(_insert_between(lp, a, b, new_index) for lp in section.loops)
            return dataclasses.replace(section, vertices=Vn, faces=Fn, on_plane=plane, face_side=side, loops=loops)
    return None


def _insert_between(loop: np.ndarray, a: int, b: int, x: int) -> np.ndarray:
    n = len(loop)
    for k in range(n):
        if {int(loop[k]), int(loop[(k + 1) % n])} == {a, b}:
            return np.insert(loop, k + 1, x)
    return loop


def slide_rim_vertex(section: Section, ref: Reference, v: int, partner: np.ndarray, others: np.ndarray
                     ) -> Section | None:
    """Move rim vertex v along the section, the least that puts it `ref.limits.min_edge` (with a margin)
    from the point `partner`, preferring positions that clear every point of `others` ((K, 3) float64: the
    other rim vertices) too, if its side faces stay within the limits and the fidelity. None if no
    position works."""
    lim = ref.limits
    loop = next(lp for lp in section.loops if (lp == v).any())
    k = int(np.flatnonzero(loop == v)[0])
    V = section.vertices
    others = np.asarray(others, float).reshape(-1, 3)
    reach = SLIDE_MARGIN * lim.min_edge
    cands = []
    for w in (int(loop[k - 1]), int(loop[(k + 1) % len(loop)])):
        for t in SLIDE_STEPS:
            q = ref.on_section(V[v] + t * (V[w] - V[v]))
            if np.linalg.norm(q - partner) >= reach:
                crowded = bool(len(others)) and np.linalg.norm(others - q, axis=1).min() < reach
                cands.append((crowded, float(np.linalg.norm(q - V[v])), t, w, q))
    m = RimMesh(V, section.faces, section.on_plane, ref.n, ref.c)
    for *_, q in sorted(cands, key=lambda x: x[:4]):
        if move_within_limits(m, ref, v, q):
            Vn = V.copy()
            Vn[v] = m.V[v]
            return dataclasses.replace(section, vertices=Vn)
    return None
