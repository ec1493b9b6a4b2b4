"""Cutting a nested level into pieces: validity of every piece, nesting checks, fallback over views.

Levels: an outer papermesh from `approximate` (bumpy ellipsoid, ~150 mm at print scale) with one child
papermesh or two coarse ellipsoids side by side; an icosphere level cut through its vertices; a bent
tube (an arch standing on two arms) whose cut gives two pieces on one side, or a sealed handle.
Every property is re-measured here (meshcheck, exact distances, manifold3d volumes).
"""

from __future__ import annotations

import dataclasses

import manifold3d as m3d
import numpy as np
import pytest

import nestcraft.tasks.cut.envelope as envelope
from nestcraft import shapes
from nestcraft.errors import BudgetError, NestingError
from nestcraft.meshcheck import face_normals, is_closed_genus0, mesh_report, papermesh_problems, triangle_angles
from nestcraft.tasks.cut.envelope import (
    CAVITY_GAP_FRAC,
    HULL_MOVE,
    ROOM_SHARE,
    cavity_gaps,
    convex_cavity,
    cut_level,
    grow,
    grow_cavities,
)
from nestcraft.tasks.cut.plane_search import search_planes
from nestcraft.tasks.nesting.fit import inside, min_distance
from nestcraft.tasks.nesting.proximity import point_mesh_distance
from nestcraft.tasks.papermesh.approximate import approximate
from nestcraft.tasks.papermesh.shrinkwrap import icosphere
from nestcraft.tasks.viewpoint.entropy import area_centroid
from nestcraft.tolerances import TOL

MM = 75.0  # mm per unit: the outer spans ~150 mm
BUDGET = 150


def bumpy(scale, centre=(0.0, 0.0, 0.0), seed=0):
    return shapes.bumpy(4, seed, bumps=8, max_freq=5.0, scale=scale, centre=centre)


def ellipsoid(scale, centre, level=1):
    V, F = icosphere(level)
    return V * np.asarray(scale) + centre, F


