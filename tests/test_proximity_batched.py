"""The batched proximity kernels (one stacked call per query kind) give bitwise the results of the plain
per-corner, per-edge loops they replaced, on random triangle pairs that are apart, crossing, touching,
coplanar or sharing corners."""

from __future__ import annotations

import numpy as np
import pytest

from nestcraft.geometry.distance import closest_on_triangles
from nestcraft.meshcheck import _orient, _seg_tri, triangles_intersect
from nestcraft.tasks.nesting.proximity import (
    _candidate_pairs,
    _segment_closest,
    point_mesh_distance,
    surface_gap,
    triangle_pair_closest,
    triangle_pair_distance,
)


def plain_triangles_intersect(ta: np.ndarray, tb: np.ndarray) -> np.ndarray:
    hit = np.zeros(len(ta), bool)
    for k in range(3):
        hit |= _seg_tri(ta[:, k], ta[:, (k + 1) % 3], tb)
        hit |= _seg_tri(tb[:, k], tb[:, (k + 1) % 3], ta)
    return hit


def plain_triangle_pair_distance(ta: np.ndarray, tb: np.ndarray) -> np.ndarray:
    best = np.full(len(ta), np.inf)
    for k in range(3):
        for x, t in ((ta[:, k], tb), (tb[:, k], ta)):
            q = closest_on_triangles(x, t[:, 0], t[:, 1], t[:, 2])
            best = np.minimum(best, np.linalg.norm(x - q, axis=1))
        for j in range(3):
            best = np.minimum(best, _segment_closest(ta[:, k], ta[:, (k + 1) % 3], tb[:, j], tb[:, (j + 1) % 3])[0])
    return np.where(plain_triangles_intersect(ta, tb), 0.0, best)


def plain_triangle_pair_closest(ta: np.ndarray, tb: np.ndarray):
    best = np.full(len(ta), np.inf)
    on_a, on_b = np.zeros((len(ta), 3)), np.zeros((len(ta), 3))

    def keep(d, pa, pb):
        better = d < best
        best[better], on_a[better], on_b[better] = d[better], pa[better], pb[better]

    for k in range(3):
        q = closest_on_triangles(ta[:, k], tb[:, 0], tb[:, 1], tb[:, 2])
        keep(np.linalg.norm(ta[:, k] - q, axis=1), ta[:, k], q)
        q = closest_on_triangles(tb[:, k], ta[:, 0], ta[:, 1], ta[:, 2])
        keep(np.linalg.norm(tb[:, k] - q, axis=1), q, tb[:, k])
        for j in range(3):
            keep(*_segment_closest(ta[:, k], ta[:, (k + 1) % 3], tb[:, j], tb[:, (j + 1) % 3]))
    return np.where(plain_triangles_intersect(ta, tb), 0.0, best), on_a, on_b


def plain_orient(a, b, c, d):
    u, v = b - a, c - a
    n = np.stack([u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1], u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2],
                  u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]], axis=-1)
    return np.einsum("ij,ij->i", n, d - a)


def random_pairs(seed: int, n: int = 600) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3, 3) pairs: random, nearby copies, coplanar, sharing a corner or an edge, far from the origin."""
    rng = np.random.default_rng(seed)
    ta = rng.normal(size=(n, 3, 3))
    tb = rng.normal(size=(n, 3, 3))
    kind = np.arange(n) % 6
    near = kind == 1
    tb[near] = ta[near] + rng.normal(scale=1e-3, size=(near.sum(), 1, 3))
    flat = kind == 2
    ta[flat, :, 2] = 0.0
    tb[flat, :, 2] = 0.0
    corner = kind == 3
    tb[corner, 0] = ta[corner, 1]
    edge = kind == 4
    tb[edge, 0], tb[edge, 1] = ta[edge, 1], ta[edge, 0]
    far = kind == 5
    ta[far] = ta[far] * 0.01 + 100.0
    tb[far] = tb[far] * 0.01 + 100.0
    return ta, tb


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_batched_kernels_equal_plain_loops(seed):
    ta, tb = random_pairs(seed)
    hit = triangles_intersect(ta, tb)
    assert np.array_equal(hit, plain_triangles_intersect(ta, tb))
    assert 0 < hit.sum() < len(hit)  # both outcomes are exercised
    d = triangle_pair_distance(ta, tb)
    assert np.array_equal(d, plain_triangle_pair_distance(ta, tb))
    got, want = triangle_pair_closest(ta, tb), plain_triangle_pair_closest(ta, tb)
    for g, w in zip(got, want, strict=True):
        assert np.array_equal(g, w)
    assert np.array_equal(got[0], d)


def test_orient_equals_cross_dot():
    rng = np.random.default_rng(5)
    a, b, c, d = rng.normal(size=(4, 1000, 3))
    assert np.array_equal(_orient(a, b, c, d), plain_orient(a, b, c, d))


def test_batched_kernels_on_empty_input():
    empty = np.zeros((0, 3, 3))
    assert triangles_intersect(empty, empty).shape == (0,)
    assert triangle_pair_distance(empty, empty).shape == (0,)
    assert triangle_pair_closest(empty, empty)[1].shape == (0, 3)


def plain_surface_gap(VA, FA, VB, FB):
    """`surface_gap` as it was: the two point-mesh distances bound the gap, every candidate pair is measured."""
    da = point_mesh_distance(VA[np.unique(FA)], VB, FB)[0]
    db = point_mesh_distance(VB[np.unique(FB)], VA, FA)[0]
    ia, ib = _candidate_pairs(VA, FA, VB, FB, min(da.min(), db.min()))
    d = plain_triangle_pair_distance(VA[FA[ia]], VB[FB[ib]])
    k = int(d.argmin())
    return float(d[k]), int(ia[k]), int(ib[k])


@pytest.mark.parametrize("seed", [0, 1])
def test_surface_gap_equals_plain(seed):
    import trimesh

    rng = np.random.default_rng(seed)
    ball = trimesh.creation.icosphere(subdivisions=2)
    F = np.asarray(ball.faces, np.int64)
    zero = 0
    for _ in range(12):
        VA = ball.vertices * (1 + 0.1 * rng.random((len(ball.vertices), 1)))
        VB = ball.vertices * rng.uniform(0.3, 0.9) + rng.normal(scale=0.4, size=3)  # inside, crossing or apart
        got = surface_gap(VA, F, VB, F)
        assert got == plain_surface_gap(VA, F, VB, F)
        zero += got[0] == 0.0
    VB = VA.copy()
    VB[F[0]] = VA[F[0]]  # identical surfaces touch everywhere
    assert surface_gap(VA, F, VB, F) == plain_surface_gap(VA, F, VB, F)
    assert 0 < zero < 12  # crossing and apart pairs both exercised
