"""Volumes to closed genus-0 surfaces: synthetic NIfTI files with known geometry, one real Colin27 brain."""

from __future__ import annotations

import gzip
from pathlib import Path

import nibabel as nib
import numpy as np
import pytest
import trimesh

from nestcraft.errors import CatalogError, InputError, MeshError
from nestcraft.geometry.topology import topology
from nestcraft.tasks.input.volume import (
    VolumeSelection,
    label_surfaces,
    read_volume,
    resample_like,
    volume_surface,
)

COLIN_BRAIN = Path("/usr/share/mricron/templates/ch2bet.nii.gz")  # Debian package mricron-data
AAL = Path("/usr/share/mricron/templates/aal.nii.gz")


def write(path: Path, data: np.ndarray, affine: np.ndarray | None = None) -> Path:
    nib.Nifti1Image(np.asarray(data), np.eye(4) if affine is None else affine).to_filename(path)
    return path


def world_grid(shape: tuple[int, int, int], affine: np.ndarray) -> np.ndarray:
    """World coordinates (I, J, K, 3) of the voxel centres."""
    ijk = np.stack(np.meshgrid(*(np.arange(n) for n in shape), indexing="ij"), axis=-1).astype(float)
    return ijk @ affine[:3, :3].T + affine[:3, 3]


def ball(points: np.ndarray, centre, radius: float) -> np.ndarray:
    return np.linalg.norm(points - np.asarray(centre, float), axis=-1) <= radius


