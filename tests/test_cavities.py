"""Cavity repairs on real coarse nuclei: a grown cavity that its child pokes through is pushed out there, a
convex cavity with a sliver face is repaired by flips, the plane slides to cut children at several depths, and
the Colin27 brain with its five children is cut only with the cavities' own repair slack."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import manifold3d as m3d
import numpy as np
import pytest

from nestcraft.errors import BudgetError
from nestcraft.meshcheck import mesh_report, triangle_angles
from nestcraft.tasks.cut.envelope import HULL_MOVE, bulge_where_crossed, convex_cavity, cut_level, grow, plane_point
from nestcraft.tasks.nesting.fit import min_distance
from nestcraft.tasks.nesting.hierarchy import to_manifold
from nestcraft.tasks.nesting.proximity import point_mesh_distance
from nestcraft.tolerances import TOL

from .conftest import icosphere
from .test_cut import check_cut

NUCLEI = np.load(Path(__file__).parent / "data" / "nuclei" / "colin27-110mm.npz")
GAP = 0.695  # mm: the gap the cut step gave these two children
BRAIN = np.load(Path(__file__).parent / "data" / "nuclei" / "colin27-brain-85mm.npz")
BRAIN_KIDS = ("thalamus", "striatum_left", "striatum_right", "hippocampus_left", "hippocampus_right")


def nucleus(name: str) -> tuple[np.ndarray, np.ndarray]:
    return NUCLEI[f"{name}_vertices"].astype(float), NUCLEI[f"{name}_faces"].astype(np.int64)


def poke_volume(V, F, G) -> float:
    return float((to_manifold(V, F, "child") - to_manifold(G, F, "cavity")).volume())


def test_grown_cavity_that_the_child_pokes_through_is_pushed_out_there():
    V, F = nucleus("striatum_left")
    G = grow(V, F, GAP)
    assert min_distance(G, F, V, F) == 0.0 and poke_volume(V, F, G) > 0.1  # the failure being repaired
    B = bulge_where_crossed(V, F, G, GAP)
    assert min_distance(B, F, V, F) > 0.0 and poke_volume(V, F, B) == 0.0
    r = mesh_report(B, F)
    assert r.closed_manifold and r.genus == 0 and not r.self_intersections
    moved = np.linalg.norm(B - G, axis=1)
    assert 0 < (moved > 0).sum() < len(V) / 2 and moved.max() <= 2 * GAP  # only around the crossing, a little


def test_convex_cavity_with_a_sliver_is_repaired_by_flips():
    V, F = nucleus("thalamus")
    hull = m3d.Manifold.hull_points(V).to_mesh64()
    H, T = np.asarray(hull.vert_properties, float)[:, :3], np.asarray(hull.tri_verts, np.int64)
    raw = grow(H, T, GAP, max_move=HULL_MOVE)
    assert np.degrees(np.nan_to_num(triangle_angles(raw, T)).min()) < TOL.min_angle_deg  # the sliver
    cavity = convex_cavity(V, GAP, 1.0)
    assert cavity is not None
    C, CT = cavity
    assert np.degrees(np.nan_to_num(triangle_angles(C, CT)).min()) >= TOL.min_angle_deg
    assert np.linalg.norm(C[CT] - C[CT][:, [1, 2, 0]], axis=2).min() >= TOL.cut_min_edge_mm
    r = mesh_report(C, CT)
    assert r.closed_manifold and r.genus == 0 and not r.self_intersections and len(CT) == len(T)
    assert min_distance(C, CT, V, F) >= 0.5 * GAP * 0.999  # the repair keeps half the gap at least


def _share(children, n, point) -> float:
    c = float(n @ point)
    return min(min(c - (v @ n).min(), (v @ n).max() - c) / np.ptp(v @ n) for v, _ in children)


def test_plane_slides_to_cut_children_at_several_depths():
    # three balls stacked along z: the plane through their centre clips the top one at its bottom pole
    kids = [icosphere(2, 2.0, (0.0, 0.0, 0.0)), icosphere(2, 2.0, (4.5, 0.0, 1.0)), icosphere(2, 2.0, (-4.5, 0, 3.5))]
    n = np.array([0.0, 0.0, 1.0])
    centre = np.array([0.0, 0.0, 1.5])
    assert _share(kids, n, centre) < 0.01
    p = plane_point(kids, n, centre)
    assert _share(kids, n, p) == pytest.approx(0.0625, abs=0.01)  # the best: the middle of [1.5, 2]
    assert np.allclose(np.cross(p - centre, n), 0.0)  # slid along the normal only


def test_plane_through_the_centre_is_kept_when_it_cuts_every_child_well():
    kids = [icosphere(2, 2.0, (0.0, 0.0, 0.0)), icosphere(2, 2.0, (4.5, 0.0, 1.0))]
    centre = np.array([0.0, 0.0, 0.5])
    assert np.array_equal(plane_point(kids, np.array([0.0, 0.0, 1.0]), centre), centre)
    far = [icosphere(2, 1.0, (0.0, 0.0, 0.0)), icosphere(2, 1.0, (0.0, 0.0, 5.0))]  # no plane cuts both
    assert np.array_equal(plane_point(far, np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 2.5])), [0, 0, 2.5])


def _brain_level():
    def mesh(name):
        return BRAIN[f"{name}_vertices"].astype(float), BRAIN[f"{name}_faces"].astype(np.int64)

    return mesh("brain"), [mesh(k) for k in BRAIN_KIDS], BRAIN["normal"], BRAIN["point"]


def test_colin27_brain_is_cut_around_five_children_with_the_cavity_slack():
    outer, kids, n, p = _brain_level()
    result = cut_level(*outer, kids, n, p, 1.0, 150, hull_cavities=True)
    check_cut(result, outer, kids, mm=1.0)
    outer_fidelity = TOL.mean_error_frac * float(np.linalg.norm(np.ptp(outer[0], axis=0)))
    moved = 0.0
    for k, (cv, cf) in enumerate(result.cavities):  # each cavity's repaired faces stay within the slack
        for piece in result.pieces:
            used = np.unique(piece.faces[piece.source == k + 1])
            if len(used):
                d = point_mesh_distance(piece.vertices[used], cv, cf)[0]
                assert d.max() <= TOL.cavity_fidelity_mm * (1 + 1e-9), (k, piece.name)
                moved = max(moved, float(d.max()))
    assert moved > outer_fidelity  # and the slack was used: some cavity moved further than the outer may


def test_colin27_brain_cavity_rims_miss_the_limits_within_the_outers_fidelity():
    outer, kids, n, p = _brain_level()
    only_outer = dataclasses.replace(TOL, cavity_fidelity_mm=0.0)  # cavities repaired within the outer's 1 %
    with pytest.raises(BudgetError, match="cut of the cavity"):
        cut_level(*outer, kids, n, p, 1.0, 150, only_outer, hull_cavities=True)