def arch(R, r, arm, k, step):
    """A tube of radius r along an arch (half circle of radius R in the xz-plane, top at z = R) that stands
    on two straight arms down to z = -arm; k vertices per ring, rings about `step` apart, cone ends."""
    path = [np.array([R, 0.0, z]) for z in np.linspace(-arm, 0, max(2, round(arm / step)) + 1)[:-1]]
    m = max(3, round(np.pi * R / step))
    path += [np.array([R * np.cos(t), 0.0, R * np.sin(t)]) for t in np.linspace(0, np.pi, m + 1)]
    path += [np.array([-R, 0.0, z]) for z in np.linspace(0, -arm, max(2, round(arm / step)) + 1)[1:]]
    P = np.array(path)
    tangent = np.gradient(P, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    y = np.array([0.0, 1.0, 0.0])
    ring = []
    for p, t in zip(P, tangent, strict=True):
        u = np.cross(y, t)
        ring.append([p + r * (np.cos(a) * u + np.sin(a) * y) for a in 2 * np.pi * np.arange(k) / k])
    V = np.concatenate(ring + [P[:1] - 0.5 * r * tangent[:1], P[-1:] + 0.5 * r * tangent[-1:]])
    F = []
    for i in range(len(P) - 1):
        for j in range(k):
            a, b, c, d = i * k + j, i * k + (j + 1) % k, (i + 1) * k + j, (i + 1) * k + (j + 1) % k
            F += [(a, c, b), (b, c, d)]
    s, e = len(P) * k, len(P) * k + 1
    F += [(s, a, b) for a, b in zip(range(k), [(j + 1) % k for j in range(k)], strict=True)]
    last = (len(P) - 1) * k
    F += [(e, last + (j + 1) % k, last + j) for j in range(k)]
    F = np.array(F, np.int64)
    if mesh_report(V, F).volume < 0:
        F = F[:, ::-1].copy()
    return V, F


def centroid_of(children):
    V = np.concatenate([v for v, _ in children])
    offsets = np.cumsum([0] + [len(v) for v, _ in children[:-1]])
    return area_centroid(V, np.concatenate([f + o for (_, f), o in zip(children, offsets, strict=True)]))


@pytest.fixture(scope="module")
def outer():
    a = approximate(*bumpy((1.0, 0.9, 1.1)), BUDGET, MM)
    return a.vertices, a.faces


@pytest.fixture(scope="module")
def one_child(outer):
    a = approximate(*bumpy((0.55, 0.5, 0.6), (0.0, 0.0, 0.05), seed=1), 100, MM)
    kids = [(a.vertices, a.faces)]
    _assert_nested(outer, kids)
    return kids


@pytest.fixture(scope="module")
def two_children(outer):
    kids = [ellipsoid((0.32, 0.36, 0.42), (-0.42, 0.0, 0.0)), ellipsoid((0.3, 0.34, 0.4), (0.42, 0.05, 0.0))]
    _assert_nested(outer, kids)
    return kids


def _assert_nested(outer, kids):
    for V, F in kids:
        assert papermesh_problems(mesh_report(V, F), MM) == ()
        assert inside(V, F, *outer) and min_distance(V, F, *outer) * MM >= TOL.clearance_mm
    for i in range(len(kids)):
        for j in range(i):
            assert min_distance(*kids[i], *kids[j]) * MM >= TOL.clearance_mm


def _solid(V, F):
    m = m3d.Manifold(m3d.Mesh(vert_properties=np.asarray(V, np.float32), tri_verts=np.asarray(F, np.uint32)))
    assert m.status() == m3d.Error.NoError
    return m


PIECE_TOL = dataclasses.replace(TOL, min_edge_mm=TOL.cut_min_edge_mm)  # what a cut piece must meet


def check_cut(result, outer, kids, mm=MM):
    """Everything a valid cut must satisfy, re-measured independently of the result's own reports."""
    n, c = result.plane.normal, result.plane.offset
    size = float(np.linalg.norm(np.ptp(outer[0], axis=0)))
    names = [p.name for p in result.pieces]
    assert len(set(names)) == len(names) and "top" in names and "bottom" in names
    for p in result.pieces:
        r = mesh_report(p.vertices, p.faces)
        assert is_closed_genus0(r), (p.name, r)
        assert r.volume > 0 and r.self_intersections == 0 and r.degenerate_faces == 0
        assert r.min_angle_deg >= TOL.min_angle_deg, (p.name, r.min_angle_deg)
        assert r.min_edge * mm >= TOL.cut_min_edge_mm, (p.name, r.min_edge * mm)
        assert papermesh_problems(r, mm, PIECE_TOL) == ()
        # the cap: planar (within 1e-6 of the size), facing the other side, and every rim on it
        assert p.cap.any()
        cap_v = np.unique(p.faces[p.cap])
        assert np.abs(p.vertices[cap_v] @ n - c).max() <= 1e-6 * size
        sign = 1.0 if p.name.startswith("top") else -1.0
        assert np.allclose(face_normals(p.vertices, p.faces[p.cap]) @ n, -sign, atol=1e-9)
        assert (sign * (p.vertices @ n - c) >= -1e-9 * size).all()  # on its side: pieces meet only on the plane
        for V, F in kids:
            assert min_distance(p.vertices, p.faces, V, F) > 0.0
    for (V, F), (cv, cf) in zip(kids, result.cavities, strict=True):
        assert inside(V, F, *outer)
        assert inside(V, F, cv, cf)  # the child is free inside its cavity
    for i, a in enumerate(result.pieces):
        for b in result.pieces[:i]:
            if a.name[:3] == b.name[:3]:
                assert min_distance(a.vertices, a.faces, b.vertices, b.faces) > 0.0
    envelope = _solid(*outer)
    for cv, cf in result.cavities:
        envelope = envelope - _solid(cv, cf)
    total = sum(mesh_report(p.vertices, p.faces).volume for p in result.pieces)
    assert total == pytest.approx(envelope.volume(), rel=0.01)
    union = m3d.Manifold.batch_boolean([_solid(p.vertices, p.faces) for p in result.pieces], m3d.OpType.Add)
    xor = (envelope - union).volume() + (union - envelope).volume()
    assert xor <= 0.01 * envelope.volume()  # the pieces are the envelope, not just as much volume
    return result


@pytest.mark.parametrize("normal", [(0.3, -0.5, 1.0), (1.0, 0.4, 0.2)])
def test_one_child(outer, one_child, normal):
    result = cut_level(*outer, one_child, np.array(normal), centroid_of(one_child), MM, BUDGET)
    check_cut(result, outer, one_child)
    assert sorted(p.name for p in result.pieces) == ["bottom", "top"]
    for p in result.pieces:  # outer surface, cavity surface and cap in every piece, within 2x the budget
        assert set(np.unique(p.source)) == {-1, 0, 1}
        assert p.report.n_faces <= 2 * BUDGET


def test_two_children(outer, two_children):
    result = cut_level(*outer, two_children, np.array([0.1, 0.3, 1.0]), centroid_of(two_children), MM, BUDGET)
    check_cut(result, outer, two_children)
    for p in result.pieces:
        assert set(np.unique(p.source)) == {-1, 0, 1, 2}
        cap = mesh_report(p.vertices, p.faces[p.cap])
        assert cap.holes == 3  # the outer rim and one rim per cavity


@pytest.mark.slow  # fast: test_cavities' convex-cavity flips and Colin27 hull cut
def test_convex_cavities(outer):
    """With `hull_cavities`, a coarse bean bent by 150 degrees gets its convex hull grown by the gap as its
    cavity: convex (its volume is that of its own hull, 10 % more than the bean's grown cavity), clear of the
    child, and the cut is valid like any other (check_cut)."""
    from nestcraft.tasks.input.procedural import source_surface

    V, F = source_surface({"procedural": "bean", "radii_mm": [0.4, 0.16, 0.18], "centre_mm": [0.0, -0.1, 0.0],
                           "bend_deg": 150, "subdivisions": 4})
    a = approximate(V, F, 30, MM)
    kids = [(a.vertices, a.faces)]
    _assert_nested(outer, kids)
    grown = grow(a.vertices, a.faces, 0.01)
    assert mesh_report(grown, a.faces).volume < 0.92 * m3d.Manifold.hull_points(grown).volume()  # not convex
    result = cut_level(*outer, kids, np.array([0.1, 0.2, 1.0]), centroid_of(kids), MM, BUDGET, hull_cavities=True)
    check_cut(result, outer, kids)
    (cv, cf), = result.cavities
    assert mesh_report(cv, cf).volume == pytest.approx(m3d.Manifold.hull_points(cv).volume(), rel=1e-6)
    assert min_distance(a.vertices, a.faces, cv, cf) > 0.0
    # bent by 120 degrees, the grown hull's faces across the hollow are slivers; flips repair them
    V, F = source_surface({"procedural": "bean", "radii_mm": [0.4, 0.16, 0.18], "centre_mm": [0.0, -0.1, 0.0],
                           "bend_deg": 120, "subdivisions": 4})
    b = approximate(V, F, 30, MM)
    hull = m3d.Manifold.hull_points(b.vertices).to_mesh64()
    H, T = np.asarray(hull.vert_properties, float)[:, :3], np.asarray(hull.tri_verts, np.int64)
    assert np.degrees(np.nan_to_num(triangle_angles(grow(H, T, 0.01, max_move=HULL_MOVE), T)).min()) < 10.0
    cv, cf = convex_cavity(b.vertices, 0.01, MM)
    assert np.degrees(np.nan_to_num(triangle_angles(cv, cf)).min()) >= 10.0
    assert np.linalg.norm(cv[cf] - cv[cf][:, [1, 2, 0]], axis=2).min() * MM >= 2.0
    assert min_distance(b.vertices, b.faces, cv, cf) >= 0.5 * 0.01 * 0.999


def test_plane_that_misses_a_child(outer, two_children):
    point = area_centroid(*two_children[0])  # x = -0.42: the plane x = -0.42 misses the child at x = +0.42
    with pytest.raises(NestingError, match="misses child 1"):
        cut_level(*outer, two_children, np.array([1.0, 0.0, 0.0]), point, MM, BUDGET)


def test_cavity_gap_grows_with_the_room_around_the_child(outer, one_child):
    """The gap is 0.4 of the child's distance to the outer and its siblings, within [0.35 clearance, 1 mm]:
    wide enough that rim chords across a small child's cavity do not reach the child."""
    from nestcraft.tasks.cut.envelope import GAP_SHARE, MAX_GAP_MM, THIN_SHARE

    V, F = one_child[0]
    d = min_distance(V, F, *outer) * MM
    X = V - V.mean(axis=0)
    thin = np.ptp(X @ np.linalg.eigh(X.T @ X)[1][:, 0]) * MM
    (gap,) = cavity_gaps(*outer, one_child, MM)
    assert gap * MM == pytest.approx(np.clip(min(GAP_SHARE * d, THIN_SHARE * thin), CAVITY_GAP_FRAC * TOL.clearance_mm,
                                             MAX_GAP_MM))
    flat = [(V * [1.0, 1.0, 0.05] + V.mean(axis=0) * [0.0, 0.0, 0.95], F)]  # a thin disc in the same place
    (g_flat,) = cavity_gaps(*outer, flat, MM)
    assert g_flat * MM == pytest.approx(max(CAVITY_GAP_FRAC * TOL.clearance_mm,
                                            min(THIN_SHARE * np.ptp(flat[0][0][:, 2]) * MM, MAX_GAP_MM)), rel=0.05)
    far = [(area_centroid(V, F) + 0.3 * (V - area_centroid(V, F)), F)]
    (g_far,) = cavity_gaps(*outer, far, MM)
    assert min_distance(*far[0], *outer) * MM * GAP_SHARE > MAX_GAP_MM  # the premise: plenty of room
    assert g_far * MM == pytest.approx(MAX_GAP_MM)


def test_fallback_skips_bad_and_duplicate_planes(outer, two_children):
    directions = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.001], [0.1, 0.3, 1.0], [0.0, 0.0, 1.0]])
    point = centroid_of(two_children)  # x ~ 0: the plane x = 0 runs between the children
    found = search_planes(outer, two_children, directions, point, MM, BUDGET)
    result, attempts = found.result, found.attempts
    assert [a.rank for a in attempts] == [0, 1, 2]
    assert "misses child" in attempts[0].reason and attempts[1].reason.startswith("skipped") and attempts[2].ok
    assert result.plane.normal == pytest.approx(directions[2] / np.linalg.norm(directions[2]))
    check_cut(result, outer, two_children)