def check_closed_genus0(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    """Independent check with trimesh: watertight, consistent winding, outward, Euler characteristic 2."""
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.euler_number == 2 and len(mesh.split(only_watertight=False)) == 1
    assert mesh.volume > 0
    return mesh


AFFINE = np.array([[1.0, 0, 0, -20.0], [0, 1.0, 0, 5.0], [0, 0, 1.0, 30.0], [0, 0, 0, 1]])


@pytest.fixture
def sphere_file(tmp_path):
    points = world_grid((36, 36, 36), AFFINE)
    labels = np.where(ball(points, (-2.0, 23.0, 48.0), 10.0), 3, 0).astype(np.uint8)
    return write(tmp_path / "sphere.nii.gz", labels, AFFINE)


def test_sphere_label_recovers_radius_centre_and_volume(sphere_file):
    volume = read_volume(sphere_file)
    assert volume.data.shape == (36, 36, 36) and volume.voxel_mm == (1.0, 1.0, 1.0)
    vertices, faces, report = volume_surface(volume, VolumeSelection(labels=(3,)))
    mesh = check_closed_genus0(vertices, faces)
    centre = np.array([-2.0, 23.0, 48.0])
    radii = np.linalg.norm(vertices - centre, axis=1)
    assert np.all(np.abs(radii - 10.0) < 1.0)
    assert np.linalg.norm(vertices.mean(axis=0) - centre) < 0.2
    assert abs(mesh.volume - 4 / 3 * np.pi * 1000) / (4 / 3 * np.pi * 1000) < 0.05
    assert report.genus == 0 and report.closing_mm == 0 and report.closing_tries == 1
    assert report.faces == len(faces) and report.voxels_selected == int((volume.data == 3).sum())
    assert abs(report.volume_ml - mesh.volume / 1000) < 1e-9


def test_same_input_gives_identical_output(sphere_file):
    volume = read_volume(sphere_file)
    selection = VolumeSelection(labels=(3,), closing_mm=2.0, grow_mm=-0.5)
    v1, f1, r1 = volume_surface(volume, selection)
    v2, f2, r2 = volume_surface(read_volume(sphere_file), selection)
    assert np.array_equal(v1, v2) and np.array_equal(f1, f2) and r1 == r2


def test_anisotropic_rotated_flipped_affine_gives_outward_mm_surface(tmp_path):
    angle = np.radians(30)
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    affine = np.eye(4)
    affine[:3, :3] = rotation @ np.diag([-1.5, 1.0, 2.5])  # x flipped: det < 0
    affine[:3, 3] = (40.0, -30.0, -20.0)
    assert np.linalg.det(affine[:3, :3]) < 0
    centre = affine[:3, :3] @ np.array([14.0, 20.0, 9.0]) + affine[:3, 3]
    shape = (28, 40, 18)
    data = ball(world_grid(shape, affine), centre, 12.0).astype(np.uint8)
    volume = read_volume(write(tmp_path / "aniso.nii", data, affine))
    np.testing.assert_allclose(volume.voxel_mm, (1.5, 1.0, 2.5))
    vertices, faces, report = volume_surface(volume, VolumeSelection(labels=(1,)))
    check_closed_genus0(vertices, faces)
    radii = np.linalg.norm(vertices - centre, axis=1)
    assert np.all(np.abs(radii - 12.0) < 1.5)
    assert np.linalg.norm(vertices.mean(axis=0) - centre) < 0.5
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    normals = np.cross(b - a, c - a)
    assert np.all(np.einsum("ij,ij->i", normals, (a + b + c) / 3 - centre) > 0)  # every face points outward
    # A 1-voxel blur (2.5 mm along k) shrinks a 12 mm sphere by a few per cent of its volume.
    assert -0.10 < (report.volume_ml * 1000 - 4 / 3 * np.pi * 12**3) / (4 / 3 * np.pi * 12**3) < 0.0


@pytest.fixture
def torus_file(tmp_path):
    points = world_grid((40, 40, 24), np.eye(4)) - (19.5, 19.5, 11.5)
    ring = np.hypot(np.hypot(points[..., 0], points[..., 1]) - 8.0, points[..., 2])
    return write(tmp_path / "torus.nii.gz", (ring <= 3.5).astype(np.uint8) * 5)


def test_torus_is_closed_to_genus0_automatically(torus_file):
    volume = read_volume(torus_file)
    vertices, faces, report = volume_surface(volume, VolumeSelection(labels=(5,), max_closing_mm=12.0))
    check_closed_genus0(vertices, faces)
    assert report.genus == 0 and report.closing_mm > 0 and report.closing_tries > 1
    assert report.closing_mm == report.closing_tries - 1  # 0, 1, 2 ... mm until the hole closed
    # The hole is plugged: the surface now crosses the axis of the ring.
    assert trimesh.Trimesh(vertices, faces).contains([[19.5, 19.5, 11.5]])[0]


def test_torus_beyond_the_closing_limit_raises_with_genus(torus_file):
    with pytest.raises(MeshError, match="genus 1") as caught:
        volume_surface(read_volume(torus_file), VolumeSelection(labels=(5,), max_closing_mm=2.0))
    assert "torus.nii.gz" in str(caught.value) and "labels=5" in str(caught.value)


@pytest.fixture
def two_label_file(tmp_path):
    points = world_grid((40, 30, 30), np.eye(4))
    data = np.zeros((40, 30, 30), np.uint8)
    data[ball(points, (10, 15, 15), 7.0)] = 1
    data[ball(points, (29, 15, 15), 5.0)] = 2
    return write(tmp_path / "two.nii.gz", data)


def test_label_surfaces_two_labels(two_label_file):
    volume = read_volume(two_label_file)
    out = label_surfaces(volume, {"big": VolumeSelection(labels=(1,)), "small": VolumeSelection(labels=(2,))})
    assert list(out) == ["big", "small"]
    for name, centre, radius in (("big", (10, 15, 15), 7.0), ("small", (29, 15, 15), 5.0)):
        vertices, faces, report = out[name]
        check_closed_genus0(vertices, faces)
        assert np.linalg.norm(vertices.mean(axis=0) - centre) < 0.2
        assert np.all(np.abs(np.linalg.norm(vertices - centre, axis=1) - radius) < 1.0)
    both = VolumeSelection(labels=(1, 2))
    largest = volume_surface(volume, both)[2]
    assert largest.volume_ml == pytest.approx(out["big"][2].volume_ml)
    nearest = volume_surface(volume, VolumeSelection(labels=(1, 2), component_at_mm=(35.0, 15.0, 15.0)))[2]
    assert nearest.volume_ml == pytest.approx(out["small"][2].volume_ml)
    vertices, faces, _ = volume_surface(volume, VolumeSelection(labels=(1, 2), largest_component=False))
    assert topology(faces, len(vertices)).components == 2 and topology(faces, len(vertices)).genus == 0


def test_grow_offsets_the_surface_along_the_normal(sphere_file):
    volume = read_volume(sphere_file)
    centre = np.array([-2.0, 23.0, 48.0])
    mean_radius = {}
    for grow in (-1.5, -0.5, 0.0, 0.5, 1.5):
        vertices, faces, _ = volume_surface(volume, VolumeSelection(labels=(3,), grow_mm=grow))
        check_closed_genus0(vertices, faces)
        mean_radius[grow] = float(np.linalg.norm(vertices - centre, axis=1).mean())
    for grow in (-1.5, -0.5, 0.5, 1.5):
        assert mean_radius[grow] - mean_radius[0.0] == pytest.approx(grow, abs=0.25)


@pytest.mark.parametrize("grow", [0.0, 0.5, 1.0, -0.5])
def test_unsmoothed_fields_with_samples_on_the_level_stay_manifold(grow):
    # Without blur, the signed distance equals the level on whole voxel layers; on the AAL left caudate
    # (label 71) this pinched the welded marching-cubes surface before such samples were lifted.
    selection = VolumeSelection(labels=(71,), grow_mm=grow, smooth_sigma_vox=0.0)
    vertices, faces, _ = volume_surface(read_volume(AAL), selection)
    check_closed_genus0(vertices, faces)


def test_slice_fill_closes_a_cup_open_at_the_scan_edge(tmp_path):
    # A thick-walled cylinder standing on the bottom of the scan (like a head cut at the neck).
    points = world_grid((30, 30, 30), np.eye(4))
    radial = np.hypot(points[..., 0] - 14.5, points[..., 1] - 14.5)
    data = ((radial <= 10) & ((radial >= 7) | (points[..., 2] >= 24)) & (points[..., 2] <= 26)).astype(np.uint8)
    volume = read_volume(write(tmp_path / "cup.nii.gz", data))
    solid_ml = np.pi * 10**2 * 27 / 1000
    volume_3d = volume_surface(volume, VolumeSelection(above=0, fill="3d"))[2].volume_ml
    vertices, faces, report = volume_surface(volume, VolumeSelection(above=0, fill="slices"))
    check_closed_genus0(vertices, faces)
    assert volume_3d < 0.6 * solid_ml  # the open cup cannot be filled in 3-D
    assert report.volume_ml == pytest.approx(solid_ml, rel=0.08)


def test_opening_removes_a_thin_spike(sphere_file, tmp_path):
    data = np.asarray(read_volume(sphere_file).data).copy()
    data[26:34, 17:20, 17:20] = 3  # a 3-voxel-thick spike leaving the sphere by 6 mm
    volume = read_volume(write(tmp_path / "spike.nii.gz", data, AFFINE))
    far = {}
    for opening in (0.0, 2.0):
        vertices, _, _ = volume_surface(volume, VolumeSelection(labels=(3,), opening_mm=opening))
        far[opening] = np.linalg.norm(vertices - (-2.0, 23.0, 48.0), axis=1).max()
    assert far[0.0] > 14.0 and far[2.0] < 11.0


def test_threshold_band_inside_another_selection(tmp_path):
    points = world_grid((40, 40, 40), np.eye(4))
    image = np.where(ball(points, (20, 20, 20), 15.0), 100, 0).astype(np.int16)
    image[ball(points, (20, 20, 20), 6.0)] = 10  # dark core inside the bright ball, dark outside too
    volume = read_volume(write(tmp_path / "core.nii.gz", image))
    body = VolumeSelection(above=50, fill="3d")
    core = VolumeSelection(below=50, inside=body, inside_margin_mm=2.0)
    vertices, faces, report = volume_surface(volume, core)
    check_closed_genus0(vertices, faces)
    assert np.all(np.abs(np.linalg.norm(vertices - 20.0, axis=1) - 6.0) < 1.0)
    with pytest.raises(InputError, match="no voxel"):
        volume_surface(volume, VolumeSelection(below=50, inside=body, inside_margin_mm=16.0))


def test_resample_like_puts_labels_on_the_reference_grid(tmp_path):
    coarse_affine = np.diag([2.0, 2.0, 2.0, 1.0])
    coarse = write(tmp_path / "coarse.nii.gz",
                   ball(world_grid((20, 20, 20), coarse_affine), (18, 18, 18), 10.0).astype(np.uint8) * 4,
                   coarse_affine)
    reference = read_volume(write(tmp_path / "ref.nii.gz", np.zeros((38, 38, 38), np.uint8)))
    fine = resample_like(read_volume(coarse), reference)
    assert fine.data.shape == (38, 38, 38) and np.array_equal(fine.affine, reference.affine)
    vertices, faces, _ = volume_surface(fine, VolumeSelection(labels=(4,)))
    check_closed_genus0(vertices, faces)
    # Nearest-neighbour resampling shifts by at most half a fine voxel per axis.
    assert np.all(np.abs(vertices.mean(axis=0) - 18.0) <= 0.55)
    assert np.all(np.abs(np.linalg.norm(vertices - vertices.mean(axis=0), axis=1) - 10.0) < 1.5)


def test_colin27_brain_is_closed_genus0_and_brain_sized():
    vertices, faces, report = volume_surface(read_volume(COLIN_BRAIN),
                                             VolumeSelection(above=0, fill="3d", closing_mm=3.0))
    check_closed_genus0(vertices, faces)
    assert report.genus == 0 and 1400 < report.volume_ml < 2000
    assert 150_000 < len(faces) < 400_000


def test_topology_helper_on_small_meshes():
    tetra = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    assert topology(tetra, 4) == topology(tetra, 4) and topology(tetra, 4).manifold
    assert topology(tetra, 4).genus == 0 and topology(tetra, 4).euler == 2
    assert not topology(tetra[:3], 4).closed
    flipped = tetra.copy()
    flipped[0] = flipped[0, [0, 2, 1]]
    assert topology(flipped, 4).closed and not topology(flipped, 4).oriented
    pinched = np.vstack([tetra, np.array([0, 4, 5, 6])[tetra]])
    top = topology(pinched, 7)
    assert top.closed and top.oriented and not top.manifold  # two tetrahedra sharing vertex 0
    torus = trimesh.creation.torus(major_radius=3.0, minor_radius=1.0)
    assert topology(np.asarray(torus.faces), len(torus.vertices)).genus == 1


@pytest.mark.parametrize("name, content, problem", [
    ("missing.nii.gz", None, "not found"),
    ("empty.nii.gz", b"", "0 bytes"),
    ("scan.nrrd", b"NRRD0004", "NIfTI"),
    ("junk.nii.gz", gzip.compress(b"not a nifti" * 50, mtime=0), "unreadable"),
])
def test_bad_files_raise_input_error_naming_the_file(tmp_path, name, content, problem):
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError, match=problem) as caught:
        read_volume(path)
    assert caught.value.source == str(path)


