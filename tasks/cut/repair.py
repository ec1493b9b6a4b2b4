"""Quality repair of a closed surface around an inserted plane section (the rim), keeping the rim sharp.

Edge flips, collapses and vertex moves remove the slivers and short edges the cut leaves, each kept only
when it breaks no constraint: rim vertices stay exactly on the plane and merge only along the rim (each
keeps exactly two rim edges, each rim edge separates a face on either side), no face mixes the two sides
or lies in the plane, changed faces do not flip, the surface stays within `fidelity` of the uncut surface
(two-sided, on corners, edge midpoints and centroids), and keep-out meshes stay at their distance.
`tasks/papermesh/quality.py`'s `enforce_quality` has no such constraints (its `project` hook only scores a move),
so it would fold the rim into the side surface and lift the cap out of its plane.
"""

from __future__ import annotations

import itertools

import numpy as np

from nestcraft.geometry.measure import triangle_angles
from nestcraft.tasks.cut.rim import (
    Limits,
    Reference,
    RimMesh,
    face_min_angles,
    face_min_edges,
    min_angle,
    min_edge,
    unit_normal,
)

SIDE_MARGIN = 0.01  # off-plane vertices keep at least this many min edges from the plane
MIN_DOT = 0.3  # a changed face may turn its normal by at most ~73 degrees
NORMAL_ROOM = 1e-12  # batched normals' dot products this close to MIN_DOT get the exact per-face test
TINY_NORM2 = 1e-250  # ... as do faces whose squared normal may underflow
MAX_ROUNDS = 30
STALE_ROUNDS = 3  # the repair stops after this many rounds without fewer or less bad faces
NEEDLE = 0.6  # a face's shortest edge is collapsed when shorter than this share of the others
RIM_SLIDES = (0.1, 0.2, 0.35)  # rim vertices also try sliding these shares of a rim edge towards its end
AWAY = 2.0  # vertices closer than this many min edges to a neighbour also try moving away from it
STEPS = (1.0, 0.5, 0.25)  # shares of the way to a move's target that are tried
MAX_TRIALS = 10  # candidates per step that get the (costly) distance checks, best first
COLLAPSE_FLOOR = 0.5  # a collapse may leave angles down to this share of the limit (later steps raise them)
STALL_ROUNDS = 3  # a pass gives up when, over this many rounds, it fixed under STALL_FIXED of its bad faces,
STALL_FIXED = 0.1  # raised the worst face's share of the limits by under STALL_GAIN, and that share is still
STALL_GAIN = 0.05  # under STALL_FAR: the limits are out of reach (an edge limit longer than the surface allows:
STALL_FAR = 0.8  # faces all over it bad, each round moving vertices a little), so the rounds left are wasted


def rim_problems(m: RimMesh, vertices=None) -> list[int]:
    """On-plane vertices (of `vertices`, default all) where the plane does not cross the surface cleanly:
    a rim through a vertex needs exactly two rim edges, each between faces of opposite sides."""
    if vertices is not None and not len(vertices):
        return []  # nothing to check (a vertex move away from the rim)
    if vertices is None:
        ef, used = m.edge_faces(), {v for i in m.faces() for v in m.F[i]}
    else:  # only the faces at these vertices: every edge at one of them has all its faces there
        want, plane = set(vertices), m.plane
        ef, used = {}, set()
        for i in m.faces():
            f = m.F[i]
            if f[0] in want or f[1] in want or f[2] in want:
                used.update(f)
                for k in range(3):
                    u, v = f[k], f[(k + 1) % 3]
                    if plane[u] and plane[v]:
                        ef.setdefault((min(u, v), max(u, v)), []).append(i)
    rim: dict[int, int] = {}
    bad = set()
    for (u, v), fs in ef.items():  # edges at none of `vertices` may see only some of their faces: unused below
        if m.plane[u] and m.plane[v]:
            if len(fs) != 2 or m.face_side(fs[0]) * m.face_side(fs[1]) != -1:
                bad.update((u, v))
            rim[u] = rim.get(u, 0) + 1
            rim[v] = rim.get(v, 0) + 1
    cand = used if vertices is None else set(vertices) & used
    bad.update(v for v in cand if m.plane[v] and rim.get(v, 0) != 2)
    return sorted(bad & cand)


