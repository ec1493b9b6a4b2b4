"""Mesh checks: topology, orientation, self-intersections, quality figures, welding."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from nestcraft.meshcheck import (
    EXACT_SELF_INTERSECTION_MAX_FACES,
    is_closed_genus0,
    mesh_report,
    papermesh_problems,
    self_intersecting_faces,
    triangle_angles,
    weld,
)
from nestcraft.tasks.papermesh.shrinkwrap import icosphere

TETRA_V = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)
TETRA_F = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])


def _box():
    b = trimesh.creation.box()
    return np.array(b.vertices), np.array(b.faces)


def _octahedron():
    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    return V, F


@pytest.mark.parametrize(
    "mesh, volume, area, angle",
    [
        ((TETRA_V, TETRA_F), 8 / 3, 4 * np.sqrt(3) / 4 * 8, 60.0),
        (_box(), 1.0, 6.0, 45.0),
        (_octahedron(), 4 / 3, 8 * np.sqrt(3) / 4 * 2, 60.0),
    ],
    ids=["tetrahedron", "cube", "octahedron"],
)
def test_platonic_solids_are_closed_genus0_with_exact_measures(mesh, volume, area, angle):
    r = mesh_report(*mesh)
    assert is_closed_genus0(r)
    assert (r.boundary_edges, r.holes, r.non_manifold_edges, r.non_manifold_vertices) == (0, 0, 0, 0)
    assert r.self_intersections == 0 and r.degenerate_faces == 0
    assert r.volume == pytest.approx(volume) and r.area == pytest.approx(area)
    assert r.min_angle_deg == pytest.approx(angle)
    assert papermesh_problems(r, mm_per_unit=100.0) == ()


def test_genus_of_torus_and_takahashi_meshes_match_euler_characteristic(takahashi_meshes):
    t = trimesh.creation.torus(1.0, 0.3)
    assert mesh_report(t.vertices, t.faces).genus == 1
    for name, V, F in takahashi_meshes:
        r = mesh_report(V, F)
        m = trimesh.Trimesh(V, F, process=False)
        assert r.genus == (2 - m.euler_number) // 2, name
        assert r.consistently_oriented == m.is_winding_consistent, name
        assert r.volume == pytest.approx(m.volume, rel=1e-9), name


@pytest.fixture(scope="module")
def takahashi_meshes():
    from tests.conftest import TAKAHASHI

    out = []
    for path in TAKAHASHI[:8]:
        m = trimesh.load(path, process=False, force="mesh")
        out.append((path.name, np.array(m.vertices), np.array(m.faces)))
    return out


def test_open_box_has_one_hole_and_no_genus():
    V, F = _box()
    r = mesh_report(V, F[2:])
    assert r.boundary_edges == 4 and r.holes == 1 and r.genus is None
    assert not is_closed_genus0(r)
    assert any("closed genus-0" in p for p in papermesh_problems(r, 100.0))


def test_orientation_sign_and_consistency():
    V, F = _box()
    inward = mesh_report(V, F[:, ::-1])
    assert inward.volume == pytest.approx(-1.0) and inward.consistently_oriented
    assert any("outward" in p for p in papermesh_problems(inward, 100.0))
    G = F.copy()
    G[0] = G[0, ::-1]
    assert not mesh_report(V, G).consistently_oriented


def test_non_manifold_edge_and_vertex():
    # three triangles on one edge
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
    F = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    r = mesh_report(V, F)
    assert r.non_manifold_edges == 1 and r.genus is None
    # two cubes touching at one corner, welded: a bow-tie vertex
    B, BF = _box()
    V2 = np.vstack([B, B + 1.0])
    F2 = np.vstack([BF, BF + 8])
    welded = mesh_report(*weld(V2, F2))
    assert welded.n_vertices == 15 and welded.non_manifold_vertices == 1 and welded.components == 1
    assert welded.genus is None
    apart = mesh_report(V2, F2)
    assert apart.components == 2 and apart.genus == 0 and apart.non_manifold_vertices == 0


def test_weld_rebuilds_triangle_soup_and_drops_bad_faces():
    V, F = icosphere(2)
    soup = V[F].reshape(-1, 3) + 1e-12  # every corner its own vertex, tiny noise
    sF = np.arange(len(soup)).reshape(-1, 3)
    sF = np.vstack([sF, sF[:1], [[0, 0, 1]]])  # a duplicate face and a degenerate one
    W, WF = weld(soup, sF)
    assert len(W) == len(V) and len(WF) == len(F)
    r = mesh_report(W, WF)
    assert is_closed_genus0(r) and r.volume > 0


def test_self_intersections_exact_and_pymeshlab_agree_on_overlapping_spheres():
    for level in (2, 4):  # 2 * 320 faces (exact test) and 2 * 5120 faces (pymeshlab)
        V, F = icosphere(level)
        VV = np.vstack([V, V + [1.2, 0, 0]])
        FF = np.vstack([F, F + len(V)])
        hit = self_intersecting_faces(VV, FF)
        centers = VV[FF].mean(axis=1)
        in_lens = (np.linalg.norm(centers, axis=1) < 1.05) & (np.linalg.norm(centers - [1.2, 0, 0], axis=1) < 1.05)
        # the faces crossing the intersection circle lie around x = 0.6
        assert hit.any() and np.all(np.abs(centers[hit, 0] - 0.6) < 0.25)
        assert not hit[np.abs(centers[:, 0] - 0.6) > 0.5].any()
        assert in_lens.any()
        apart = np.vstack([V, V + [2.5, 0, 0]])
        assert not self_intersecting_faces(apart, FF).any()
    assert 2 * 320 <= EXACT_SELF_INTERSECTION_MAX_FACES < 2 * 5120


def test_self_intersection_cases_with_shared_vertices_and_folds():
    V, F = icosphere(1)
    poked = V.copy()
    poked[0] *= -1.5  # a vertex pulled through the opposite side
    assert self_intersecting_faces(poked, F).sum() > 0
    assert mesh_report(V, F).self_intersections == 0
    # an edge neighbour folded flat onto its partner
    flat = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.5, 0.2, 0]], float)
    assert self_intersecting_faces(flat, np.array([[0, 1, 2], [1, 0, 3]])).all()
    # a flat cube face split in four coplanar triangles is not self-intersecting
    B, BF = _box()
    assert mesh_report(*trimesh.remesh.subdivide(B, BF)).self_intersections == 0


def test_triangle_angles_and_degenerate_faces():
    V, F = icosphere(3)
    ang = triangle_angles(V, F)
    assert np.allclose(ang.sum(axis=1), np.pi)
    sliver = np.array([[0, 0, 0], [1, 0, 0], [2, 1e-12, 0]], float)
    r = mesh_report(sliver, np.array([[0, 1, 2]]))
    assert r.degenerate_faces == 1 and r.min_angle_deg < 1e-6


def test_papermesh_problems_at_print_scale():
    V, F = icosphere(2)
    r = mesh_report(V, F)
    assert papermesh_problems(r, mm_per_unit=100.0) == ()
    problems = papermesh_problems(r, mm_per_unit=10.0)  # edges of ~0.3 units -> ~3 mm
    assert len(problems) == 1 and "min edge" in problems[0]
