"""The approximation step's faster kernels give bit-identical results to the versions they replaced.

`closest_faces` (refine) and `_one_sided` (approximate) skip candidate faces whose bounding sphere lies
beyond the best distance so far, and the dense sample's k-d tree is built with other options; the
papermesh (vertices, faces, stats) must not move by a single bit. The versions before the change are kept
here (`_closest_faces_before`, `_one_sided_before`) and compared with `np.array_equal` on random coarse and
dense meshes, on points far off, near and exactly on their faces. `closest_on_triangles` (also used by the
fit, the cut and the rim repair) evaluates each row's region formula only: `_closest_on_triangles_before`,
every formula on every row, is compared with it on random, degenerate and non-finite triangles.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from nestcraft.geometry.creation import icosphere
from nestcraft.geometry.distance import closest_on_triangles
from nestcraft.tasks.papermesh.approximate import _NearFaces, _one_sided
from nestcraft.tasks.papermesh.refine import closest_faces
from nestcraft.tasks.papermesh.shrinkwrap import (
    ORDER_MIN,
    SAMPLE_TREE,
    ordered_query,
    sample_surface,
    spatial_order,
)


def _closest_on_triangles_before(p, a, b, c):
    """nestcraft.geometry.distance.closest_on_triangles as it was: every formula on every row, overwritten."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    tiny = np.finfo(float).tiny
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = np.maximum(va + vb + vc, tiny)
        out = a + (vb / denom)[:, None] * ab + (vc / denom)[:, None] * ac
        w_ab = d1 / np.maximum(d1 - d3, tiny)
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        out[m] = a[m] + w_ab[m, None] * ab[m]
        w_ac = d2 / np.maximum(d2 - d6, tiny)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        out[m] = a[m] + w_ac[m, None] * ac[m]
        w_bc = (d4 - d3) / np.maximum((d4 - d3) + (d5 - d6), tiny)
        m = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        out[m] = b[m] + w_bc[m, None] * (c[m] - b[m])
    m = (d1 <= 0) & (d2 <= 0)
    out[m] = a[m]
    m = (d3 >= 0) & (d4 <= d3)
    out[m] = b[m]
    m = (d6 >= 0) & (d5 <= d6)
    out[m] = c[m]
    return out


def _closest_faces_before(points, V, F, k=6):
    """refine.closest_faces as it was: every one of the `k` candidates measured."""
    k = min(k, len(F))
    _, cand = cKDTree(V[F].mean(axis=1)).query(points, k=k, workers=1)
    cand = cand.reshape(len(points), k)
    best = np.full(len(points), np.inf)
    out = np.zeros_like(points)
    face = np.zeros(len(points), np.int64)
    for j in range(k):
        tri = V[F[cand[:, j]]]
        q = closest_on_triangles(points, tri[:, 0], tri[:, 1], tri[:, 2])
        d = np.einsum("ij,ij->i", points - q, points - q)
        better = d < best
        best[better], out[better], face[better] = d[better], q[better], cand[better, j]
    return out, face


def _one_sided_before(points, sample, V, F, k, near=None):
    """approximate._one_sided as it was: every candidate face measured."""
    dense = len(F) > len(sample.points) // 4
    _, idx = sample.tree.query(points, k=2 if dense else k, workers=1)
    cand = [sample.face_index[idx]]
    if dense:
        cand.append((near or _NearFaces(V, F))(points))
    cand = np.sort(np.concatenate(cand, axis=1), axis=1)
    best = np.full(len(points), np.inf)
    for j in range(cand.shape[1]):
        col = cand[:, j]
        new = col >= 0
        if j:
            new &= col != cand[:, j - 1]
        rows = np.flatnonzero(new)
        if not len(rows):
            continue
        tri = V[F[col[rows]]]
        q = closest_on_triangles(points[rows], tri[:, 0], tri[:, 1], tri[:, 2])
        best[rows] = np.minimum(best[rows], np.linalg.norm(points[rows] - q, axis=1))
    return best


def _blob(level: int, seed: int, scale: float = 40.0, offset=(120.0, -35.0, 60.0)):
    """A bumpy icosphere at a scanner-like offset (coordinates far from the origin, as in Colin27)."""
    U, F = icosphere(level)
    rng = np.random.default_rng(seed)
    r = 1 + 0.25 * np.sin(3 * U[:, 0] + 2 * U[:, 1]) * np.cos(4 * U[:, 2]) + 0.03 * rng.standard_normal(len(U))
    return U * (scale * r)[:, None] + np.asarray(offset), F