def repair(m: RimMesh, ref: Reference) -> dict[str, int]:
    """Flip, collapse and move until every angle and edge meets the limits, nothing changes, or the rounds
    show the limits out of reach (`_stalled`: then the second order below is not tried either).

    Vertex moves try their candidates in a fixed order first; if faces stay bad the repair starts over
    with the candidates in order of their local score, and keeps the better of the two (in place)."""
    start = m.snapshot()
    counts, stalled = _repair(m, ref, by_score=False)
    first_bad = _bad_faces(m, ref.limits)
    if not first_bad or stalled:
        return counts  # met, or out of reach: the second order of moves cannot close such a gap
    first = m.snapshot()
    m.restore(start)
    second, _ = _repair(m, ref, by_score=True)
    second_bad = _bad_faces(m, ref.limits)
    if (len(second_bad), -second_bad[0][0] if second_bad else 0) < (len(first_bad), -first_bad[0][0]):
        return second
    m.restore(first)
    return counts


def _repair(m: RimMesh, ref: Reference, by_score: bool) -> tuple[dict[str, int], bool]:
    """One pass of rounds; returns the counts and whether it gave up with the limits out of reach."""
    lim = ref.limits
    counts = dict(flips=0, collapses=0, moves=0, rounds=0)
    best, stale, seen = None, 0, []
    for _ in range(MAX_ROUNDS):
        bad = _bad_faces(m, lim)
        if not bad:
            break
        seen.append((len(bad), bad[0][0]))
        if _stalled(seen):
            return counts, True
        progress = (-len(bad), round(bad[0][0], 3))
        stale = 0 if best is None or progress > best else stale + 1
        best = progress if best is None else max(best, progress)
        if stale >= STALE_ROUNDS:
            break
        counts["rounds"] += 1
        changed = 0
        for name, step in (("flips", _flip_pass), ("collapses", _collapse_pass), ("moves", _move_pass)):
            k = step(m, ref, by_score) if step is _move_pass else step(m, ref)
            counts[name] += k
            changed += k
        if not changed:
            break
    return counts, False


def _stalled(seen: list[tuple[int, float]]) -> bool:
    """Whether the (bad faces, worst share) of the rounds so far show the limits out of reach (STALL_*)."""
    if len(seen) <= STALL_ROUNDS:
        return False
    (n0, w0), (n, w) = seen[-1 - STALL_ROUNDS], seen[-1]
    return n > (1 - STALL_FIXED) * n0 and w < min(w0 + STALL_GAIN, STALL_FAR)


def _bad_faces(m: RimMesh, lim: Limits) -> list[tuple[float, int]]:
    """(badness, face) for faces with an angle or edge under the limits, worst first."""
    floor = np.radians(lim.min_angle_deg)
    faces = m.faces()
    if not faces:
        return []
    tris = np.array(m.V)[np.array([m.F[i] for i in faces])]
    a, e = face_min_angles(tris), face_min_edges(tris)
    bad = np.flatnonzero((a < floor) | (e < lim.min_edge)).tolist()
    a, e = a.tolist(), e.tolist()  # Python floats, as before (the rounds compare `round` of them)
    return sorted((min(a[k] / floor, e[k] / lim.min_edge), faces[k]) for k in bad)


def _ring_state(m: RimMesh, ring: list[int], old_normals: dict[int, np.ndarray], moved: set[int],
                old_sides: dict[int, int], lim: Limits) -> np.ndarray | None:
    """The ring's triangles if its faces are valid after a change (sides, no flips, side margin), else None."""
    for v in moved:
        if not m.plane[v]:
            d = float(m.V[v] @ m.n - m.c)
            if np.sign(d) != old_sides[v] or abs(d) < SIDE_MARGIN * lim.min_edge:
                return None
        elif abs(float(m.V[v] @ m.n - m.c)) > 1e-9 * max(1.0, float(np.abs(m.V[v]).max())):
            return None
    tris = np.array([[m.V[x] for x in m.F[i]] for i in ring])
    side = {x: m.side(x) for i in ring for x in m.F[i]}  # `m.face_side`, each vertex's side computed once
    for i in ring:
        if len({side[x] for x in m.F[i]} - {0}) != 1:  # a face across the plane or in it
            return None
    # no flip: each face's `unit_normal` keeps MIN_DOT with its old one. The normals are batched; faces whose
    # batched dot product is within NORMAL_ROOM of MIN_DOT (or whose normal may underflow) get the exact
    # per-face test, so the outcome is that test's
    a, b = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    n = np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                  a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)  # unit_normal's arithmetic, before scaling
    if (n == 0).all(axis=1).any():
        return None  # a degenerate face (unit_normal gives the zero vector)
    norm2 = (n * n).sum(axis=1)
    dots = ((n / np.sqrt(norm2)[:, None]) * np.array([old_normals[i] for i in ring])).sum(axis=1)
    if ((dots < MIN_DOT - NORMAL_ROOM) & (norm2 >= TINY_NORM2)).any():
        return None
    for k in np.flatnonzero((np.abs(dots - MIN_DOT) <= NORMAL_ROOM) | (norm2 < TINY_NORM2)).tolist():
        nn = unit_normal(tris[k])
        if not np.any(nn) or nn @ old_normals[ring[k]] < MIN_DOT:
            return None
    return tris


