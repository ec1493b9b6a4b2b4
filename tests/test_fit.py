"""Nesting clearance: exact surface distance, containment, fitting an inner papermesh, separating siblings."""

from __future__ import annotations

import manifold3d as m3d
import numpy as np
import pytest

from nestcraft.errors import NestingError
from nestcraft.meshcheck import edge_lengths, is_closed_genus0, mesh_report
from nestcraft.tasks.nesting.fit import fit_hierarchy, fit_inside, inside, min_distance, separate
from nestcraft.tasks.nesting.proximity import point_mesh_distance, triangle_pair_distance, winding_number
from nestcraft.tasks.papermesh.shrinkwrap import icosphere

V2, F2 = icosphere(2)  # 320 faces, min angle ~54 deg
V1, F1 = icosphere(1)  # 80 faces
OUTER = (V1 * 1.3, F1)  # its flat faces come as close as ~1.3 * 0.93 to the centre


def _manifold(V, F):
    return m3d.Manifold(m3d.Mesh(vert_properties=V.astype(np.float32), tri_verts=F.astype(np.uint32)))


def _valid(V, F, min_angle=10.0):
    r = mesh_report(V, F)
    return is_closed_genus0(r) and r.self_intersections == 0 and r.min_angle_deg >= min_angle and r.volume > 0


@pytest.mark.parametrize("shift", [3.0, 2.3, 2.01, 1.5])
def test_min_distance_is_exact(shift):
    A, B = V2 * [1.0, 0.9, 1.1], V1 * 0.8 + [shift, 0.1, 0]
    d = min_distance(A, F2, B, F1)
    # brute force over all triangle pairs
    ia, ib = np.meshgrid(np.arange(len(F2)), np.arange(len(F1)), indexing="ij")
    brute = triangle_pair_distance(A[F2[ia.ravel()]], B[F1[ib.ravel()]]).min()
    assert d == pytest.approx(brute, abs=1e-12)
    gap = _manifold(A, F2).min_gap(_manifold(B, F1), 10.0)
    assert d == pytest.approx(gap, abs=1e-5)  # manifold3d stores float32
    if shift < 1.8:
        assert d == 0.0


def test_point_distance_and_winding_number():
    rng = np.random.default_rng(0)
    P = rng.standard_normal((300, 3)) * 1.2
    d, q, f = point_mesh_distance(P, V2, F2)
    # the closest point is on the reported face and no face vertex is closer
    assert np.all(d <= np.linalg.norm(P[:, None] - V2[None], axis=2).min(axis=1) + 1e-12)
    assert np.allclose(np.linalg.norm(P - q, axis=1), d)
    w = winding_number(P, V2, F2)
    assert np.allclose(w, np.round(w), atol=1e-9) and set(np.round(w)) <= {0.0, 1.0}
    r = np.linalg.norm(P, axis=1)
    assert np.all(w[r < 0.95] > 0.5) and np.all(w[r > 1.0] < 0.5)


def test_inside():
    assert inside(V2, F2, *OUTER)
    assert not inside(V2 * 1.35, F2, *OUTER)  # bigger
    assert not inside(V2 + [0.6, 0, 0], F2, *OUTER)  # pokes out
    assert not inside(V2 + [5, 0, 0], F2, *OUTER)  # disjoint
    assert not inside(*OUTER, V2 * 0.5, F2)  # the outer is not inside the inner


def test_sphere_in_larger_coarse_sphere_needs_nothing():
    r = fit_inside(V2, F2, *OUTER, clearance_units=0.05)
    assert r.method == "none" and r.max_displacement == 0 and r.n_moved == 0
    assert r.clearance == pytest.approx(min_distance(V2, F2, *OUTER)) and r.clearance >= 0.05


def test_inner_that_pokes_out_is_pushed_back_inside():
    X = V2.copy()
    X[0] *= 1.35  # a spike through the outer
    X[7] *= 1.2
    assert not inside(X, F2, *OUTER)
    r = fit_inside(X, F2, *OUTER, clearance_units=0.05)
    assert r.method == "push"
    assert min_distance(r.vertices, F2, *OUTER) >= 0.05
    assert r.clearance == pytest.approx(min_distance(r.vertices, F2, *OUTER))
    assert inside(r.vertices, F2, *OUTER)
    assert _valid(r.vertices, r.faces)
    assert 0 < r.n_moved < len(X) // 4  # local fix
    assert r.max_displacement == pytest.approx(np.linalg.norm(r.vertices - X, axis=1).max())


def test_shrink_fallback_when_pushes_would_break_angles():
    X = V2 * 1.22 + [0.02, 0, 0]  # too close to the coarse outer's faces nearly everywhere
    # with the minimum angle at 54.3 deg (the mesh has 54.4) no local push is allowed
    r = fit_inside(X, F2, *OUTER, clearance_units=0.05, min_angle_deg=54.3)
    assert r.method == "shrink" and r.scale < 1.0
    assert min_distance(r.vertices, F2, *OUTER) >= 0.05 and inside(r.vertices, F2, *OUTER)
    assert mesh_report(r.vertices, F2).min_angle_deg == pytest.approx(mesh_report(X, F2).min_angle_deg)


