"""GIFTI and MNE BEM (FIF) surfaces: the shipped fsaverage files from the mne and nilearn wheels, small files
written here, and bad files refused with an InputError that names the file.

mne, nibabel and nilearn are installed by infra/setup.sh, so a missing package fails these tests (no skips).
"""

from __future__ import annotations

import gzip
import re
from pathlib import Path

import mne
import nibabel as nib
import numpy as np
import pytest

from nestcraft.catalog import load_entry
from nestcraft.errors import InputError
from nestcraft.sources import resolve_source, resolve_sources
from nestcraft.tasks.input.load import prepare_surface, read_mesh

from .conftest import icosphere

CATALOG = Path(__file__).resolve().parents[1] / "catalog"
HEAD = "pypi:mne/mne/data/fsaverage/fsaverage-head.fif"
INNER_SKULL = "pypi:mne/mne/data/fsaverage/fsaverage-inner_skull-bem.fif"
PIAL_LEFT = "pypi:nilearn/nilearn/datasets/data/fsaverage5/pial_left.gii.gz"
PIAL_RIGHT = "pypi:nilearn/nilearn/datasets/data/fsaverage5/pial_right.gii.gz"
SULC_LEFT = "pypi:nilearn/nilearn/datasets/data/fsaverage5/sulc_left.gii.gz"
MNI_T1 = "pypi:nilearn/nilearn/datasets/data/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz"
TRANS = "pypi:mne/mne/data/fsaverage/fsaverage-trans.fif"


def _package_file(uri: str) -> Path:
    return resolve_source(uri, CATALOG, "test")


# -- the shipped files -----------------------------------------------------------------------------------------

# uri, vertices, faces, (min, max) extent of the largest dimension in mm
SHIPPED = [
    (HEAD, 2033, 4062, (230.0, 300.0)),  # scalp with face and neck: ~263 mm tall
    (INNER_SKULL, 10242, 20480, (160.0, 210.0)),  # ~188 mm front to back
    (PIAL_LEFT, 10242, 20480, (150.0, 200.0)),  # ~174 mm
    (PIAL_RIGHT, 10242, 20480, (150.0, 200.0)),
]


@pytest.mark.parametrize(("uri", "n_vertices", "n_faces", "extent_mm"), SHIPPED, ids=lambda x: str(x)[-28:])
def test_shipped_surfaces_are_closed_and_in_mm(uri, n_vertices, n_faces, extent_mm):
    path = _package_file(uri)
    vertices, faces = read_mesh(path)
    assert vertices.shape == (n_vertices, 3) and faces.shape == (n_faces, 3)
    assert vertices.dtype == np.float64 and faces.dtype == np.int64
    assert extent_mm[0] < np.ptp(vertices, axis=0).max() < extent_mm[1]  # millimetres, not metres
    surface = prepare_surface(vertices, faces, str(path))
    report = surface.report
    assert report.boundary_edges == 0 and report.non_manifold_edges == 0
    assert report.components == 1 and report.genus == 0
    assert report.volume > 0


def test_shipped_surfaces_share_one_space():
    """Head, inner skull and both hemispheres nest without registration; the hemispheres sit either side of x=0."""
    head, skull, left, right = (read_mesh(_package_file(u))[0] for u in (HEAD, INNER_SKULL, PIAL_LEFT, PIAL_RIGHT))
    for inner, outer in ((skull, head), (left, skull), (right, skull)):
        assert (inner.min(axis=0) > outer.min(axis=0)).all() and (inner.max(axis=0) < outer.max(axis=0)).all()
    assert left[:, 0].max() < 2.0 < right[:, 0].max() and right[:, 0].min() > -2.0 > left[:, 0].min()


def test_catalog_entries_resolve_their_package_files():
    for path in (CATALOG / "fsaverage.yaml", CATALOG / "mni152.yaml"):
        paths = resolve_sources(load_entry(path), path.parent)
        assert all(Path(p).is_file() for p in paths.values()), paths
    assert _package_file(MNI_T1).stat().st_size > 1_000_000


def test_non_surface_package_files_are_refused():
    sulc = _package_file(SULC_LEFT)  # per-vertex sulcal depth: a GIFTI with no mesh in it
    with pytest.raises(InputError, match=r"sulc_left\.gii\.gz: not a GIFTI surface.*NIFTI_INTENT_SHAPE"):
        read_mesh(sulc)
    trans = _package_file(TRANS)  # a coordinate transform, no BEM
    with pytest.raises(InputError, match=r"fsaverage-trans\.fif: no readable BEM surface"):
        read_mesh(trans)