@pytest.mark.slow
def test_outer_that_misses_the_limits_is_not_retried_with_convex_cavities(outer, one_child):
    """Edges of 40 mm are out of reach for the outer's repair: its BudgetError says so (`outer_cut`), and the
    fallback passes on to the next plane without the convex-cavity retry, which cannot change the outer."""
    tol = dataclasses.replace(TOL, min_edge_mm=40.0, cut_min_edge_mm=40.0)
    normal, point = np.array([0.1, 0.3, 1.0]), centroid_of(one_child)
    with pytest.raises(BudgetError, match="repaired cut of the outer") as info:
        cut_level(*outer, one_child, normal, point, MM, BUDGET, tol)
    assert info.value.outer_cut
    with pytest.raises(NestingError, match="no valid cut") as info:
        search_planes(outer, one_child, normal[None], point, MM, BUDGET, tol=tol)
    assert "of the outer" in str(info.value) and "with convex cavities" not in str(info.value)


def test_fallback_start_precheck_and_accept(outer, two_children):
    """`start` passes over distinct planes, `precheck` rejects before cutting, `accept` after."""
    directions = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.1, 0.3, 1.0], [0.3, -0.2, 1.0], [-0.3, 0.1, 1.0]])
    point = centroid_of(two_children)
    seen = []

    def accept(result):
        seen.append(result.plane.normal)
        return "unstable (test)" if len(seen) == 1 else None

    found = search_planes(outer, two_children, directions, point, MM, BUDGET, start=1,
                          precheck=lambda n: "tilted" if n[1] > 0.25 else None, accept=accept)
    result, attempts = found.result, found.attempts
    reasons = [a.reason for a in attempts]
    assert reasons[0].startswith("skipped: start") and "same plane" in reasons[1]
    assert reasons[2] == "skipped: tilted" and reasons[3] == "unstable (test)" and attempts[4].ok
    assert attempts[3].cut_s > 0 and attempts[3].check_s >= 0
    assert result.plane.normal == pytest.approx(directions[4] / np.linalg.norm(directions[4]))
    check_cut(result, outer, two_children)


