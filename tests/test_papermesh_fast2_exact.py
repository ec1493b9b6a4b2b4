"""Session 13's cheaper approximation kernels give bit-identical results to the versions they replaced.

`_is_sphere` sorts edge keys instead of uniquing them with an inverse; the shrink-wrap's flip test
(`_revert_flips`) passes on the accepted step's face cross products instead of recomputing them;
`sample_surface` gathers only the drawn faces' corners; `_one_sided` takes a candidate face's corners from
`_NearFaces.triangles`; `closest_faces` may be given `np.abs(points).max()` and the face normals; the fit's
step test (`_guarded`) takes the accepted positions' measures from the previous step. The replaced versions are kept
here and compared with `np.array_equal` (the papermesh must not move by a single bit: a change "by chance"
broke Colin27's brain cut in session 11).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from nestcraft.errors import MeshError
from nestcraft.geometry.creation import icosphere
from nestcraft.geometry.distance import closest_on_triangles
from nestcraft.geometry.measure import edge_lengths, face_cross, face_normals, triangle_angles
from nestcraft.geometry.topology import face_components, join_meshes, unique_edges
from nestcraft.meshcheck import self_intersecting_faces
from nestcraft.tasks.papermesh import shrinkwrap
from nestcraft.tasks.papermesh.approximate import _is_sphere, _NearFaces, _one_sided
from nestcraft.tasks.papermesh.refine import _guarded, closest_faces, face_measures, refine_fit
from nestcraft.tasks.papermesh.shrinkwrap import (
    TANGENTIAL_PULL,
    hull_wrap,
    incidence,
    sample_surface,
    umbrella,
)
from nestcraft.tolerances import TOL


def _is_sphere_before(F, n_vertices):
    """approximate._is_sphere as it was: `unique_edges` counts and `np.unique` of the used vertices."""
    edges, _, counts = unique_edges(F)
    if not (counts == 2).all():
        return False
    used = np.unique(F)
    return face_components(F, n_vertices)[0] == 1 and len(used) - len(edges) + len(F) == 2


def _revert_flips_before(old, new, faces):
    """shrinkwrap._revert_flips as it was: the old normals and the last test recomputed."""
    n_old = face_normals(old, faces)
    for _ in range(4):
        bad = np.einsum("ij,ij->i", n_old, face_normals(new, faces)) < 0.2
        if not bad.any():
            break
        idx = np.unique(faces[bad])
        new[idx] = 0.5 * (old[idx] + new[idx])
    bad = np.einsum("ij,ij->i", n_old, face_normals(new, faces)) < 0.2
    new[np.unique(faces[bad])] = old[np.unique(faces[bad])]
    return new


def _deform_before(W, F, sample, attract, iterations, final):
    """shrinkwrap._deform as it was: np.cross of every face each step, `_revert_flips_before`."""
    A = umbrella(F, len(W))
    inc = incidence(F, len(W))
    e = F[:, [0, 1]]
    h = float(np.linalg.norm(W[e[:, 0]] - W[e[:, 1]], axis=1).mean())
    for it in range(iterations):
        frac = it / max(iterations - 1, 1)
        tri = W[F]
        fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        N = inc @ fn
        N /= np.maximum(np.linalg.norm(N, axis=1, keepdims=True), np.finfo(float).tiny)
        target, _ = sample.closest(W)
        dist = np.linalg.norm(target - W, axis=1)
        weight = 1.0 / (1.0 + (dist / (3 * h)) ** 2)
        _, near = cKDTree(W).query(attract, workers=1)
        count = np.bincount(near, minlength=len(W))
        pull = np.stack([np.bincount(near, weights=attract[:, k], minlength=len(W)) for k in range(3)], axis=1)
        has = count > 0
        pulled = pull[has] / count[has, None]
        target[has] = (weight[has, None] * target[has] + pulled) / (1 + weight[has, None])
        weight[has] = 1.0
        move = target - W
        move_n = np.einsum("ij,ij->i", move, N)[:, None] * N
        W_new = W + 0.5 * weight[:, None] * (move_n + TANGENTIAL_PULL * (move - move_n))
        lap = A @ W_new - W_new
        lap_n = np.einsum("ij,ij->i", lap, N)[:, None] * N
        smooth_n = 0.3 * (1 - frac) + (0.05 if final else 0.15)
        W_new = W_new + 0.5 * (lap - lap_n) + smooth_n * lap_n
        W = _revert_flips_before(W, W_new, F)
    return W


def _sample_surface_before(V, F, n, seed=0):
    """shrinkwrap.sample_surface's points, normals and faces as they were drawn (every face's corners
    gathered first)."""
    tri = V[F]
    cross = face_cross(V, F)
    dbl = np.linalg.norm(cross, axis=1)
    if not dbl.sum() > 0:
        raise MeshError("surface has zero area; nothing to sample")
    rng = np.random.default_rng(seed)
    cum = np.cumsum(dbl)
    fi = np.minimum(np.searchsorted(cum, rng.random(n) * cum[-1], side="right"), len(F) - 1)
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    t = tri[fi]
    pts = (1 - s)[:, None] * t[:, 0] + (s * (1 - r2))[:, None] * t[:, 1] + (s * r2)[:, None] * t[:, 2]
    normals = cross[fi] / np.maximum(dbl[fi], np.finfo(float).tiny)[:, None]
    return pts, normals, fi.astype(np.int64)


def _one_sided_gathered(points, sample, V, F, k, near=None):
    """approximate._one_sided as it was before `_NearFaces.triangles`: each candidate's corners gathered
    through F, the bounding-sphere skip as now."""
    dense = len(F) > len(sample.points) // 4
    near = near or _NearFaces(V, F)
    _, idx = sample.nearest(points, k=2 if dense else k)
    cand = [sample.face_index[idx]]
    if dense:
        cand.append(near(points))
    first = cand[0][:, 0]
    cand = np.sort(np.concatenate(cand, axis=1), axis=1)
    centre, radius = near.spheres()
    slack = TOL.geometric_eps * (float(np.abs(points).max(initial=0.0)) + float(np.abs(V).max(initial=0.0)) + 1.0)
    tri = V[F[first]]
    q = closest_on_triangles(points, tri[:, 0], tri[:, 1], tri[:, 2])
    best = np.linalg.norm(points - q, axis=1)
    for j in range(cand.shape[1]):
        col = cand[:, j]
        new = (col >= 0) & (col != first)
        if j:
            new &= col != cand[:, j - 1]
        rows = np.flatnonzero(new)
        if not len(rows):
            continue
        f, p = col[rows], points[rows]
        lower = np.linalg.norm(p - centre[f], axis=1) - radius[f] - slack
        keep = lower <= best[rows]
        rows, f, p = rows[keep], f[keep], p[keep]
        if not len(rows):
            continue
        tri = V[F[f]]
        q = closest_on_triangles(p, tri[:, 0], tri[:, 1], tri[:, 2])
        best[rows] = np.minimum(best[rows], np.linalg.norm(p - q, axis=1))
    return best


def _blob(level: int, seed: int, scale: float = 40.0, offset=(120.0, -35.0, 60.0)):
    """A bumpy icosphere at a scanner-like offset (coordinates far from the origin, as in Colin27)."""
    U, F = icosphere(level)
    rng = np.random.default_rng(seed)
    r = 1 + 0.25 * np.sin(3 * U[:, 0] + 2 * U[:, 1]) * np.cos(4 * U[:, 2]) + 0.03 * rng.standard_normal(len(U))
    return U * (scale * r)[:, None] + np.asarray(offset), F


def _torus(n: int = 24, m: int = 12):
    """A closed genus-1 surface (not a sphere: V - E + F = 0)."""
    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    u, v = 2 * np.pi * i.ravel() / n, 2 * np.pi * j.ravel() / m
    V = np.stack([(3 + np.cos(v)) * np.cos(u), (3 + np.cos(v)) * np.sin(u), np.sin(v)], axis=1)
    a = i * m + j
    b = ((i + 1) % n) * m + j
    c = ((i + 1) % n) * m + (j + 1) % m
    d = i * m + (j + 1) % m
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return V, F


def _surfaces():
    """Closed spheres and every way of not being one the check must see: handles, holes, several
    components, pinched vertices, edges with three or four faces, repeated faces, unused vertices."""
    V, F = icosphere(2)
    T = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    tet = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    two = join_meshes([(V, F), (V + 3.0, F)])
    pinched_F = np.concatenate([F, F + len(V)])
    pinched_F[pinched_F == len(V)] = 0  # the second sphere's first vertex is the first sphere's: one pinch
    extra = np.array([[T[0, 0], T[0, 1], 4]])  # a fin on an edge: three faces there
    four = np.concatenate([T, np.array([[0, 1, 4], [1, 0, 5], [0, 4, 5], [1, 5, 4]])])  # two tets on one edge
    return {
        "icosphere": (V, F, True),
        "tetrahedron": (tet, T, True),
        "unused vertices": (np.concatenate([V, V[:5] + 9]), F, True),
        "reversed faces": (V, F[:, ::-1], True),
        "torus": (*_torus(), False),
        "hole": (V, F[1:], False),
        "two spheres": (*two, False),
        "pinched": (np.concatenate([V, V + 2.0]), pinched_F, False),
        "fin": (np.concatenate([tet, [[1, 1, 1]]]), np.concatenate([T, extra]), False),
        "four on an edge": (np.concatenate([tet, [[1, 1, 1], [-1, -1, 0]]]), four, False),
        "repeated face": (V, np.concatenate([F, F[:1]]), False),
        "doubled surface": (V, np.concatenate([F, F]), False),
    }


@pytest.mark.parametrize("name", list(_surfaces()))
def test_is_sphere_is_the_check_it_replaced(name):
    V, F, expected = _surfaces()[name]
    assert _is_sphere_before(F, len(V)) is expected  # the fixture means what it says
    assert _is_sphere(F, len(V)) is expected


@pytest.mark.parametrize("seed", range(40))
def test_is_sphere_agrees_on_random_triangle_soups(seed):
    """Random faces over few vertices: mostly not manifold, sometimes by chance closed; both checks agree."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 9))
    F = np.array([rng.choice(n, 3, replace=False) for _ in range(2 * int(rng.integers(2, 7)))])
    assert _is_sphere(F, n) == _is_sphere_before(F, n)