# -- small files written here ----------------------------------------------------------------------------------


def _gifti(vertices: np.ndarray | None, faces: np.ndarray | None, extra=()) -> nib.GiftiImage:
    arrays = list(extra)
    if vertices is not None:
        arrays.append(nib.gifti.GiftiDataArray(vertices.astype(np.float32), intent="NIFTI_INTENT_POINTSET"))
    if faces is not None:
        arrays.append(nib.gifti.GiftiDataArray(faces.astype(np.int32), intent="NIFTI_INTENT_TRIANGLE"))
    return nib.GiftiImage(darrays=arrays)


def _write_gifti(path: Path, image: nib.GiftiImage) -> Path:
    data = image.to_bytes()
    path.write_bytes(gzip.compress(data) if path.name.lower().endswith(".gz") else data)
    return path


def _bem_surface(vertices_m: np.ndarray, faces: np.ndarray, surface_id: int) -> dict:
    return {
        "rr": vertices_m,
        "tris": faces.astype(np.int32),
        "id": surface_id,
        "sigma": 1.0,
        "coord_frame": mne.io.constants.FIFF.FIFFV_COORD_MRI,
        "np": len(vertices_m),
        "ntri": len(faces),
    }


@pytest.mark.parametrize("name", ["sphere.gii", "sphere.gii.gz", "SPHERE.GII.GZ"])
def test_gifti_round_trip(tmp_path, name):
    v, f = icosphere(2, radius=30.0, centre=(5.0, -3.0, 8.0))
    path = _write_gifti(tmp_path / name, _gifti(v, f))
    vertices, faces = read_mesh(path)
    np.testing.assert_allclose(vertices, v, atol=1e-5)  # stored as float32
    np.testing.assert_array_equal(faces, f)
    scaled, _ = read_mesh(path, scale=2.0)
    np.testing.assert_allclose(scaled, 2.0 * vertices)
    assert prepare_surface(vertices, faces, str(path)).report.genus == 0


def test_bem_fif_round_trip_in_mm(tmp_path):
    v, f = icosphere(2, radius=80.0)  # mm
    path = tmp_path / "sphere-bem.fif"
    mne.write_bem_surfaces(path, [_bem_surface(v / 1000.0, f, 4)], verbose="error")
    vertices, faces = read_mesh(path)
    np.testing.assert_allclose(vertices, v, atol=1e-3)  # FIF stores float32 metres
    np.testing.assert_array_equal(faces, f)
    assert 159.0 < np.ptp(vertices, axis=0).max() < 161.0


def test_bem_fif_with_several_surfaces_lists_them(tmp_path):
    v, f = icosphere(1, radius=80.0)
    path = tmp_path / "three-layer-bem.fif"
    surfaces = [_bem_surface(s * v / 1000.0, f, i) for s, i in ((1.0, 4), (0.9, 3), (0.8, 1))]
    mne.write_bem_surfaces(path, surfaces, verbose="error")
    with pytest.raises(
        InputError,
        match=r"three-layer-bem\.fif: FIF file holds 3 BEM surfaces, expected exactly "
        r"one: outer skin \(id 4\), outer skull \(id 3\), inner skull \(id 1\)",
    ):
        read_mesh(path)


# -- bad files -------------------------------------------------------------------------------------------------


def test_empty_files(tmp_path):
    for name in ("empty.gii", "empty.gii.gz", "empty.fif"):
        path = tmp_path / name
        path.write_bytes(b"")
        with pytest.raises(InputError, match=rf"{name}: file is empty"):
            read_mesh(path)