@pytest.mark.parametrize("name", ["cut.nii.gz", "cut.nii"])
def test_truncated_file_raises_input_error(tmp_path, name):
    full = write(tmp_path / f"full_{name}", np.arange(32**3, dtype=np.int16).reshape(32, 32, 32) % 97)
    cut = tmp_path / name
    cut.write_bytes(full.read_bytes()[: len(full.read_bytes()) // 2])
    with pytest.raises(InputError, match="truncated") as caught:
        read_volume(cut)
    assert caught.value.source == str(cut)


@pytest.mark.parametrize("shape", [(6, 6, 6, 2), (6, 6)])
def test_non_3d_volume_raises_input_error(tmp_path, shape):
    path = write(tmp_path / "bad.nii.gz", np.ones(shape, np.uint8))
    with pytest.raises(InputError, match="3-D") as caught:
        read_volume(path)
    assert caught.value.source == str(path)


def test_3d_volume_stored_as_4d_is_accepted(tmp_path):
    volume = read_volume(write(tmp_path / "single.nii.gz", np.ones((6, 7, 8, 1), np.uint8)))
    assert volume.data.shape == (6, 7, 8) and not volume.data.flags.writeable


def test_empty_label_raises_input_error_naming_the_file(sphere_file):
    with pytest.raises(InputError, match="labels=9") as caught:
        volume_surface(read_volume(sphere_file), VolumeSelection(labels=(9,)))
    assert caught.value.source == str(sphere_file)


@pytest.mark.parametrize("kwargs, field", [
    ({}, "VolumeSelection"),
    ({"labels": (1,), "above": 3.0}, "VolumeSelection"),
    ({"labels": ()}, "labels"),
    ({"labels": (1,), "fill": "holes"}, "fill"),
    ({"labels": (1,), "closing_mm": -1.0}, "closing_mm"),
    ({"labels": (1,), "closing_step_mm": 0.0}, "closing_step_mm"),
    ({"labels": (1,), "component_at_mm": (1.0, 2.0)}, "component_at_mm"),
])
def test_bad_selection_raises_catalog_error(kwargs, field):
    with pytest.raises(CatalogError) as caught:
        VolumeSelection(**kwargs)
    assert field in caught.value.source


# -- bounded resources: headers are checked before any voxel is read -------------------------------------------


def _claiming(path: Path, shape: tuple[int, int, int]) -> Path:
    """A small .nii.gz whose header declares `shape` uint8 voxels; only 4 kB of them follow."""
    header = nib.Nifti1Header()
    header.set_data_shape(shape)
    header.set_data_dtype(np.uint8)
    header["vox_offset"] = 352
    path.write_bytes(gzip.compress(header.binaryblock + b"\0" * 4 + bytes(4096)))
    return path


@pytest.mark.parametrize("n", [1000, 2000])
def test_a_header_claiming_absurd_dimensions_is_refused_before_allocation(tmp_path, n):
    import tracemalloc

    from nestcraft.errors import ResourceError

    path = _claiming(tmp_path / "big.nii.gz", (n, n, n))
    tracemalloc.start()
    try:
        with pytest.raises(ResourceError) as info:
            read_volume(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert f"{n} x {n} x {n} voxels" in str(info.value) and str(path) in str(info.value)
    assert "GB" in str(info.value) and "NESTCRAFT_MAX_MEMORY_MB" in str(info.value)
    assert peak < 20e6  # the 10^9-voxel array was never allocated


def test_the_memory_cap_follows_the_environment(tmp_path, monkeypatch):
    from nestcraft.errors import ResourceError

    path = write(tmp_path / "v.nii.gz", np.zeros((40, 40, 40), np.uint8))
    assert read_volume(path).data.shape == (40, 40, 40)
    monkeypatch.setenv("NESTCRAFT_MAX_MEMORY_MB", "1")  # 64,000 voxels x 49 bytes = 3.1 MB > 1 MB
    with pytest.raises(ResourceError, match=r"40 x 40 x 40 voxels .* more than the memory cap of 0.001 GB"):
        read_volume(path)
    monkeypatch.setenv("NESTCRAFT_MAX_MEMORY_MB", "lots")
    with pytest.raises(InputError, match="NESTCRAFT_MAX_MEMORY_MB"):
        read_volume(path)


def test_nan_voxels_in_a_float_volume_are_refused(tmp_path):
    data = np.zeros((10, 10, 10), np.float32)
    data[2, 3, 4] = np.nan
    path = write(tmp_path / "nan.nii.gz", data)
    with pytest.raises(InputError, match=r"1 voxels are NaN or infinite \(first at voxel \(2, 3, 4\)\)"):
        read_volume(path)
