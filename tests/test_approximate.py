"""Papermesh approximation: shrink-wrap + quadric decimation + quality enforcement.

Inputs are 20-50k faces so the file stays fast; the dense 1e5-1e6-face timings are in
bench/approximate_dense.py. Distances are re-measured here independently with trimesh.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import trimesh

from nestcraft.errors import BudgetError
from nestcraft.geometry.measure import signed_volume
from nestcraft.meshcheck import is_closed_genus0, mesh_report, papermesh_problems
from nestcraft.shapes import bean, bumpy_sphere
from nestcraft.tasks.papermesh import approximate as approximate_module
from nestcraft.tasks.papermesh.approximate import (
    ATTRACT_EVERY,
    DENSE_SAMPLES,
    _candidate,
    approximate,
    surface_distance,
)
from nestcraft.tasks.papermesh.shrinkwrap import icosphere, sample_surface, shrink_wrap
from nestcraft.tolerances import TOL

BRAIN = Path("/usr/share/mricron/templates/ch2bet.nii.gz")


def two_spheres(level=5):
    """Two disjoint spheres grouped into one papermesh (inward-oriented input, to test orientation)."""
    V, F = icosphere(level)
    return np.vstack([V * 30, V * 20 + [60, 0, 0]]), np.vstack([F, F + len(V)])[:, ::-1]


def brain():
    nibabel = pytest.importorskip("nibabel")
    from scipy.ndimage import gaussian_filter
    from skimage.measure import marching_cubes

    img = nibabel.load(BRAIN)
    mask = gaussian_filter((np.asarray(img.dataobj) > 0).astype(float), 1)
    V, F, _, _ = marching_cubes(np.pad(mask, 2), 0.5, step_size=3)
    return (V - 2) @ img.affine[:3, :3].T + img.affine[:3, 3], F.astype(np.int64)


def independent_distances(V, F, P, PF, n=6000, seed=3):
    """Symmetric mean and Hausdorff distance with trimesh's exact closest points (not our sampler)."""
    a, b = trimesh.Trimesh(V, F, process=False), trimesh.Trimesh(P, PF, process=False)
    pa, _ = trimesh.sample.sample_surface(a, n, seed=seed)
    pb, _ = trimesh.sample.sample_surface(b, n, seed=seed + 1)
    _, dab, _ = trimesh.proximity.closest_point(b, pa)
    _, dba, _ = trimesh.proximity.closest_point(a, pb)
    return (dab.mean() + dba.mean()) / 2, max(dab.max(), dba.max())


# The real brain comes from Debian's mricron-data, which infra/setup.sh installs: a missing file fails the test.
SHAPES = {"bumpy": bumpy_sphere, "bean": bean, "two_spheres": two_spheres, "brain": brain}


@pytest.fixture(scope="module", params=sorted(SHAPES))
def case(request):
    V, F = SHAPES[request.param]()
    mpu = 200.0 / np.ptp(V, axis=0).max()
    return request.param, V, F, mpu, approximate(V, F, 150, mpu)


def test_papermesh_is_valid_and_within_budget(case):
    name, V, F, mpu, a = case
    assert len(a.faces) == a.stats.faces <= 150
    r = mesh_report(a.vertices, a.faces)
    assert is_closed_genus0(r), name
    assert r.volume > 0  # outward
    assert r.self_intersections == 0 and r.degenerate_faces == 0
    assert r.min_angle_deg >= TOL.min_angle_deg
    assert r.min_edge * mpu >= TOL.min_edge_mm
    assert papermesh_problems(r, mpu) == ()
    assert a.stats.genus == 0 and a.stats.self_intersections == 0
    assert a.stats.min_angle_deg == pytest.approx(r.min_angle_deg)


def test_papermesh_has_the_budget_face_count(case):
    name, V, F, mpu, a = case
    assert len(a.faces) == 150, (name, a.stats.notes)


def test_papermesh_is_close_to_the_structure(case):
    name, V, F, mpu, a = case
    diag = np.linalg.norm(np.ptp(V[F].reshape(-1, 3), axis=0))
    mean, haus = independent_distances(V, F, a.vertices, a.faces)
    assert mean <= TOL.mean_error_frac * diag, (name, mean / diag)
    assert haus <= TOL.hausdorff_frac * diag, (name, haus / diag)
    # the reported figures agree with the independent ones (sampling noise only)
    assert a.stats.bbox_diag == pytest.approx(diag)
    assert a.stats.mean_error == pytest.approx(mean, rel=0.25)
    assert a.stats.hausdorff == pytest.approx(haus, rel=0.25)