@pytest.mark.parametrize("scale", [0.05, 0.6, 3.0])
def test_revert_flips_gives_the_former_positions_and_the_cross_products_of_its_answer(scale):
    """Small moves (nothing flips), large ones (halved) and wild ones (reverted): the same positions as the
    former test; the returned cross products are those of the returned positions, else None."""
    old, F = _blob(3, 1)
    rng = np.random.default_rng(int(scale * 100))
    step = old + scale * 5.0 * rng.standard_normal(old.shape)
    want = _revert_flips_before(old, step.copy(), F)
    got, cross = shrinkwrap._revert_flips(old, step.copy(), F, face_cross(old, F))
    assert np.array_equal(got, want)
    if cross is not None:
        assert np.array_equal(cross, face_cross(got, F))
    assert (cross is None) == (scale == 3.0)  # the wild moves end with a per-vertex undo, untested after


def test_face_cross_is_np_cross_bitwise():
    """The deformation's normals came from np.cross of the edge vectors; face_cross must give the same bits."""
    V, F = _blob(4, 2)
    tri = V[F]
    assert np.array_equal(face_cross(V, F), np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))


NUCLEI = Path(__file__).parent / "data" / "nuclei" / "colin27-brain-85mm.npz"


def _wrap_case(name: str):
    """A Colin27 papermesh (tests/data/nuclei) as the structure, a level-4 wrap on its hull: its corners and
    thin parts make some deformation steps flip faces (halved, and once undone per vertex)."""
    z = np.load(NUCLEI)
    V, F = z[f"{name}_vertices"], z[f"{name}_faces"]
    sample = sample_surface(V, F, 20_000, seed=0)
    W, WF = hull_wrap(sample.points, 4)
    return W, WF, sample, sample.points[::8]


