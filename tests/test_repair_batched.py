"""The batched per-face measures of the rim repair equal the one-face-at-a-time ones they replaced."""

from __future__ import annotations

import numpy as np

from nestcraft.tasks.cut.rim import face_min_angles, face_min_edges, min_angle, min_edge


def test_face_min_angles_and_edges_equal_one_face_at_a_time():
    rng = np.random.default_rng(3)
    tris = rng.normal(size=(500, 3, 3))
    tris[::7, 1] = tris[::7, 0]  # a zero-length edge: angle 0
    tris[::11, 2] = (tris[::11, 0] + tris[::11, 1]) / 2  # flat: a zero angle
    tris[::13, :, 2] = 0.0
    tris[5] = np.nan  # NaN input counts as 0
    want_a = [min_angle(t[None]) for t in tris]
    want_e = [min_edge(t[None]) for t in tris]
    got_a, got_e = face_min_angles(tris), face_min_edges(tris)
    assert got_a.tolist() == want_a
    assert np.array_equal(got_e, want_e, equal_nan=True)
    assert got_a[0] == 0.0 and got_a[5] == 0.0 and (got_a > 0).sum() > 400


def test_batched_scores_equal_one_ring_at_a_time():
    from nestcraft.tasks.cut.repair import _score, _scores
    from nestcraft.tasks.cut.rim import Limits

    rng = np.random.default_rng(4)
    lim = Limits(min_angle_deg=20.0, min_edge=0.3, fidelity=1.0)
    rings = [rng.normal(size=(6, 3, 3)) for _ in range(200)]
    rings[3][2, 1] = rings[3][2, 0]  # a zero-length edge in one face
    rings[7][0, :, 2] = 0.0
    rings[7][0, 2] = (rings[7][0, 0] + rings[7][0, 1]) / 2  # a flat face
    assert _scores(rings, lim) == [_score(r, lim) for r in rings]
    assert _scores([], lim) == []


def plain_ring_state(m, ring, old_normals, moved, old_sides, lim):
    """`repair._ring_state` as it was: every face's side and unit normal tested one at a time."""
    from nestcraft.tasks.cut.repair import MIN_DOT, SIDE_MARGIN
    from nestcraft.tasks.cut.rim import unit_normal

    for v in moved:
        if not m.plane[v]:
            d = float(m.V[v] @ m.n - m.c)
            if np.sign(d) != old_sides[v] or abs(d) < SIDE_MARGIN * lim.min_edge:
                return None
        elif abs(float(m.V[v] @ m.n - m.c)) > 1e-9 * max(1.0, float(np.abs(m.V[v]).max())):
            return None
    tris = np.array([m.tri(i) for i in ring])
    for i, t in zip(ring, tris, strict=True):
        if m.face_side(i) not in (1, -1):
            return None
        nn = unit_normal(t)
        if not np.any(nn) or nn @ old_normals[i] < MIN_DOT:
            return None
    return tris


def test_ring_state_equals_plain():
    import trimesh

    from nestcraft.tasks.cut.repair import _ring_state
    from nestcraft.tasks.cut.rim import Limits, RimMesh, unit_normal

    ball = trimesh.creation.icosphere(subdivisions=1)
    n = np.array([0.0, 0.0, 1.0])
    m = RimMesh(ball.vertices, ball.faces, np.zeros(len(ball.vertices), bool), n, 0.05)
    lim = Limits(min_angle_deg=20.0, min_edge=0.01, fidelity=1.0)
    vf = m.vertex_faces()
    rng = np.random.default_rng(6)
    outcomes = set()
    for _ in range(400):
        v = int(rng.integers(len(m.V)))
        ring = vf[v]
        old = m.V[v].copy()
        old_normals = {i: unit_normal(m.tri(i)) for i in ring}
        sides = {v: m.side(v)}
        m.V[v] = old + rng.normal(scale=rng.choice([0.05, 0.3, 1.0]), size=3)
        got = _ring_state(m, ring, old_normals, {v}, sides, lim)
        want = plain_ring_state(m, ring, old_normals, {v}, sides, lim)
        assert (got is None) == (want is None)
        if got is not None:
            assert np.array_equal(got, want)
        outcomes.add(got is None)
        m.V[v] = old
    assert outcomes == {True, False}


def test_point_face_distances_equal_one_point_at_a_time():
    from nestcraft.geometry.distance import closest_on_triangles
    from nestcraft.tasks.cut.envelope import _point_face_distances

    rng = np.random.default_rng(7)
    tris = rng.normal(size=(40, 3, 3))
    points = rng.normal(size=(25, 3))
    t = tris.transpose(1, 0, 2)
    want = np.stack([np.linalg.norm(q - closest_on_triangles(np.repeat(q[None], len(tris), 0), *t), axis=1)
                     for q in points])
    assert np.array_equal(_point_face_distances(points, tris), want)
    assert np.array_equal(_point_face_distances(points, tris, batch=100), want)  # several batches