def test_inner_mostly_outside_raises():
    with pytest.raises(NestingError, match="mostly outside"):
        fit_inside(V2 + [1.8, 0, 0], F2, *OUTER, clearance_units=0.05)


@pytest.mark.parametrize("shift", [2.05, 1.9])  # a small gap, a slight overlap
def test_siblings_are_separated(shift):
    A, B = V2, V2 * 0.8 + [shift - 0.2, 0, 0]
    s = separate(A, F2, B, F2, clearance_units=0.1)
    assert s.a.method == s.b.method == "push"
    assert min_distance(s.a.vertices, F2, s.b.vertices, F2) >= 0.1
    assert s.clearance == pytest.approx(min_distance(s.a.vertices, F2, s.b.vertices, F2))
    assert _valid(s.a.vertices, F2) and _valid(s.b.vertices, F2)
    assert s.a.n_moved > 0 and s.b.n_moved > 0  # both gave way
    assert s.a.n_moved < len(A) // 3


def test_siblings_apart_and_heavily_overlapping():
    s = separate(V2, F2, V2 + [3, 0, 0], F2, 0.1)
    assert s.a.method == "none" and s.clearance == pytest.approx(1.0, abs=0.02)
    with pytest.raises(NestingError, match="overlap"):
        separate(V2, F2, V2 + [0.5, 0, 0], F2, 0.1)


@pytest.mark.slow
def test_fit_papermeshes_from_approximate():
    from nestcraft.tasks.papermesh.approximate import approximate

    V, F = icosphere(4)
    outer = approximate(V * 50, F, 80, 2.0)
    inner = approximate(V * (46 + 3 * np.sin(4 * V[:, :1]) * np.cos(3 * V[:, 1:2])), F, 150, 2.0)
    assert min_distance(inner.vertices, inner.faces, outer.vertices, outer.faces) == 0.0  # it pokes out
    clearance = 1.0 / 2.0  # 1 mm at 2 mm per unit
    r = fit_inside(inner.vertices, inner.faces, outer.vertices, outer.faces, clearance)
    assert min_distance(r.vertices, r.faces, outer.vertices, outer.faces) >= clearance
    assert inside(r.vertices, r.faces, outer.vertices, outer.faces)
    assert _valid(r.vertices, r.faces)


def test_a_group_with_shorter_edges_may_shorten_them_to_fit():
    """An inner papermesh with 4.5 mm edges, 0.4 mm from its parent: pushing it to the 1 mm clearance shortens
    edges. Under the default 5 mm limit nothing may shorten, and no shrink keeps 5 mm edges, so the fit fails;
    with its own 3 mm limit (`groups.<g>.min_edge_mm`) it is pushed in, edges kept >= 3 mm."""
    e = edge_lengths(V1, F1).min()
    inner, outer = (V1 * (4.5 / e), F1), (V1 * (4.5 / e) * 1.05, F1)
    parents, order = {"outer": None, "inner": "outer"}, ["outer", "inner"]
    with pytest.raises(NestingError, match=r"'inner' comes within 0\.\d+ mm of its parent 'outer'.*edges >= 5 mm"
                                           r".*min_edge_mm"):
        fit_hierarchy({"outer": outer, "inner": inner}, parents, order, 1.0, 5.0)
    fitted, moves = fit_hierarchy({"outer": outer, "inner": inner}, parents, order, 1.0, {"outer": 5.0, "inner": 3.0})
    X, F = fitted["inner"]
    assert moves["inner"]["method"] == "inside:push"
    assert inside(X, F, *outer) and min_distance(X, F, *outer) >= 1.0
    assert 3.0 <= edge_lengths(X, F).min() < 4.5
    assert _valid(X, F)


def test_a_hair_outside_is_reported_by_its_gap_and_the_shrink_is_relative():
    """A papermesh 0.01 mm outside its parent is not 'out by up to 0.0 mm (0.0 %)': it touches its parent, and
    the shrink to try is what the clearance still needs, said as a change of the current grow_mm."""
    from nestcraft.tasks.nesting.fit import fit_problem

    OV, OF = icosphere(2)
    OV = OV * 30.0
    IV, IF = OV.copy(), OF
    line = fit_problem("inner", "outer", (IV * (30.01 / 30.0), IF), (OV, OF), "no valid push", 1.0, 5.0, 1.0)
    assert line.startswith("'inner' touches its parent 'outer' (out by under 0.05 mm): "), line
    assert "by 1 mm more (its `grow_mm` lowered by 1: `grow_mm: -1` if it has none)" in line
    far = fit_problem("inner", "outer", (IV + [12.0, 0, 0], IF), (OV, OF), "no valid push", 1.0, 5.0, 1.0)
    depth = float(far.split("by up to ")[1].split(" mm")[0])
    assert depth > 10 and f"by {np.ceil(depth + 1):.0f} mm more" in far