def _probe_points(V, F, seed: int, n: int = 4000):
    """Points far off, near and exactly on the mesh: corners, edge midpoints, centroids and jittered ones."""
    rng = np.random.default_rng(seed)
    tri = V[F]
    lo, hi = V.min(axis=0), V.max(axis=0)
    far = lo - 0.5 * (hi - lo) + 2 * (hi - lo) * rng.random((n, 3))
    on = sample_surface(V, F, n, seed=seed, tree=False).points
    near = on + 0.02 * (hi - lo).max() * rng.standard_normal((n, 3))
    exact = np.concatenate([V, tri.mean(axis=1), (tri[:, 0] + tri[:, 1]) / 2])
    return np.concatenate([far, on, near, exact])


def _triangle_batch(seed: int, n: int = 30_000):
    """Random triangles and points, with degenerate rows: repeated corners, collinear corners, points on
    corners, edges and in the plane, integer-valued coordinates (exact ties in the region tests)."""
    rng = np.random.default_rng(seed)
    a, b, c = (100 + 30 * rng.standard_normal((n, 3)) for _ in range(3))
    p = 100 + 60 * rng.standard_normal((n, 3))
    k = n // 10
    b[:k] = a[:k]  # a corner repeated
    c[k:2 * k] = a[k:2 * k] + 0.5 * (b[k:2 * k] - a[k:2 * k])  # collinear corners
    a[2 * k:3 * k], b[2 * k:3 * k], c[2 * k:3 * k] = a[2 * k:3 * k], a[2 * k:3 * k], a[2 * k:3 * k]  # a point
    p[3 * k:4 * k] = c[3 * k:4 * k]  # on a corner
    p[4 * k:5 * k] = (b[4 * k:5 * k] + c[4 * k:5 * k]) / 2  # on an edge
    s, t = rng.random((2, k, 1)) / 2
    p[5 * k:6 * k] = a[5 * k:6 * k] + s * (b - a)[5 * k:6 * k] + t * (c - a)[5 * k:6 * k]  # in the plane
    for x in (a, b, c, p):
        x[6 * k:7 * k] = np.round(x[6 * k:7 * k] / 10)  # small integers: region tests exactly at 0
    return p, a, b, c


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_closest_on_triangles_is_bitwise_the_version_it_replaced(seed):
    p, a, b, c = _triangle_batch(seed)
    assert np.array_equal(closest_on_triangles(p, a, b, c), _closest_on_triangles_before(p, a, b, c))


def test_closest_on_triangles_keeps_non_finite_rows_and_empty_batches_as_before():
    p, a, b, c = _triangle_batch(3, n=2000)
    a[:50] = np.nan
    p[50:100] = np.inf
    c[100:150, 1] = -np.inf
    with np.errstate(all="ignore"):
        got, want = closest_on_triangles(p, a, b, c), _closest_on_triangles_before(p, a, b, c)
    assert np.array_equal(got, want, equal_nan=True)
    assert np.isnan(got[:50]).any()
    empty = np.zeros((0, 3))
    assert closest_on_triangles(empty, empty, empty, empty).shape == (0, 3)
    f32 = [x.astype(np.float32) for x in _triangle_batch(4, n=3000)]
    got = closest_on_triangles(*f32)
    want = _closest_on_triangles_before(*f32)
    assert got.dtype == want.dtype and np.array_equal(got, want)


@pytest.mark.parametrize("level, k", [(0, 6), (0, 1), (1, 6), (2, 6), (2, 3)])
@pytest.mark.parametrize("seed", [0, 1])
def test_closest_faces_is_bitwise_the_measure_of_every_candidate(level, k, seed):
    V, F = _blob(level, seed)
    P = _probe_points(V, F, seed + 10)
    got_q, got_f = closest_faces(P, V, F, k=k)
    want_q, want_f = _closest_faces_before(P, V, F, k=k)
    assert np.array_equal(got_q, want_q)
    assert np.array_equal(got_f, want_f)


def test_closest_faces_on_a_tetrahedron_with_fewer_faces_than_candidates():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]) * 50 + 200
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    P = _probe_points(V, F, 5, n=3000)
    for got, want in zip(closest_faces(P, V, F), _closest_faces_before(P, V, F), strict=True):
        assert np.array_equal(got, want)


