"""The rim repair's batched candidate checks give exactly what one `_ring_state` call per candidate gives."""

from __future__ import annotations

import numpy as np
import trimesh

from nestcraft.tasks.cut.repair import _moved_ring_states, _ring_state
from nestcraft.tasks.cut.rim import Limits, RimMesh, unit_normal


def _mesh(on_plane_share: float, seed: int) -> RimMesh:
    """An icosphere cut by z = 0.05, some vertices flagged on the plane (snapped onto it)."""
    ball = trimesh.creation.icosphere(subdivisions=1)
    V = np.array(ball.vertices, float)
    rng = np.random.default_rng(seed)
    plane = (np.abs(V[:, 2] - 0.05) < 0.6) & (rng.random(len(V)) < on_plane_share)
    V[plane, 2] = 0.05
    return RimMesh(V, ball.faces, plane, np.array([0.0, 0.0, 1.0]), 0.05)


def test_moved_ring_states_equal_one_call_per_point():
    lim = Limits(min_angle_deg=20.0, min_edge=0.01, fidelity=1.0)
    outcomes = set()
    for seed, share in ((1, 0.0), (2, 0.5), (3, 1.0)):
        m = _mesh(share, seed)
        vf = m.vertex_faces()
        rng = np.random.default_rng(seed)
        for _ in range(60):
            v = int(rng.integers(len(m.V)))
            ring = vf[v]
            old = m.V[v].copy()
            old_normals = {i: unit_normal(m.tri(i)) for i in ring}
            side = m.side(v)
            points = [old + rng.normal(scale=rng.choice([0.02, 0.3, 1.0]), size=3) for _ in range(12)]
            if m.plane[v]:  # on-plane candidates stay on the plane, some a little off it
                points = [p - ((p @ m.n - m.c) + rng.choice([0.0, 0.0, 1e-12, 1e-6])) * m.n for p in points]
            points += [old.copy(), old + 1e-13]  # unmoved and a face of zero normal change
            got = _moved_ring_states(m, ring, v, points, old_normals, side, lim)
            for q, g in zip(points, got, strict=True):
                m.V[v] = q
                want = _ring_state(m, ring, old_normals, {v}, {v: side}, lim)
                m.V[v] = old
                assert (g is None) == (want is None)
                if g is not None:
                    assert g.dtype == want.dtype and np.array_equal(g, want)
                outcomes.add(g is None)
            assert np.array_equal(m.V[v], old)  # the mesh is left as it was
    assert outcomes == {True, False}


def test_moved_ring_states_refuse_a_face_across_the_plane():
    lim = Limits(min_angle_deg=20.0, min_edge=0.01, fidelity=1.0)
    m = _mesh(0.0, 4)
    vf = m.vertex_faces()
    crossing = next(v for v in range(len(m.V)) if any(m.face_side(i) == 2 for i in vf[v]))
    ring = vf[crossing]
    old_normals = {i: unit_normal(m.tri(i)) for i in ring}
    points = [m.V[crossing] * s for s in (1.0, 0.99, 1.01)]
    assert _moved_ring_states(m, ring, crossing, points, old_normals, m.side(crossing), lim) == [None] * 3


def test_rim_problems_at_some_vertices_are_those_of_all():
    from nestcraft.tasks.cut.repair import rim_problems

    for seed, share in ((5, 0.3), (6, 0.7), (7, 1.0)):
        m = _mesh(share, seed)
        rng = np.random.default_rng(seed)
        m.alive[int(rng.integers(len(m.F)))] = False  # an open spot: its edges have one face
        everywhere = rim_problems(m)
        assert everywhere  # the snapped vertices make rims that are not clean
        for _ in range(40):
            vs = [int(x) for x in rng.choice(len(m.V), size=int(rng.integers(1, 8)), replace=False)]
            assert rim_problems(m, vs) == [x for x in everywhere if x in vs]
        assert rim_problems(m, []) == []


def plain_try_collapse(m, ref, u, v):
    """`repair._try_collapse` as it was: each candidate collapsed, checked and undone one at a time."""
    from nestcraft.tasks.cut.repair import (
        COLLAPSE_FLOOR,
        MAX_TRIALS,
        _accept,
        _collapse_apply,
        _edges,
        _plane_point,
        outward,
    )
    from nestcraft.tasks.cut.rim import min_angle, min_edge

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
    scored = []
    for k, p in enumerate(cands):
        _collapse_apply(m, u, v, p, plane, ring, shared)
        tris = _ring_state(m, ring, old_normals, {v}, sides, lim)
        if tris is not None and min_edge(tris) >= floor_edge and min_angle(tris) >= COLLAPSE_FLOOR * np.radians(
                lim.min_angle_deg):
            scored.append((-min_angle(tris), k, tris))
        m.restore(snap)
    for _, k, tris in sorted(scored, key=lambda x: x[:2])[:MAX_TRIALS]:
        _collapse_apply(m, u, v, cands[k], plane, ring, shared)
        if _accept(m, ref, tris, anchors, [x for x in {v} | opp if m.plane[x]]):
            return True
        m.restore(snap)
    return False


def test_try_collapse_equals_one_candidate_at_a_time():
    from nestcraft.tasks.cut.repair import _try_collapse
    from nestcraft.tasks.cut.rim import Reference

    done = set()
    for seed, share, fidelity in ((8, 0.0, 0.2), (9, 0.6, 0.05), (10, 1.0, 0.5)):
        base = _mesh(share, seed)
        keep_out = () if seed != 9 else ((np.array(base.V) * 0.5, np.array(base.F), 0.02),)  # shifted candidates
        lim = Limits(min_angle_deg=25.0, min_edge=0.3, fidelity=fidelity, keep_out=keep_out)
        ref = Reference(np.array(base.V), np.array(base.F), base.n, base.c, lim)
        for i, f in enumerate(base.F):
            for k in range(3):
                u, v = f[k], f[(k + 1) % 3]
                a, b = _mesh(share, seed), _mesh(share, seed)
                got, want = _try_collapse(a, ref, u, v), plain_try_collapse(b, ref, u, v)
                assert got == want, (i, k)
                assert [x.tolist() for x in a.V] == [x.tolist() for x in b.V]
                assert (a.F, a.alive, a.plane) == (b.F, b.alive, b.plane)
                done.add(got)
    assert done == {True, False}
