"""A cavity must not depend on the print size: the same nested pair printed at 85 mm and at 180 mm (issue 12).

The paper's gap is the same in mm at every size, so at a larger print it is a smaller share of the child. The
convex cavity's quality repair (a flip across a near-flat edge of the hull) moves the surface by a length of the
child's own shape; it was paid for from half the gap only, which covers the flip at 85 mm but not at 180 mm."""

from __future__ import annotations

import manifold3d as m3d
import numpy as np
import pytest

from nestcraft.geometry.measure import triangle_angles
from nestcraft.meshcheck import mesh_report
from nestcraft.tasks.cut import envelope
from nestcraft.tasks.cut.envelope import HULL_SLACK, convex_cavity, level_cavities
from nestcraft.tasks.nesting.fit import inside, min_distance
from nestcraft.tasks.nesting.paper import cavity_gap_mm
from nestcraft.tolerances import TOL

from .conftest import icosphere

MODEL = 85.0  # model units across the level: mm_per_unit = size / MODEL
GAP_MM = cavity_gap_mm(0.2)  # 0.5 mm for 0.2 mm card


def kite(bend: float = 0.165) -> tuple[np.ndarray, np.ndarray]:
    """A 15 x 2.2 x 5 convex child (model units) whose top is a kite bent by `bend` along its long diagonal: the
    hull splits it along that diagonal into two 8.4 degree slivers, and the flip to the short diagonal (16.7
    degree angles) moves the surface in by about `bend`. It is thin enough that its gap is the paper's at both
    sizes (a tenth of 2.2 units is under 0.5 mm at 180 mm)."""
    P = np.array([[-7.5, 0.0, bend], [7.5, 0.0, bend], [0.0, -1.1, 0.0], [0.0, 1.1, 0.0], [0.0, 0.0, -5.0]])
    m = m3d.Manifold.hull_points(P).to_mesh64()
    return np.asarray(m.vert_properties, float)[:, :3], np.asarray(m.tri_verts, np.int64)


def test_kite_hull_has_the_sliver_the_repair_must_flip():
    V, F = kite()
    assert len(F) == 6 and 8.0 < np.degrees(triangle_angles(V, F)).min() < TOL.min_angle_deg


@pytest.mark.parametrize("size_mm", [85.0, 180.0])
def test_convex_cavity_is_repaired_at_every_print_size(size_mm):
    V, F = kite()
    mpu = size_mm / MODEL
    gap = GAP_MM / mpu
    cavity = convex_cavity(V, gap, mpu)
    assert cavity is not None
    C, CT = cavity
    r = mesh_report(C, CT)
    assert r.closed_manifold and r.genus == 0 and not r.self_intersections
    assert np.degrees(triangle_angles(C, CT)).min() >= TOL.min_angle_deg
    assert np.linalg.norm(C[CT] - C[CT][:, [1, 2, 0]], axis=2).min() * mpu >= TOL.cut_min_edge_mm
    assert min_distance(C, CT, V, F) >= HULL_SLACK * gap * 0.999  # the repair keeps half the gap at least
    assert inside(V, F, C, CT)
    # the room is spent only where half the gap does not pay for the flip: at most a third of the fidelity
    assert min_distance(C, CT, V, F) * mpu <= GAP_MM + TOL.cavity_fidelity_mm / 3


def test_without_room_the_repair_fails_only_at_the_larger_print(monkeypatch):
    """The failure being fixed: half the gap pays for the flip at 85 mm, not at 180 mm."""
    V, F = kite()
    monkeypatch.setattr(envelope, "HULL_ROOM", (0.0,))
    assert convex_cavity(V, GAP_MM / (85.0 / MODEL), 85.0 / MODEL) is not None
    assert convex_cavity(V, GAP_MM / (180.0 / MODEL), 180.0 / MODEL) is None


@pytest.mark.parametrize("size_mm", [85.0, 180.0])
def test_nested_kite_gets_its_convex_cavity_at_every_print_size(size_mm):
    """The level's cavities with convex hulls (the cut's fallback): the kite in a ball gets its hull, clear of
    the ball, at both sizes."""
    V, F = kite()
    outer = icosphere(3, 30.0)
    mpu = size_mm / MODEL
    gaps, cavities = level_cavities(*outer, [(V, F)], mpu, TOL, hull=True, min_gap_mm=GAP_MM)
    assert gaps[0] * mpu == pytest.approx(GAP_MM)  # the paper's gap at both sizes
    C, CT = cavities[0]
    # the repaired hull, not the kite grown vertex by vertex, which keeps its slivers
    assert np.degrees(triangle_angles(C, CT)).min() >= TOL.min_angle_deg
    assert inside(V, F, C, CT) and inside(C, CT, *outer)
