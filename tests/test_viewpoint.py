"""Viewpoint entropy: normalised by the total image area, background included; a cube seen corner-on
ranks above one seen face-on."""

from __future__ import annotations

import numpy as np
import trimesh

from nestcraft.tasks.viewpoint.entropy import face_areas_per_view, fibonacci_sphere, rank_views, viewpoint_entropy


def test_entropy_formula():
    assert viewpoint_entropy([[1, 1]])[0] == 1.0  # half background, half one face: one bit
    assert viewpoint_entropy([[4, 0, 0]])[0] == 0.0
    np.testing.assert_allclose(viewpoint_entropy([[1, 1, 1, 1]]), [2.0])


def test_fibonacci_directions_are_unit_and_spread():
    d = fibonacci_sphere(200)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    assert abs(d.mean(axis=0)).max() < 0.01
    nearest = np.sort(d @ d.T, axis=1)[:, -2]  # cosine to the nearest other direction
    assert np.degrees(np.arccos(nearest.max())) > 8.0


def test_cube_corner_on_beats_face_on():
    cube = trimesh.creation.box(extents=(2, 2, 2))
    v, f = np.asarray(cube.vertices), np.asarray(cube.faces)
    face_on = np.array([[0.0, 0.0, 1.0]])
    corner_on = np.array([[1.0, 1.0, 1.0]]) / np.sqrt(3)
    areas = face_areas_per_view(v, f, np.vstack([face_on, corner_on]))
    assert (areas[0, 1:] > 0).sum() == 2 and (areas[1, 1:] > 0).sum() == 6  # 1 square vs 3 squares
    h_face, h_corner = viewpoint_entropy(areas)
    assert h_corner > h_face
    ranking = rank_views(v, f, n_views=200, size=128)
    best = np.abs(ranking.directions[0])
    assert np.allclose(best / best.max(), 1.0, atol=0.35)  # the best view looks at a corner
    assert np.all(np.diff(ranking.entropy) <= 1e-12)


def test_visible_area_matches_geometry():
    cube = trimesh.creation.box(extents=(2, 2, 2))
    areas = face_areas_per_view(np.asarray(cube.vertices), np.asarray(cube.faces), np.array([[0, 0, 1.0]]), 256)
    # Two triangles of the top square split its area evenly.
    top = areas[0, 1:][areas[0, 1:] > 0]
    assert abs(top[0] - top[1]) / top.sum() < 0.02
