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