def test_two_spheres_are_wrapped_as_one_surface_with_a_neck():
    V, F = two_spheres(4)
    a = approximate(V, F, 60, 200.0 / np.ptp(V, axis=0).max())
    assert is_closed_genus0(mesh_report(a.vertices, a.faces))
    lo, hi = a.vertices.min(axis=0), a.vertices.max(axis=0)
    assert lo[0] == pytest.approx(-30, abs=3) and hi[0] == pytest.approx(80, abs=3)
    # in the gap (x = 30..40) the surface is a thin neck, not the convex hull (radius ~24 there)
    pts, _ = trimesh.sample.sample_surface(trimesh.Trimesh(a.vertices, a.faces), 20000, seed=0)
    gap = pts[(pts[:, 0] > 32) & (pts[:, 0] < 38)]
    assert len(gap) and np.linalg.norm(gap[:, 1:], axis=1).max() < 12


@pytest.mark.slow
def test_odd_and_small_budgets():
    V, F = bumpy_sphere(4)
    mpu = 200.0 / np.ptp(V, axis=0).max()
    assert len(approximate(V, F, 151, mpu).faces) == 150
    for budget in (4, 20):
        a = approximate(V, F, budget, mpu)
        assert len(a.faces) == budget
        assert papermesh_problems(mesh_report(a.vertices, a.faces), mpu) == ()


def test_small_print_scale_gives_fewer_faces_with_long_enough_edges():
    V, F = bumpy_sphere(4)
    mpu = 20.0 / np.ptp(V, axis=0).max()  # a 20 mm ball cannot carry 150 faces with 5 mm edges
    a = approximate(V, F, 150, mpu)
    r = mesh_report(a.vertices, a.faces)
    assert 4 <= len(a.faces) < 150
    assert papermesh_problems(r, mpu) == ()
    assert r.min_edge * mpu >= TOL.min_edge_mm
    assert any("fewer" in n or "decimating" in n for n in a.stats.notes)


@pytest.mark.slow  # fast: test_both_candidates_honour_the_groups_own_minimum_edge_at_print_scale
def test_shorter_minimum_edge_keeps_a_thin_structure_finer():
    V, F = icosphere(5)
    V = V * [12.0, 3.0, 2.5]  # a hippocampus-like spindle, 24 x 6 x 5 mm at print scale
    coarse = approximate(V, F, 60, 1.0)
    fine = approximate(V, F, 60, 1.0, tol=dataclasses.replace(TOL, min_edge_mm=3.0))
    for a, edge in ((coarse, TOL.min_edge_mm), (fine, 3.0)):
        r = mesh_report(a.vertices, a.faces)
        assert papermesh_problems(r, 1.0, dataclasses.replace(TOL, min_edge_mm=edge)) == ()
        assert r.min_edge >= edge
    assert len(fine.faces) > len(coarse.faces)
    assert fine.stats.mean_error < coarse.stats.mean_error  # closer to the structure


@pytest.mark.parametrize("source", ["shrink-wrap", "direct"])
def test_both_candidates_honour_the_groups_own_minimum_edge_at_print_scale(source):
    """Each decimation source (the wrap, the structure itself) gets the group's limit in model units: a
    spindle of 24 x 6 x 5 mm at 0.5 mm/unit, capped below its budget by 5 mm edges, gets more faces under its
    own 3 mm and keeps every edge >= 3 mm at print scale (a lower limit allows shorter edges, demands none)."""
    V, F = icosphere(4)
    V, mpu = V * [24.0, 6.0, 5.0], 0.5
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    sample = sample_surface(V, F, DENSE_SAMPLES, 0)
    S, SF = shrink_wrap(sample, sample.points[::ATTRACT_EVERY]) if source == "shrink-wrap" else (V, F)
    faces = []
    for edge in (TOL.min_edge_mm, 3.0):
        tol = dataclasses.replace(TOL, min_edge_mm=edge)
        _, PF, report, problems, _, target = _candidate(S, SF, sample, 60, edge / mpu, diag, tol, 0, mpu)
        assert problems == () and report.min_edge * mpu >= edge and len(PF) <= target
        faces.append(len(PF))
    assert faces[0] < faces[1]