@pytest.mark.parametrize("level, n_samples", [(1, 30_000), (2, 20_000), (4, 3_000), (5, 6_000)])
def test_one_sided_is_bitwise_the_measure_of_every_candidate(level, n_samples):
    """Coarse meshes (the papermesh side) and meshes with more faces than a quarter of their samples (the
    structure side, candidates from the nearest vertex's faces too)."""
    V, F = _blob(level, level)
    sample = sample_surface(V, F, n_samples, seed=level)
    Vo, Fo = _blob(3, 7, scale=36.0, offset=(121.0, -34.0, 61.0))  # another surface, near this one
    points = np.concatenate([_probe_points(V, F, level + 20, n=2000),
                             sample_surface(Vo, Fo, 5000, seed=3, tree=False).points])
    dense = len(F) > n_samples // 4
    assert dense == (level >= 4)
    near = _NearFaces(V, F)
    got = _one_sided(points, sample, V, F, 6, near)
    want = _one_sided_before(points, sample, V, F, 6, _NearFaces(V, F))
    assert np.array_equal(got, want)
    assert np.array_equal(_one_sided(points, sample, V, F, 6), want)  # without a shared `_NearFaces`


def test_closest_on_triangles_of_a_subset_is_the_subset_of_the_batch():
    """Both kernels measure only some rows of a batch; each row's value must not depend on its batch."""
    rng = np.random.default_rng(4)
    n = 20_000
    p, a, b, c = (100 + 50 * rng.standard_normal((n, 3)) for _ in range(4))
    whole = closest_on_triangles(p, a, b, c)
    for rows in (np.flatnonzero(rng.random(n) < 0.3), np.arange(7), np.arange(n)[::-3]):
        part = closest_on_triangles(p[rows], a[rows], b[rows], c[rows])
        assert np.array_equal(part, whole[rows])


@pytest.mark.parametrize("far", [False, True])
def test_the_sample_tree_options_find_the_same_neighbours(far):
    """The dense sample's tree (`SAMPLE_TREE`) returns the same nearest samples and distances as scipy's
    default tree, for points on the surface's scale and for points far off it (a coarse papermesh's)."""
    V, F = _blob(4, 2)
    sample = sample_surface(V, F, 100_000, seed=0)
    rng = np.random.default_rng(9)
    q = sample_surface(*_blob(1 if far else 4, 3), 20_000, seed=1, tree=False).points
    q = q + (8.0 if far else 0.5) * rng.standard_normal(q.shape)
    default = cKDTree(sample.points)
    for k in (1, 2, 6):
        got_d, got_i = sample.tree.query(q, k=k, workers=1)
        want_d, want_i = default.query(q, k=k, workers=1)
        assert np.array_equal(got_i, want_i)
        assert np.array_equal(got_d, want_d)
    assert sample.tree.leafsize == SAMPLE_TREE["leafsize"]


@pytest.mark.parametrize("k", [1, 2, 6])
def test_queries_in_spatial_order_give_the_arrays_of_queries_as_they_come(k):
    V, F = _blob(4, 5)
    sample = sample_surface(V, F, 50_000, seed=2)
    rng = np.random.default_rng(k)
    q = np.concatenate([_probe_points(V, F, 30 + k, n=3000), 200 * rng.standard_normal((500, 3))])
    rng.shuffle(q)
    want = sample.tree.query(q, k=k, workers=1)
    for got in (ordered_query(sample.tree, q, k), sample.nearest(q, k)):
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    small = q[: ORDER_MIN - 1]  # asked as they come
    assert all(np.array_equal(a, b) for a, b in zip(ordered_query(sample.tree, small, k),
                                                    sample.tree.query(small, k=k, workers=1), strict=True))
    bad = q.copy()
    bad[::97] = np.nan  # not orderable: asked as they come, and refused as the tree refuses them
    with pytest.raises(ValueError, match="must be finite"):
        sample.tree.query(bad, k=k, workers=1)
    with pytest.raises(ValueError, match="must be finite"):
        ordered_query(sample.tree, bad, k)


def test_spatial_order_is_a_permutation_that_keeps_neighbours_together():
    rng = np.random.default_rng(0)
    q = rng.random((20_000, 3)) * [300.0, 50.0, 1.0] + 1e4
    order = spatial_order(q)
    assert np.array_equal(np.sort(order), np.arange(len(q)))
    step = np.linalg.norm(np.diff(q[order], axis=0), axis=1).mean()
    assert step < 0.1 * np.linalg.norm(np.diff(q, axis=0), axis=1).mean()  # far shorter than a random walk's
    assert np.array_equal(spatial_order(np.ones((5, 3))), np.arange(5))  # a zero-size box: stable, no NaN