@pytest.mark.parametrize("name", ["striatum_left", "thalamus"])
@pytest.mark.parametrize("final", [False, True])
def test_deform_is_the_former_deformation(name, final):
    W, WF, sample, attract = _wrap_case(name)
    got = shrinkwrap._deform(W.copy(), WF, sample, attract, 10, final)
    want = _deform_before(W.copy(), WF, sample, attract, 10, final)
    assert np.array_equal(got, want)


def test_the_deformation_cases_revert_steps_both_ways(monkeypatch):
    """The cases above must meet halved steps and a per-vertex undo (which passes no cross products on),
    or they prove nothing about `_revert_flips` inside the loop."""
    seen = []
    original = shrinkwrap._revert_flips

    def spy(old, new, faces, old_cross):
        before = new.copy()
        out = original(old, new, faces, old_cross)
        seen.append((not np.array_equal(out[0], before), out[1] is None))
        return out

    monkeypatch.setattr(shrinkwrap, "_revert_flips", spy)
    for name in ("striatum_left", "thalamus"):
        W, WF, sample, attract = _wrap_case(name)
        shrinkwrap._deform(W, WF, sample, attract, 10, False)
    assert len(seen) == 20
    assert sum(moved for moved, _ in seen) >= 3 and any(undone for _, undone in seen)