def _moved_ring_states(m: RimMesh, ring: list[int], v: int, points: list[np.ndarray],
                       old_normals: dict[int, np.ndarray], old_side: int, lim: Limits) -> list[np.ndarray | None]:
    """`_ring_state(m, ring, old_normals, {v}, {v: old_side}, lim)` with v moved to each of `points`, for all of
    them in one batch (a vertex move tries tens of candidates on one ring; `m` is left as it is).

    The same values and outcomes as one call per point: v's own test is the same scalar arithmetic per point;
    the faces' sides do not depend on where v goes once it passed that test (it keeps its side, or stays on
    the plane), so they are tested once; the normals are the same elementwise arithmetic and row sums of
    three, and the faces near MIN_DOT get the same exact per-face test."""
    out: list[np.ndarray | None] = [None] * len(points)
    keep = []
    for k, q in enumerate(points):
        d = float(q @ m.n - m.c)
        if not m.plane[v]:
            if np.sign(d) != old_side or abs(d) < SIDE_MARGIN * lim.min_edge:
                continue
        elif abs(d) > 1e-9 * max(1.0, float(np.abs(q).max())):
            continue
        keep.append(k)
    if not keep:
        return out
    side = {x: m.side(x) for i in ring for x in m.F[i] if x != v}
    side[v] = 0 if m.plane[v] else old_side  # `m.side(v)` at any point that passed the test above
    for i in ring:
        if len({side[x] for x in m.F[i]} - {0}) != 1:  # a face across the plane or in it
            return out
    corners = [x for i in ring for x in m.F[i]]
    template = np.array([m.V[x] for x in corners]).reshape(len(ring), 3, 3)
    at_v = np.array(corners).reshape(len(ring), 3) == v
    tris = np.repeat(template[None], len(keep), axis=0)
    tris[:, at_v] = np.array([points[k] for k in keep], np.float64)[:, None]
    a, b = tris[:, :, 1] - tris[:, :, 0], tris[:, :, 2] - tris[:, :, 0]
    n = np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1], a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                  a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)  # (K, R, 3), as in `_ring_state`
    shape = n.shape[:2]
    norm2 = (n * n).reshape(-1, 3).sum(axis=1).reshape(shape)
    with np.errstate(divide="ignore", invalid="ignore"):  # degenerate faces: their candidates are refused below
        unit = n / np.sqrt(norm2)[..., None]
    old = np.array([old_normals[i] for i in ring])
    dots = (unit * old[None]).reshape(-1, 3).sum(axis=1).reshape(shape)
    degenerate = (n == 0).all(axis=2).any(axis=1)
    flipped = ((dots < MIN_DOT - NORMAL_ROOM) & (norm2 >= TINY_NORM2)).any(axis=1)
    exact = (np.abs(dots - MIN_DOT) <= NORMAL_ROOM) | (norm2 < TINY_NORM2)
    for j, k in enumerate(keep):
        if degenerate[j] or flipped[j]:
            continue
        t = tris[j]
        if any(not np.any(nn := unit_normal(t[r])) or nn @ old_normals[ring[r]] < MIN_DOT
               for r in np.flatnonzero(exact[j]).tolist()):
            continue
        out[k] = t
    return out


def _accept(m: RimMesh, ref: Reference, tris: np.ndarray, anchors: np.ndarray, plane_vertices) -> bool:
    return not rim_problems(m, plane_vertices) and ref.error(tris, anchors) <= ref.limits.fidelity and ref.clear(tris)