def test_fallback_gives_up(outer, two_children):
    directions = np.array([[1.0, 0.0, 0.0], [1.0, 0.1, 0.0], [1.0, -0.1, 0.1]])
    with pytest.raises(NestingError, match="no valid cut in 3 attempts"):
        search_planes(outer, two_children, directions, centroid_of(two_children), MM, BUDGET, max_attempts=3)


def test_deterministic(outer, one_child):
    args = (*outer, one_child, np.array([0.3, -0.5, 1.0]), centroid_of(one_child), MM, BUDGET)
    a, b = cut_level(*args), cut_level(*args)
    for p, q in zip(a.pieces, b.pieces, strict=True):
        assert p.name == q.name and np.array_equal(p.vertices, q.vertices) and np.array_equal(p.faces, q.faces)


def test_plane_through_vertices():
    """Icosphere levels cut by z = 0, which contains vertices and edges of both surfaces."""
    V, F = icosphere(2)
    outer = (V, F)
    kids = [(V2 * 0.5, F2) for V2, F2 in [icosphere(1)]]
    assert (np.abs(V[:, 2]) < 1e-12).sum() > 0
    result = cut_level(*outer, kids, np.array([0.0, 0.0, 1.0]), np.zeros(3), MM, 320)
    check_cut(result, outer, kids)