def test_budget_errors():
    V, F = bumpy_sphere(3)
    with pytest.raises(BudgetError, match="below 4"):
        approximate(V, F, 3, 1.0)
    with pytest.raises(BudgetError, match="minimum edge"):
        approximate(V, F, 150, 3.0 / np.ptp(V, axis=0).max())  # the whole ball spans ~3-4 mm


@pytest.mark.slow  # fast: test_build_flow's deleted papermesh is rebuilt with the same content
def test_deterministic_for_a_seed():
    V, F = bean(4)
    mpu = 200.0 / np.ptp(V, axis=0).max()
    a, b = approximate(V, F, 80, mpu, seed=0), approximate(V, F, 80, mpu, seed=0)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    assert a.stats.mean_error == b.stats.mean_error


def test_surface_distance_of_concentric_spheres():
    V, F = icosphere(5)
    mean, haus = surface_distance(V, F, 1.1 * V, F, n_samples=20000)
    assert mean == pytest.approx(0.1, rel=0.02) and haus == pytest.approx(0.1, rel=0.05)
    same = surface_distance(V, F, V, F, n_samples=5000)
    assert same[0] < 1e-12 and same[1] < 1e-12


@pytest.mark.parametrize("over", [True, pytest.param(False, marks=pytest.mark.slow)])  # fast: over, and the
# case fixture's papermeshes (the direct candidate under the default limit) valid and within the tolerances
def test_an_input_over_the_direct_limit_gets_the_wrap_only_and_stays_within_tolerance(monkeypatch, over):
    """Inputs over DIRECT_MAX_FACES (1 M; a 3 M-face one in bench/approximate_memory.py) skip the direct
    candidate, whose decimation of the whole input dominates time and memory there; the shrink-wrap's papermesh
    is still valid and within the error tolerances. Checked at 5 k faces with the limit moved to either side."""
    V, F = bumpy_sphere(4)
    mpu = 200.0 / np.ptp(V, axis=0).max()
    monkeypatch.setattr(approximate_module, "DIRECT_MAX_FACES", len(F) - 1 if over else len(F))
    a = approximate(V, F, 150, mpu)
    tried_direct = any(n.startswith("direct:") for n in a.stats.notes)
    skipped = [n for n in a.stats.notes if n.startswith("direct decimation skipped") and str(len(F)) in n]
    assert tried_direct is not over and bool(skipped) is over, a.stats.notes
    if over:
        assert a.stats.candidate == "shrink-wrap"
    r = mesh_report(a.vertices, a.faces)
    assert len(a.faces) == 150 and is_closed_genus0(r) and papermesh_problems(r, mpu) == ()
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    mean, haus = independent_distances(V, F, a.vertices, a.faces)
    assert mean <= TOL.mean_error_frac * diag and haus <= TOL.hausdorff_frac * diag, (mean / diag, haus / diag)


def test_a_dense_direct_source_is_presimplified_within_its_tolerance_and_stays_genus0(monkeypatch):
    """Over PRESIMPLIFY_FACES the direct candidate decimates manifold3d's simplification of the structure (the
    quadric decimation of Colin27's 372 k-face head took 6.4 CPU s): one closed genus-0 surface, far fewer
    faces, its surface within a few tolerances of the input's (each collapse moves it by at most one). At
    82 k faces, with the limit moved under them."""
    V, F = bumpy_sphere(6)
    monkeypatch.setattr(approximate_module, "PRESIMPLIFY_FACES", len(F) - 1)
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    notes: list[str] = []
    S, SF = approximate_module._presimplified(V, F, diag, notes)
    assert len(SF) < len(F) / 4 and approximate_module._is_sphere(SF, len(S))
    assert signed_volume(S, SF) > 0  # still outward
    mean, haus = independent_distances(V, F, S, SF)
    tol = approximate_module.PRESIMPLIFY_TOLERANCE * diag
    assert mean < tol and haus < 3 * tol, (mean / tol, haus / tol)
    assert notes and str(len(SF)) in notes[0] and str(len(F)) in notes[0]


def test_a_source_at_the_presimplify_limit_is_decimated_as_it_is(monkeypatch):
    V, F = bumpy_sphere(4)
    monkeypatch.setattr(approximate_module, "PRESIMPLIFY_FACES", len(F))
    notes: list[str] = []
    S, SF = approximate_module._presimplified(V, F, float(np.linalg.norm(np.ptp(V, axis=0))), notes)
    assert S is V and SF is F and notes == []