def _flip_pass(m: RimMesh, ref: Reference) -> int:
    """Flip an edge of each bad face (opposite its largest angle first) when both faces get better."""
    lim = ref.limits
    done = 0
    touched: set[int] = set()
    for _, fi in _bad_faces(m, lim):
        if fi in touched or not m.alive[fi]:
            continue
        f = m.F[fi]
        for k in np.argsort([-_corner(m, fi, j) for j in range(3)]):  # the edge opposite the largest angle first
            u, v = f[(k + 1) % 3], f[(k + 2) % 3]
            if _try_flip(m, ref, u, v):
                done += 1
                touched.update(m.vertex_faces().get(u, []))
                break
    return done


def _corner(m: RimMesh, fi: int, j: int) -> float:
    return float(np.nan_to_num(triangle_angles(m.tri(fi), np.array([[0, 1, 2]])), nan=0.0)[0, j])


def _try_flip(m: RimMesh, ref: Reference, u: int, v: int) -> bool:
    """Flip edge (u, v) unless it is a rim edge or the new edge would join two rim vertices."""
    if m.plane[u] and m.plane[v]:
        return False  # a rim edge
    ef = m.edge_faces()
    fs = ef.get((min(u, v), max(u, v)), [])
    if len(fs) != 2:
        return False
    f1, f2 = fs if _directed(m.F[fs[0]], u, v) else fs[::-1]
    a = next(x for x in m.F[f1] if x not in (u, v))
    b = next(x for x in m.F[f2] if x not in (u, v))
    vf = m.vertex_faces()
    if a == b or (min(a, b), max(a, b)) in ef or len(vf[u]) <= 3 or len(vf[v]) <= 3 or (m.plane[a] and m.plane[b]):
        return False
    old = np.array([m.tri(f1), m.tri(f2)])
    old_n = unit_normal(old[0]) + unit_normal(old[1])
    old_n /= max(np.linalg.norm(old_n), 1e-300)
    snap = m.snapshot()
    m.F[f1], m.F[f2] = (u, b, a), (b, v, a)
    tris = _ring_state(m, [f1, f2], {f1: old_n, f2: old_n}, set(), {}, ref.limits)
    if tris is None or min_angle(tris) <= min_angle(old) + 1e-9 or (
        min_edge(tris) < min(ref.limits.min_edge, min_edge(old))
    ) or not _accept(m, ref, tris, np.empty((0, 3)), [x for x in (u, v, a, b) if m.plane[x]]):
        m.restore(snap)
        return False
    return True


def _directed(f, u, v) -> bool:
    return any(f[k] == u and f[(k + 1) % 3] == v for k in range(3))


def _collapse_pass(m: RimMesh, ref: Reference) -> int:
    """Collapse the shortest edge of each bad face when it is short or the face is a needle."""
    lim = ref.limits
    done = 0
    for _, fi in _bad_faces(m, lim):
        if not m.alive[fi]:
            continue
        t = m.tri(fi)
        L = np.linalg.norm(t[[1, 2, 0]] - t, axis=1)
        f = m.F[fi]
        for k in np.argsort(L, kind="stable"):
            others = np.delete(L, k)
            if L[k] >= lim.min_edge and L[k] >= NEEDLE * others.min():
                break
            if _try_collapse(m, ref, f[k], f[(k + 1) % 3]):
                done += 1
                break
    return done


def _plane_point(m: RimMesh, p: np.ndarray) -> np.ndarray:
    return p - (p @ m.n - m.c) * m.n