def test_grown_cavity_contains_the_child(one_child):
    V, F = one_child[0]
    gap = CAVITY_GAP_FRAC * TOL.clearance_mm / MM
    G = grow(V, F, gap)
    assert inside(V, F, G, F)
    assert min_distance(V, F, G, F) >= 0.9 * gap
    assert mesh_report(G, F).self_intersections == 0


def test_grown_cavity_clears_a_spiky_child():
    """Spikes make saddle vertices where one normal would move some incident faces inward (a single
    1/cos-lengthened normal leaves 0.40 gap here); the projected moves keep > half the gap everywhere."""
    V, F = icosphere(2)
    V[[0, 7, 20]] *= 2.2
    gap = 0.05
    G = grow(V, F, gap)
    assert inside(V, F, G, F)
    assert min_distance(V, F, G, F) >= 0.5 * gap
    assert mesh_report(G, F).self_intersections == 0


def test_cavity_that_would_meet_the_outer_is_capped_there_and_halved_only_when_that_fails(monkeypatch):
    """A spiky child whose spike tip comes within 0.06 of the outer: growing it by 0.05 moves the tip up to
    3 x that, across the outer. Each vertex's move is capped at ROOM_SHARE of its room to the outer, so the
    gap stays whole and the tip keeps 1 - ROOM_SHARE of its room; without the cap (a share no cap binds) the
    gap is halved until the cavity clears the outer. A second child with room keeps its full gap."""
    V, F = icosphere(2)
    V[0] *= 2.2  # the spike
    tip = V[0] / np.linalg.norm(V[0])
    OV, OF = icosphere(3)
    OV = OV * 3.0
    near = (V + tip * (min_distance(V, F, OV, OF) - 0.06), F)
    far = (0.3 * V - 1.5 * tip, F)
    assert 0.05 < min_distance(*near, OV, OF) < 0.07
    assert min_distance(grow(*near, 0.05), F, OV, OF) == 0.0  # the full gap would cross the outer
    gaps, cavities = grow_cavities(OV, OF, [near, far], [0.05, 0.05])
    assert gaps == [0.05, 0.05]
    room = point_mesh_distance(near[0], OV, OF)[0]
    assert (point_mesh_distance(cavities[0][0], OV, OF)[0] >= (1 - ROOM_SHARE) * room * (1 - 1e-9)).all()
    monkeypatch.setattr(envelope, "ROOM_SHARE", np.inf)
    halved, uncapped = grow_cavities(OV, OF, [near, far], [0.05, 0.05])
    assert halved[0] < 0.05 and halved[1] == 0.05
    for cavs in (cavities, uncapped):
        for (cv, cf), kid in zip(cavs, [near, far], strict=True):
            assert min_distance(cv, cf, OV, OF) > 0.0
            assert inside(*kid, cv, cf)
        assert min_distance(*cavs[0], *cavs[1]) > 0.0


