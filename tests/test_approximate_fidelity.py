"""Approximation fidelity (issue 14, item 4): the papermesh is never much worse than plain quadric decimation
plus the quality repair on the same input and budget.

The procedural chamber (a blob with three vessel stumps, one arching back down beside it) is far from its
convex hull: the shrink-wrap alone leaves the arch bridged (about 12 % Hausdorff of the diagonal at 150
faces, where plain QEM has 2.4 %), so the direct candidate must win there.
"""

from __future__ import annotations

import numpy as np
import pymeshlab
import pytest
import trimesh

from nestcraft.meshcheck import is_closed_genus0, mesh_report, papermesh_problems, self_intersecting_faces
from nestcraft.tasks.input.procedural import procedural_surface
from nestcraft.tasks.papermesh import approximate as approximate_module
from nestcraft.tasks.papermesh.approximate import (
    DENSE_SAMPLES,
    _is_sphere,
    approximate,
    surface_distance,
)
from nestcraft.tasks.papermesh.quality import enforce_quality
from nestcraft.tasks.papermesh.refine import untangle
from nestcraft.tasks.papermesh.shrinkwrap import icosphere, sample_surface
from nestcraft.tolerances import TOL

BUDGET = 150
SLACK = 1.10  # the papermesh's errors may exceed plain QEM + repair's by at most this factor


def plain_qem_repaired(V, F, n, mm_per_unit):
    """The baseline: pymeshlab QEM with default settings, then the papermesh quality repair (same limits)."""
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=V, face_matrix=F.astype(np.int32)))
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=n)
    m = ms.current_mesh()
    P, PF = m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64)
    sample = sample_surface(V, F, DENSE_SAMPLES, 0)
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    for _ in range(3):
        P, PF, _ = enforce_quality(P, PF, lambda q: sample.closest(np.reshape(q, (-1, 3)))[0], n,
                                   TOL.min_angle_deg, TOL.min_edge_mm / mm_per_unit * 1.001, 0.005 * diag)
        if not self_intersecting_faces(P, PF).any():
            break
        P, PF = untangle(P, PF)
    return P, PF


def run_case(V, F):
    mpu = 200.0 / np.ptp(V, axis=0).max()
    a = approximate(V, F, BUDGET, mpu)
    P, PF = plain_qem_repaired(V, F, BUDGET, mpu)
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    ours = np.array(surface_distance(V, F, a.vertices, a.faces, n_samples=60_000, seed=11)) / diag
    plain = np.array(surface_distance(V, F, P, PF, n_samples=60_000, seed=11)) / diag
    return mpu, a, ours, plain


@pytest.fixture(scope="module")
def chamber():
    V, F = procedural_surface("chamber", radii_mm=(30, 26, 24), subdivisions=4)
    return V, F, *run_case(V, F)


@pytest.fixture(scope="module")
def ellipsoid():
    V, F = procedural_surface("ellipsoid", radii_mm=(40, 30, 22), subdivisions=4)
    return V, F, *run_case(V, F)


@pytest.mark.parametrize("radii", [(30, 26, 24), (40, 10, 25), (10, 30, 40)])
@pytest.mark.parametrize("rotate", [(0, 0, 0), (10, 20, 30), (33, -71, 12)])
def test_chamber_is_closed_genus0_outward_and_clean(radii, rotate):
    V, F = procedural_surface("chamber", radii_mm=radii, rotate_deg=rotate, centre_mm=(5, -2, 7), subdivisions=3)
    r = mesh_report(V, F)
    assert is_closed_genus0(r) and r.components == 1
    assert r.volume > 0
    assert r.self_intersections == 0 and r.degenerate_faces == 0
    # far from its hull: the vessels leave a large concave region (the arch's span)
    hull = trimesh.Trimesh(V, F, process=False).convex_hull.volume
    assert r.volume < 0.6 * hull


def test_chamber_has_tens_of_thousands_of_faces_and_its_radii():
    V, F = procedural_surface("chamber", radii_mm=(30, 26, 24), subdivisions=4)
    assert 20_000 < len(F) < 60_000
    # the ellipsoid's radii where no vessel reaches (-x, -y, -z); the arch runs down at x = 1.6 * 30 mm
    assert V.min(axis=0) == pytest.approx([-30, -26, -24], abs=0.5)
    assert V[:, 0].max() == pytest.approx(1.6 * 30 + 0.25 * 24, abs=2.5)


@pytest.mark.slow  # two candidates and the baseline at 150 faces: 20-60 s
def test_chamber_papermesh_is_valid_and_within_budget(chamber):
    V, F, mpu, a, _, _ = chamber
    r = mesh_report(a.vertices, a.faces)
    assert len(a.faces) <= BUDGET
    assert is_closed_genus0(r) and r.genus == 0 and r.volume > 0
    assert papermesh_problems(r, mpu) == ()


@pytest.mark.slow  # two candidates and the baseline at 150 faces: 20-60 s
def test_chamber_papermesh_is_within_10_percent_of_plain_qem(chamber):
    _, _, _, a, ours, plain = chamber
    assert ours[0] <= SLACK * plain[0], (ours, plain, a.stats.notes)
    assert ours[1] <= SLACK * plain[1], (ours, plain, a.stats.notes)
    # the failure it fixes: the shrink-wrap candidate alone stays far from the arch
    assert a.stats.candidate == "direct"
    assert ours[1] < 0.04


@pytest.mark.slow  # two candidates and the baseline at 150 faces: 20-60 s
def test_convex_shape_still_works(ellipsoid):
    V, F, mpu, a, ours, plain = ellipsoid
    r = mesh_report(a.vertices, a.faces)
    assert len(a.faces) <= BUDGET and is_closed_genus0(r) and papermesh_problems(r, mpu) == ()
    assert ours[0] < TOL.mean_error_frac and ours[1] < TOL.hausdorff_frac
    assert ours[0] <= SLACK * plain[0] and ours[1] <= SLACK * plain[1], (ours, plain)


def test_direct_candidate_only_for_one_closed_genus0_surface():
    V, F = icosphere(2)
    assert _is_sphere(F, len(V))
    assert not _is_sphere(np.vstack([F, F + len(V)]), 2 * len(V))  # two components
    assert not _is_sphere(F[1:], len(V))  # a hole
    torus = trimesh.creation.torus(major_radius=2.0, minor_radius=0.5)
    assert not _is_sphere(np.asarray(torus.faces, np.int64), len(torus.vertices))  # genus 1


@pytest.mark.slow  # the dense chamber's two candidates and the baseline: 20-60 s
def test_dense_chamber_presimplified_is_within_10_percent_of_plain_qem_of_the_whole_input(monkeypatch):
    """Over PRESIMPLIFY_FACES the direct candidate decimates a simplification of the input; the papermesh is
    still within 10 % of plain QEM (+ repair) of the whole input, measured against the whole input (the 54 k-face
    chamber, with the 200 k limit moved to 40 k)."""
    V, F = procedural_surface("chamber", radii_mm=(30, 26, 24), subdivisions=5)
    monkeypatch.setattr(approximate_module, "PRESIMPLIFY_FACES", 40_000)
    assert len(F) > 40_000
    _, a, ours, plain = run_case(V, F)
    assert any("manifold3d simplified" in n for n in a.stats.notes), a.stats.notes
    assert a.stats.candidate == "direct"
    assert ours[0] <= SLACK * plain[0], (ours, plain, a.stats.notes)
    assert ours[1] <= SLACK * plain[1], (ours, plain, a.stats.notes)