def _try_collapse(m: RimMesh, ref: Reference, u: int, v: int) -> bool:
    """Collapse edge (u, v) into v, at the candidate position with the best smallest angle that passes.

    Rim vertices only merge along the rim (a rim-rim edge is a rim edge: chords are never created), and
    an off-plane vertex merging with a rim vertex lands on the plane."""
    lim = ref.limits
    vf = m.vertex_faces()
    if len(m.faces()) <= 4:
        return False
    shared = [i for i in vf[u] if v in m.F[i]]
    if len(shared) != 2:
        return False
    nbr = {x: {y for i in vf[x] for y in m.F[i]} - {x} for x in (u, v)}
    opp = {x for i in shared for x in m.F[i]} - {u, v}
    if nbr[u] & nbr[v] != opp or any(len(vf[x]) <= 3 for x in opp):
        return False
    pu, pv = m.V[u], m.V[v]
    if m.plane[u] and m.plane[v]:
        mid = (pu + pv) / 2
        cands = [pu, pv, mid, ref.on_section(mid)]
    elif m.plane[u] or m.plane[v]:
        w, o = (pu, pv) if m.plane[u] else (pv, pu)
        q = _plane_point(m, o)
        cands = [w, q, (w + q) / 2, ref.on_section(q)]
    else:
        mid = (pu + pv) / 2
        cands = [mid, pu, pv, ref.on_surface(mid)]
    plane = m.plane[u] or m.plane[v]
    ring = sorted(i for i in set(vf[u]) | set(vf[v]) if i not in shared)
    nu = outward(m, ring, plane)
    cands = [p + s * nu for p in cands for s in (0.0, *ref.shifts)]
    if plane:
        cands = [_plane_point(m, p) for p in cands]
    old_normals = {i: unit_normal(m.tri(i)) for i in ring}
    old_edges = [e for i in ring for e in _edges(m, i) if set(e) != {u, v}]
    floor_edge = min(lim.min_edge, min((np.linalg.norm(m.V[a] - m.V[b]) for a, b in old_edges), default=np.inf))
    sides = {v: m.side(v) if not plane else 0}
    anchors = np.array([ref.on_surface(pu), ref.on_surface(pv)])
    snap = m.snapshot()
    # the cheap tests for every candidate first (in one batch: the collapsed faces, v at each candidate), then
    # the distances in order of quality
    _collapse_apply(m, u, v, m.V[v], plane, ring, shared)
    states = _moved_ring_states(m, ring, v, [np.asarray(p, float) for p in cands], old_normals, sides[v], lim)
    m.restore(snap)
    valid = [(k, tris) for k, tris in enumerate(states) if tris is not None]
    scored = []
    if valid:
        both = np.concatenate([tris for _, tris in valid])  # `min_angle` and `min_edge` of each ring, batched
        angles = face_min_angles(both).reshape(len(valid), -1).min(axis=1).tolist()
        edges = face_min_edges(both).reshape(len(valid), -1).min(axis=1).tolist()
        floor_angle = COLLAPSE_FLOOR * np.radians(lim.min_angle_deg)
        scored = [(-a, k, tris) for (k, tris), a, e in zip(valid, angles, edges, strict=True)
                  if e >= floor_edge and a >= floor_angle]
    for _, k, tris in sorted(scored, key=lambda x: x[:2])[:MAX_TRIALS]:
        _collapse_apply(m, u, v, cands[k], plane, ring, shared)
        if _accept(m, ref, tris, anchors, [x for x in {v} | opp if m.plane[x]]):
            return True
        m.restore(snap)
    return False


def _collapse_apply(m, u, v, p, plane, ring, shared):
    m.V[v] = np.asarray(p, float)
    m.plane[v] = plane
    for i in ring:
        m.F[i] = tuple(v if x == u else x for x in m.F[i])
    for i in shared:
        m.alive[i] = False


def _edges(m: RimMesh, i: int) -> list[tuple[int, int]]:
    f = m.F[i]
    return [(f[k], f[(k + 1) % 3]) for k in range(3)]


def _move_pass(m: RimMesh, ref: Reference, by_score: bool) -> int:
    """Move the corners of bad faces towards their neighbours (rim vertices along the section)."""
    bad = sorted({v for _, i in _bad_faces(m, ref.limits) for v in m.F[i]})
    return sum(_try_move(m, ref, v, by_score) for v in bad)