def test_two_pieces_on_one_side():
    """An arch cut through both arms: the arms' stumps are two bottom pieces, one with the child's cavity."""
    outer = arch(1.0, 0.45, 0.8, 8, 0.3)
    kids = [ellipsoid((0.22, 0.22, 0.22), (1.0, 0.0, -0.4))]
    _assert_nested(outer, kids)
    result = cut_level(*outer, kids, np.array([0.0, 0.0, 1.0]), area_centroid(*kids[0]), 60.0, BUDGET)
    check_cut(result, outer, kids, mm=60.0)
    assert sorted(p.name for p in result.pieces) == ["bottom", "bottom.2", "top"]
    with_cavity = sorted(p.name for p in result.pieces if (p.source == 1).any())
    assert with_cavity[-1] == "top" and len(with_cavity) == 2  # the top and one of the stumps


def test_sealed_handle_is_rejected():
    """An arch-shaped child cut through both arms would leave a handle in the top piece."""
    outer = arch(1.0, 0.45, 0.8, 8, 0.3)
    kids = [arch(1.0, 0.2, 0.7, 6, 0.2)]
    _assert_nested(outer, kids)
    with pytest.raises(NestingError, match="genus"):
        cut_level(*outer, kids, np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -0.4]), 60.0, BUDGET)


def test_a_failed_cut_names_the_children_not_their_numbers():
    """The geometry numbers a level's children; the level's error says which structures they are."""
    from nestcraft.tasks.cut.level_cut import child_names

    names = ["thalamus", "striatum-left", "striatum-right"]
    said = child_names("[1] cut: cavity 0 meets its child; with shared cavities: children 1, 2 are too close; "
                       "children 0 and 2 are closer than the clearance; cavity 1+2 reached min angle 8.81 deg and "
                       "min edge 2.31 mm; the plane misses child 'thalamus'; 12 attempts", names)
    assert said == ("[1] cut: cavity 'thalamus' meets its child; with shared cavities: children 'striatum-left', "
                    "'striatum-right' are too close; children 'thalamus' and 'striatum-right' are closer than the "
                    "clearance; cavity 'striatum-left'+'striatum-right' reached min angle 8.81 deg and min edge "
                    "2.31 mm; the plane misses child 'thalamus'; 12 attempts")
