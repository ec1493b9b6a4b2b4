"""A surface meshed from a volume skips prepare_surface's weld and winding repair (`meshed=True`): the result,
report and repairs are the same as with them, on grids that exercise the weld and the orientation (anisotropic,
rotated, mirrored), several components, closing tries and a mesh remeshed through a volume."""

from __future__ import annotations

import dataclasses

import nibabel as nib
import numpy as np
import pytest
import trimesh

from nestcraft.tasks.input.load import meshed_from_volume, prepare_surface, read_structure


def _grid(shape, affine):
    ijk = np.stack(np.meshgrid(*(np.arange(n) for n in shape), indexing="ij"), axis=-1).astype(float)
    return ijk @ affine[:3, :3].T + affine[:3, 3]


def _mirrored_affine():
    angle = np.radians(30)
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    affine = np.eye(4)
    affine[:3, :3] = rotation @ np.diag([-1.5, 1.0, 2.5])  # det < 0: marching cubes' winding is mirrored
    affine[:3, 3] = (40.0, -30.0, -20.0)
    return affine


def _volumes(tmp_path):
    """(path, source) of each case."""
    cases = []
    affine = _mirrored_affine()
    points = _grid((28, 40, 18), affine)
    centre = affine[:3, :3] @ np.array([14.0, 20.0, 9.0]) + affine[:3, 3]
    data = (np.linalg.norm(points - centre, axis=-1) <= 12.0).astype(np.uint8)
    nib.Nifti1Image(data, affine).to_filename(tmp_path / "aniso.nii.gz")
    cases.append((tmp_path / "aniso.nii.gz", {"volume": "aniso.nii.gz", "labels": [1]}))
    points = _grid((40, 40, 24), np.eye(4)) - (19.5, 19.5, 11.5)
    ring = np.hypot(np.hypot(points[..., 0], points[..., 1]) - 8.0, points[..., 2])
    nib.Nifti1Image((ring <= 3.5).astype(np.uint8) * 5, np.eye(4)).to_filename(tmp_path / "torus.nii.gz")
    cases.append((tmp_path / "torus.nii.gz", {"volume": "torus.nii.gz", "labels": [5], "grow_mm": -0.5}))
    points = _grid((40, 30, 30), np.eye(4))
    two = np.zeros((40, 30, 30), np.uint8)
    two[np.linalg.norm(points - (10, 15, 15), axis=-1) <= 7.0] = 1
    two[np.linalg.norm(points - (29, 15, 15), axis=-1) <= 5.0] = 2
    nib.Nifti1Image(two, np.eye(4)).to_filename(tmp_path / "two.nii.gz")
    cases.append((tmp_path / "two.nii.gz", {"volume": "two.nii.gz", "labels": [1, 2], "largest_component": False}))
    cases.append((tmp_path / "two.nii.gz", {"volume": "two.nii.gz", "above": 0, "closing_mm": 2.0}))
    ball = trimesh.creation.icosphere(subdivisions=4, radius=20.0)
    ball.export(tmp_path / "ball.off")
    cases.append((tmp_path / "ball.off", {"mesh": "ball.off", "grow_mm": -5.0}))
    return cases


def test_meshed_volume_surfaces_are_prepared_the_same_without_weld_and_winding_repair(tmp_path):
    for path, source in _volumes(tmp_path):
        assert meshed_from_volume(source)
        V, F, _ = read_structure(path, source)
        full = prepare_surface(V, F, str(path))
        fast = prepare_surface(V, F, str(path), meshed=True)
        assert np.array_equal(full.vertices, fast.vertices) and np.array_equal(full.faces, fast.faces), source
        assert dataclasses.asdict(full.report) == dataclasses.asdict(fast.report), source
        assert full.repairs == fast.repairs, source
        assert full.report.genus == 0 and full.report.volume > 0


@pytest.mark.parametrize("source, meshed", [
    ({"volume": "a.nii.gz", "labels": [1]}, True),
    ({"volume": "a.nii.gz", "labels": [1], "flat_base_mm": 5.0}, False),  # cut by manifold3d afterwards
    ({"mesh": "a.stl", "scale": 1.0}, False),  # read as it is: welded and oriented by prepare_surface
    ({"mesh": "a.stl", "closing_mm": 2.0}, True),
    ({"mesh": "a.stl", "closing_mm": 0.0, "grow_mm": None}, False),
    ({"procedural": "tube", "radius": 3.0}, False),
])
def test_which_sources_come_meshed_from_a_volume(source, meshed):
    assert meshed_from_volume(source) is meshed


def test_a_surface_wrongly_said_meshed_is_prepared_in_full():
    """`meshed=True` skips the weld and the winding repair only when the surface is what it promises: an
    inward-wound ball and one with duplicated (unwelded) vertices come out as the full preparation makes them."""
    ball = trimesh.creation.icosphere(subdivisions=3, radius=20.0)
    V, F = np.asarray(ball.vertices, float), np.asarray(ball.faces, np.int64)
    inward = (V, F[:, ::-1])
    soup = (V[F].reshape(-1, 3), np.arange(3 * len(F)).reshape(-1, 3))  # every face with its own corners
    for case in (inward, soup):
        full = prepare_surface(*case, "ball.off")
        fast = prepare_surface(*case, "ball.off", meshed=True)
        assert np.array_equal(full.vertices, fast.vertices) and np.array_equal(full.faces, fast.faces)
        assert full.repairs == fast.repairs and dataclasses.asdict(full.report) == dataclasses.asdict(fast.report)
        assert fast.report.volume > 0 and fast.report.genus == 0