def _try_move(m: RimMesh, ref: Reference, v: int, by_score: bool) -> bool:
    """Move v towards its neighbours' centre or away from a neighbour it is too close to, rim vertices also
    along the rim; rim vertices stay on the section, others on the surface, plus an outward offset when
    keep-outs are set. Kept when the ring's score (`_score`) improves and every constraint holds; the first
    MAX_TRIALS candidates that pass the cheap tests get the distance tests, in order or by score."""
    lim = ref.limits
    vf = m.vertex_faces()
    ring = vf[v]
    nbr = sorted({y for i in ring for y in m.F[i]} - {v})
    old = m.V[v]
    if m.plane[v]:
        rim = [x for x in nbr if m.plane[x]]
        base = [old + f * (m.V[r] - old) for r in rim for f in RIM_SLIDES]  # along the rim
        for target in ((m.V[rim[0]] + m.V[rim[1]]) / 2, np.mean([m.V[x] for x in nbr], axis=0)):
            base += [old + t * (target - old) for t in STEPS]
    else:
        c = np.mean([m.V[x] for x in nbr], axis=0)
        nn = np.sum([unit_normal(m.tri(i)) for i in ring], axis=0)
        nn /= max(np.linalg.norm(nn), 1e-300)
        base = [old + t * (c - ((c - old) @ nn) * nn - old) for t in STEPS]
    for x in nbr:  # away from close neighbours (short edges, needles), along the edge
        L = float(np.linalg.norm(old - m.V[x]))
        if 0 < L < AWAY * lim.min_edge:
            target = m.V[x] + (old - m.V[x]) * (max(1.05 * lim.min_edge, 1.5 * L) / L)
            base += [old + t * (target - old) for t in STEPS]
    old_score = _score(np.array([m.tri(i) for i in ring]), lim)
    old_normals = {i: unit_normal(m.tri(i)) for i in ring}
    sides = {v: m.side(v)}
    anchor = ref.on_surface(old)[None]
    nu = outward(m, ring, m.plane[v])
    scored = []  # the cheap tests for every candidate first, then the distances for the best few
    project = ref.on_section if m.plane[v] else ref.on_surface
    shifts = (0.0, *ref.shifts)
    projected = [project(p) for p in base]  # once per base point, for every shift
    points = [_plane_point(m, at + s * nu) if m.plane[v] else at + s * nu
              for at, s in itertools.product(projected, shifts)]
    states = _moved_ring_states(m, ring, v, points, old_normals, sides[v], lim)
    # (k, q, tris) of the candidates whose ring is valid; their scores in one batch
    valid = [(k, q, tris) for k, (q, tris) in enumerate(zip(points, states, strict=True)) if tris is not None]
    for (k, q, tris), score in zip(valid, _scores([t for _, _, t in valid], lim), strict=True):
        if score > old_score:
            scored.append(((-score[0], -score[1], k), q, tris))
    for _, q, tris in sorted(scored, key=lambda x: x[0] if by_score else x[0][2])[:MAX_TRIALS]:
        m.V[v] = q
        if _accept(m, ref, tris, anchor, []):
            return True
        m.V[v] = old
    return False


def _score(tris: np.ndarray, lim: Limits) -> tuple[float, float]:
    """(worst share of the angle or edge limit, capped at 1; smallest angle) of a face ring, compared
    lexicographically with a small tolerance so rounding is no improvement."""
    return _score_of(min_angle(tris), min_edge(tris), lim)


def _score_of(a: float, e: float, lim: Limits) -> tuple[float, float]:
    return round(min(1.0, a / np.radians(lim.min_angle_deg), e / lim.min_edge), 9), round(a, 9)


def _scores(rings: list[np.ndarray], lim: Limits) -> list[tuple[float, float]]:
    """`_score` of each of equally long (R, 3, 3) face rings, in one batch (a ring's smallest angle and edge
    are the smallest of its faces' `face_min_angles` and `face_min_edges`: the same values)."""
    if not rings:
        return []
    tris = np.concatenate(rings)
    a = face_min_angles(tris).reshape(len(rings), -1).min(axis=1).tolist()
    e = face_min_edges(tris).reshape(len(rings), -1).min(axis=1).tolist()
    return [_score_of(x, y, lim) for x, y in zip(a, e, strict=True)]


def move_within_limits(m: RimMesh, ref: Reference, v: int, q: np.ndarray) -> bool:
    """Move v to q if its faces then meet the angle and edge limits and every other constraint; in place."""
    lim = ref.limits
    ring = m.vertex_faces()[v]
    old = m.V[v]
    old_normals = {i: unit_normal(m.tri(i)) for i in ring}
    sides = {v: m.side(v)}
    m.V[v] = _plane_point(m, q) if m.plane[v] else np.asarray(q, float)
    tris = _ring_state(m, ring, old_normals, {v}, sides, lim)
    if (tris is not None and np.degrees(min_angle(tris)) >= lim.min_angle_deg and min_edge(tris) >= lim.min_edge
            and _accept(m, ref, tris, ref.on_surface(old)[None], [])):
        return True
    m.V[v] = old
    return False


def outward(m: RimMesh, ring: list[int], in_plane: bool) -> np.ndarray:
    """(3,) unit mean normal of the ring faces; for an on-plane vertex its component in the plane."""
    nu = np.sum([unit_normal(m.tri(i)) for i in ring], axis=0)
    if in_plane:
        nu = nu - (nu @ m.n) * m.n
    return nu / max(float(np.linalg.norm(nu)), 1e-300)