@pytest.mark.parametrize("level,n", [(1, 500), (3, 20_000), (5, 7)])
def test_sample_surface_draws_the_former_points(level, n):
    V, F = _blob(level, 4)
    got = sample_surface(V, F, n, seed=5)
    want = _sample_surface_before(V, F, n, seed=5)
    for a, b in zip((got.points, got.normals, got.face_index), want, strict=True):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("level,n_samples", [(2, 4000), (5, 4000)])  # sparse and dense (len(F) > samples / 4)
def test_one_sided_with_gathered_triangles_is_the_former_measure(level, n_samples):
    V, F = _blob(level, 6)
    sample = sample_surface(V, F, n_samples, seed=7)
    P, _ = _blob(2, 8, scale=44.0)
    rng = np.random.default_rng(9)
    points = np.concatenate([P, sample.points[:500] + rng.standard_normal((500, 3))])
    near = _NearFaces(V, F)
    assert np.array_equal(_one_sided(points, sample, V, F, 6, near), _one_sided_gathered(points, sample, V, F, 6))
    assert np.array_equal(near.triangles(), V[F])


def test_closest_faces_with_the_points_bound_given_is_the_same():
    V, F = _blob(2, 10)
    points = sample_surface(*_blob(4, 11, scale=45.0), 5000, seed=12, tree=False).points
    given = closest_faces(points, V, F, points_max=float(np.abs(points).max()))
    for a, b in zip(given, closest_faces(points, V, F), strict=True):
        assert np.array_equal(a, b)


def _guarded_before(old, new, F, floor, min_edge=0.0, si_old=None):
    """refine._guarded as it was: every face measured for the old positions and at every halving."""
    n_old = face_normals(old, F)
    old_min = np.nan_to_num(triangle_angles(old, F), nan=0.0).min(axis=1)
    old_edge = edge_lengths(old, F).min(axis=1)
    tested = {} if si_old is None else {"old": si_old}

    def bad_faces(X):
        ang = np.nan_to_num(triangle_angles(X, F), nan=0.0).min(axis=1)
        flip = np.einsum("ij,ij->i", n_old, face_normals(X, F)) < 0.5
        short = edge_lengths(X, F).min(axis=1) < np.minimum(min_edge, old_edge)
        bad = flip | short | (ang < np.minimum(floor, old_min))
        tested.pop("new", None)
        if bad.any():
            return bad
        if "old" not in tested:
            tested["old"] = self_intersecting_faces(old, F)
        tested["new"] = self_intersecting_faces(X, F)
        return tested["new"] & ~tested["old"]

    for _ in range(8):
        bad = bad_faces(new)
        if not bad.any():
            return new, tested.get("new")
        idx = np.unique(F[bad])
        new[idx] = 0.5 * (new[idx] + old[idx])
    idx = np.unique(F[bad_faces(new)])
    new[idx] = old[idx]
    return new, None