def test_garbage_and_truncated_gifti(tmp_path):
    v, f = icosphere(2, radius=30.0)
    good = _write_gifti(tmp_path / "good.gii", _gifti(v, f)).read_bytes()
    cases = {
        "junk.gii": b"this is not XML",
        "cut.gii": good[: len(good) // 2],
        "notgzip.gii.gz": good,  # plain XML under a .gz name
        "cut.gii.gz": gzip.compress(good)[:200],
        "junk-inside.gii.gz": gzip.compress(b"<?xml version='1.0'?><GIFTI"),
    }
    for name, data in cases.items():
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(InputError, match=rf"{re.escape(name)}: unreadable (gzipped )?GIFTI file"):
            read_mesh(path)


def test_gifti_without_a_mesh(tmp_path):
    v, f = icosphere(1)
    shape = nib.gifti.GiftiDataArray(np.zeros(len(v), np.float32), intent="NIFTI_INTENT_SHAPE")
    for name, image, found in (
        ("points.gii", _gifti(v, None), "NIFTI_INTENT_POINTSET"),
        ("triangles.gii", _gifti(None, f), "NIFTI_INTENT_TRIANGLE"),
        ("two-meshes.gii", _gifti(v, f, extra=_gifti(v, f).darrays), "NIFTI_INTENT_POINTSET, NIFTI_INTENT_TRIANGLE"),
        ("shape.gii", _gifti(None, None, extra=[shape]), "NIFTI_INTENT_SHAPE"),
        ("nothing.gii", _gifti(None, None), "no data arrays"),
    ):
        path = _write_gifti(tmp_path / name, image)
        with pytest.raises(InputError, match=rf"{re.escape(name)}: not a GIFTI surface.*found {found}"):
            read_mesh(path)


def test_gifti_with_bad_indices_or_coordinates(tmp_path):
    v, f = icosphere(1)
    path = _write_gifti(tmp_path / "out-of-range.gii", _gifti(v, f + 1))
    with pytest.raises(InputError, match=r"out-of-range\.gii: faces index vertices that do not exist"):
        read_mesh(path)
    v_nan = v.copy()
    v_nan[3] = np.nan
    path = _write_gifti(tmp_path / "nan.gii", _gifti(v_nan, f))
    with pytest.raises(InputError, match=r"nan\.gii: 1 vertices have NaN"):
        read_mesh(path)
    path = _write_gifti(tmp_path / "empty-mesh.gii", _gifti(np.zeros((0, 3)), np.zeros((0, 3), np.int32)))
    with pytest.raises(InputError, match=r"empty-mesh\.gii: mesh is empty"):
        read_mesh(path)


def test_garbage_and_truncated_fif(tmp_path):
    v, f = icosphere(3, radius=80.0)
    good = tmp_path / "good-bem.fif"
    mne.write_bem_surfaces(good, [_bem_surface(v / 1000.0, f, 1)], verbose="error")
    data = good.read_bytes()
    for name, content in (("junk.fif", b"not a FIF file at all"), ("cut-bem.fif", data[: len(data) // 2])):
        path = tmp_path / name
        path.write_bytes(content)
        with pytest.raises(InputError, match=rf"{re.escape(name)}: no readable BEM surface"):
            read_mesh(path)


def test_other_compressed_meshes_are_not_guessed(tmp_path):
    path = tmp_path / "sphere.stl.gz"
    path.write_bytes(gzip.compress(b"solid x\nendsolid x\n"))
    with pytest.raises(InputError, match=r"sphere\.stl\.gz: unsupported mesh format '\.gz'"):
        read_mesh(path)


def test_flat_base_cuts_a_closed_flat_bottom():
    """A sphere of radius 10 cut 4 mm above its lowest point: closed and genus 0, its lowest vertices all
    at that height (the cap), everything above unchanged, and the volume of the spherical cap removed."""
    from nestcraft.meshcheck import is_closed_genus0, mesh_report
    from nestcraft.tasks.input.load import flat_base

    V, F = icosphere(4, radius=10.0)
    V2, F2 = flat_base(V, F, 4.0, "sphere")
    r = mesh_report(V2, F2)
    assert is_closed_genus0(r) and r.self_intersections == 0 and r.volume > 0
    assert V2[:, 2].min() == pytest.approx(-6.0, abs=1e-9)
    cap = np.abs(V2[:, 2] + 6.0) < 1e-9
    assert cap.sum() >= 3 and np.abs(V2[~cap, 2]).max() <= 10.0 + 1e-9
    kept = V[V[:, 2] > -6.0 + 1e-6]
    assert np.isin(np.round(kept, 9).view([("", float)] * 3), np.round(V2, 9).view([("", float)] * 3)).all()
    removed = mesh_report(V, F).volume - r.volume
    cap_volume = np.pi * 4.0**2 * (3 * 10.0 - 4.0) / 3  # of the ideal sphere; the icosphere is a little smaller
    assert removed == pytest.approx(cap_volume, rel=0.03)


def test_flat_base_above_the_top_is_refused():
    from nestcraft.errors import MeshError
    from nestcraft.tasks.input.load import flat_base

    V, F = icosphere(2, radius=10.0)
    with pytest.raises(MeshError, match=r"flat_base_mm 25 is not below the top of the surface \(20 mm high\)"):
        flat_base(V, F, 25.0, "sphere.stl")
