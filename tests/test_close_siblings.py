"""Close siblings (issue 12): two children of one parent closer than the wall they need between them.

Two cavities side by side need a cavity gap around each child and the parent piece's two walls between the
cavities: `paper.sibling_gap_mm` (1.4 mm for 0.2 mm card), more than the nesting clearance (1.0 mm). Siblings
the fit left 1.0-1.4 mm apart got cavities whose gaps the cut halved below the paper's gap (Colin27's thalamus
and right striatum at 180 mm, 1.17 mm apart). And coarse siblings meeting edge to edge got no push at all
(only vertices near the other surface were pushed), so they stayed closer than asked."""

from __future__ import annotations

import manifold3d as m3d
import numpy as np
import pytest

from nestcraft.geometry.measure import face_areas
from nestcraft.meshcheck import mesh_report
from nestcraft.tasks.cut.envelope import KEEP_OUT_FRAC
from nestcraft.tasks.cut.level_cut import open_level, subtree_density
from nestcraft.tasks.nesting.fit import fit_hierarchy, inside, min_distance, separate
from nestcraft.tasks.nesting.paper import cavity_gap_mm, nesting_clearance_mm, sibling_gap_mm

from .conftest import icosphere

PAPER_MM = 0.2
CLEARANCE = nesting_clearance_mm(1.0, PAPER_MM)  # 1.0 mm: the catalog's floor
SIBLING = sibling_gap_mm(PAPER_MM)  # 1.4 mm
MIN_EDGE = 2.0  # mm (model units are mm here)


def _mesh(m: m3d.Manifold) -> tuple[np.ndarray, np.ndarray]:
    mm = m.to_mesh64()
    return np.asarray(mm.vert_properties, float)[:, :3], np.asarray(mm.tri_verts, np.int64)


def box() -> tuple[np.ndarray, np.ndarray]:
    """The parent: a 70 x 50 x 40 mm box standing on its flat bottom."""
    return _mesh(m3d.Manifold.cube((70.0, 50.0, 40.0), center=True).translate((0.0, 0.0, 20.0)))


def pebble(x: float) -> tuple[np.ndarray, np.ndarray]:
    """A coarse ellipsoid (an icosahedron turned off its axes and stretched to 16 x 24 x 12 mm; edges of 8 to
    13 mm) centred at (x, 0, 20): a child lying flat."""
    V, F = icosphere(0, 1.0)
    t = np.radians(20.0)
    turn = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(t), -np.sin(t)], [0.0, np.sin(t), np.cos(t)]])
    return (V @ turn.T) * np.array([8.0, 12.0, 6.0]) + np.array([x, 0.0, 20.0]), F


def close_pair(gap_mm: float) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The box and two pebbles side by side along x whose surfaces are `gap_mm` apart."""
    a, b = pebble(-9.0), pebble(9.0)
    d = min_distance(*a, *b)
    shift = (d - gap_mm) / 2
    return {"parent": box(), "a": (a[0] + [shift, 0, 0], a[1]), "b": (b[0] - [shift, 0, 0], b[1])}


PARENTS = {"parent": None, "a": "parent", "b": "parent"}
ORDER = ["parent", "a", "b"]


@pytest.fixture(scope="module")
def fitted():
    meshes = close_pair(1.1)  # over the clearance, under the sibling gap
    assert CLEARANCE < min_distance(*meshes["a"], *meshes["b"]) < SIBLING
    out, moves = fit_hierarchy(meshes, PARENTS, ORDER, CLEARANCE, MIN_EDGE, 1.0, sibling_clearance=SIBLING)
    return meshes, out, moves


def test_close_siblings_are_parted_by_the_sibling_gap(fitted):
    meshes, out, moves = fitted
    for g in ("a", "b"):
        r = mesh_report(*out[g])
        assert r.closed_manifold and r.genus == 0 and not r.self_intersections and r.volume > 0
        assert np.array_equal(out[g][1], meshes[g][1])  # same faces, only moved
        assert inside(*out[g], *out["parent"]) and min_distance(*out[g], *out["parent"]) >= CLEARANCE
        assert moves[g]["method"].startswith("apart:")
        assert moves[g]["max_move"] < SIBLING  # a local move, not a shrink of the whole
    assert min_distance(*out["a"], *out["b"]) >= SIBLING


def test_without_a_sibling_gap_the_fit_keeps_them_at_the_clearance():
    meshes = close_pair(1.1)
    out, moves = fit_hierarchy(meshes, PARENTS, ORDER, CLEARANCE, MIN_EDGE, 1.0)
    assert moves["a"]["method"] == moves["b"]["method"] == "none"
    assert min_distance(*out["a"], *out["b"]) == pytest.approx(1.1)


def test_coarse_siblings_meeting_edge_to_edge_are_parted():
    """Two tetrahedra whose closest points are inside a crossing pair of edges (no vertex near the other): the
    push must see the edges. Their 10 mm edges are at the minimum, so shrinking them is no way out."""
    tet = np.array([[5.0, 0.0, -5 / np.sqrt(2)], [-5.0, 0.0, -5 / np.sqrt(2)],
                    [0.0, 5.0, 5 / np.sqrt(2)], [0.0, -5.0, 5 / np.sqrt(2)]])
    F = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]], np.int64)
    lo = tet @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float).T  # turned a quarter: its top edge along x
    up = tet * [1, 1, -1] + [0.0, 0.0, 2 * 5 / np.sqrt(2) + 1.1]  # mirrored above: bottom edge along y, 1.1 apart
    F_up = F[:, ::-1]
    assert min_distance(lo, F, up, F_up) == pytest.approx(1.1)
    edge = 10.0
    r = separate(lo, F, up, F_up, SIBLING, min_edge_units=edge)
    assert r.clearance >= SIBLING and min_distance(r.a.vertices, F, r.b.vertices, F_up) >= SIBLING
    for X, XF in ((r.a.vertices, F), (r.b.vertices, F_up)):
        assert np.linalg.norm(X[XF] - X[XF][:, [1, 2, 0]], axis=2).min() >= edge * (1 - 1e-9)
        assert mesh_report(X, XF).volume > 0


def test_close_siblings_get_full_cavities_and_stand(fitted):
    """The fitted pair cut open: every piece closed, each cavity at least the paper's gap from its child, and the
    level stands assembled and opened."""
    _, out, _ = fitted
    kids = {g: out[g] for g in ("a", "b")}
    areas = {g: float(face_areas(*m).sum()) for g, m in kids.items()}
    densities = {g: subtree_density(g, {}, areas, 160.0) for g in kids}
    level = open_level(out["parent"], kids, densities, np.array([[0.0, 0.0, 1.0]]), 1.0, 12, name="parent",
                       max_attempts=1, paper_mm=PAPER_MM)
    gap = cavity_gap_mm(PAPER_MM)
    for p in level.cut.pieces:
        r = p.report
        assert r.closed_manifold and r.components == 1 and r.genus == 0 and r.volume > 0
    for k, (g, (V, F)) in enumerate(kids.items()):
        cv, cf = level.cut.cavities[k]
        assert inside(V, F, cv, cf) and min_distance(cv, cf, V, F) >= gap * (1 - 1e-9), g
        for p in level.cut.pieces:  # the rim repair may take a cavity's wall at most half way to its child
            own = p.source == 1  # the shared cavity carries its first child's source
            assert own.any()
            assert min_distance(p.vertices, p.faces[own], V, F) >= KEEP_OUT_FRAC * gap * (1 - 1e-9), (g, p.name)
    assert "shared cavities: children 0, 1" in level.cut.notes
    assert level.stability is not None and level.stability.stable, level.stability.failures