GUARD_CASES = [("noise", 0.01), ("noise", 0.3), ("noise", 1.5), ("noise", 8.0), ("shrink", 0.9)]


def _guard_case(kind: str, amount: float, seed: int):
    """Old positions, a step and the edge floor: random moves of `amount` mm, or every vertex pulled
    `amount` of the way to the centre with an edge floor over every edge (no halving makes an edge as long
    as before, so the step ends undone per vertex)."""
    old, F = _blob(2, 15)
    if kind == "shrink":
        centre = old.mean(axis=0)
        return old, F, centre + amount * (old - centre), 100.0
    return old, F, old + amount * np.random.default_rng(seed).standard_normal(old.shape), 2.0


@pytest.mark.parametrize("kind,amount", GUARD_CASES)
@pytest.mark.parametrize("known", [False, True])
def test_guarded_is_the_former_step_test(kind, amount, known):
    """Steps that pass at once, after halvings, and that end undone per vertex, with and without the old
    positions' measures given: the same positions, self-intersection flags and measures of what it returns."""
    old, F, step, min_edge = _guard_case(kind, amount, int(amount * 100) + known)
    floor = np.radians(12.0)
    want, want_si = _guarded_before(old, step.copy(), F, floor, min_edge)
    got, got_si, measures = _guarded(old, step.copy(), F, floor, min_edge,
                                     old_measures=face_measures(old, F) if known else None)
    assert np.array_equal(got, want)
    assert (got_si is None) == (want_si is None)
    if got_si is not None:
        assert np.array_equal(got_si, want_si)
    assert (measures is None) == (got_si is None)
    if measures is not None:
        for a, b in zip(measures, face_measures(got, F), strict=True):
            assert np.array_equal(a, b)


def test_guarded_cases_pass_halve_and_undo():
    """The cases above reach all three endings of the step test, or they prove nothing."""
    endings = set()
    for kind, amount in GUARD_CASES:
        old, F, step, min_edge = _guard_case(kind, amount, int(amount * 100))
        got, si, _ = _guarded(old, step.copy(), F, np.radians(12.0), min_edge)
        endings.add("undone" if si is None else ("passed" if np.array_equal(got, step) else "halved"))
    assert endings == {"passed", "halved", "undone"}


def test_refine_fit_is_the_former_fit(monkeypatch):
    """The whole fit (closest faces with the carried normals, the carried measures) against the fit with the
    former step test and every measure recomputed."""
    from nestcraft.tasks.papermesh import refine

    z = np.load(NUCLEI)
    P, PF = z["striatum_left_vertices"], z["striatum_left_faces"]
    V, F = _blob(4, 16, scale=12.0, offset=tuple(P.mean(axis=0)))
    sample = sample_surface(V, F, 20_000, seed=0)
    kwargs = dict(iterations=6, min_angle_deg=10.0, min_edge=1.0, seed=3)
    got = refine_fit(P, PF, sample, **kwargs)

    def former(old, new, F, floor, min_edge=0.0, si_old=None, old_measures=None):
        return (*_guarded_before(old, new, F, floor, min_edge, si_old), None)

    monkeypatch.setattr(refine, "_guarded", former)
    monkeypatch.setattr(refine, "face_measures", lambda X, F: (None, None, None))
    want = refine_fit(P, PF, sample, **kwargs)
    assert np.array_equal(got, want)
