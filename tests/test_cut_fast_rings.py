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
    plane = (np.abs(V[:, 2] - 0.05) < 0.3) & (rng.random(len(V)) < on_plane_share)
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
