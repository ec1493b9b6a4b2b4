"""InVesalius .inv3 reader: the real Debian sample (Cranium.inv3) and small synthetic archives with known content."""

from __future__ import annotations

import gzip
import io
import plistlib
import tarfile
from pathlib import Path

import numpy as np
import pytest

from nestcraft.errors import InputError
from nestcraft.tasks.input.invesalius import read_inv3
from nestcraft.tasks.input.volume import VolumeSelection, read_volume, volume_surface

CRANIUM = Path("/usr/share/doc/invesalius-examples/examples/Cranium.inv3")  # Debian package invesalius-examples


def main_plist(shape=(3, 4, 5), dtype="int16", spacing=(0.5, 0.75, 2.0), **extra) -> bytes:
    doc = {
        "matrix": {"dtype": dtype, "filename": "matrix.dat", "shape": list(shape)},
        "modality": "CT",
        "orientation": 1,
        "spacing": list(spacing),
        **extra,
    }
    return plistlib.dumps(doc, fmt=plistlib.FMT_XML)


def write_inv3(path: Path, members: dict[str, bytes], folder: str = "tmpabc123") -> Path:
    """A gzipped tar of one folder holding `members`, as InVesalius writes it."""
    with tarfile.open(path, "w:gz") as archive:
        for name, raw in members.items():
            info = tarfile.TarInfo(f"{folder}/{name}")
            info.size = len(raw)
            archive.addfile(info, io.BytesIO(raw))
    return path


@pytest.fixture
def ramp() -> np.ndarray:
    """(3, 4, 5) int16 with distinct values: data[z, y, x] = 100 z + 10 y + x - 50."""
    z, y, x = np.meshgrid(np.arange(3), np.arange(4), np.arange(5), indexing="ij")
    return (100 * z + 10 * y + x - 50).astype(np.int16)


@pytest.fixture(scope="module")
def cranium():
    assert CRANIUM.is_file(), f"{CRANIUM} is missing: apt-get install invesalius-examples"
    return read_inv3(CRANIUM)


def test_cranium_shape_spacing_and_hounsfield_range(cranium):
    assert cranium.data.shape == (108, 256, 256)
    assert cranium.data.dtype == np.int16
    assert cranium.voxel_mm == pytest.approx((1.5, 0.9570312, 0.9570312))
    assert cranium.path == str(CRANIUM)
    assert not cranium.data.flags.writeable
    data = cranium.data
    assert data.min() == -1024  # air outside the field of view, the CT's padding value
    assert 2000 < data.max() < 3100  # dense bone and teeth; the metadata's scalar range ends at 3033
    air, bone = (data < -900).mean(), (data > 250).mean()
    assert 0.4 < air < 0.8 and 0.02 < bone < 0.15
    # Inside the head at the grid centre: brain and CSF, soft-tissue values.
    assert -20 < np.median(data[50:58, 120:136, 120:136]) < 60


def test_cranium_affine_is_ras_with_the_grid_centre_at_the_origin(cranium):
    affine = cranium.affine
    assert np.linalg.det(affine[:3, :3]) > 0
    assert np.allclose(np.linalg.norm(affine[:3, :3], axis=0), cranium.voxel_mm)
    centre = affine @ np.array([107 / 2, 255 / 2, 255 / 2, 1.0])
    assert np.allclose(centre[:3], 0.0)
    # Array z is world +z (superior), array y world +y (anterior), array x world -x (towards the left).
    step = affine[:3, :3]
    assert np.allclose(step[:, 0], (0, 0, 1.5)) and np.allclose(step[:, 1], (0, 0.9570312, 0))
    assert np.allclose(step[:, 2], (-0.9570312, 0, 0))


@pytest.mark.slow
def test_cranium_orientation_vertex_on_top_face_in_front(cranium):
    data = cranium.data
    tissue = (data > -300).sum(axis=(1, 2))
    # The head narrows towards the vertex: the top slices hold the least tissue, the last one none.
    assert tissue[-1] == 0 and tissue[-3] < tissue[60] / 10 < tissue[10]
    # Teeth (enamel > 1500 HU) sit in the lowest slices and in front (high array y = anterior).
    teeth = np.argwhere(data > 1500)
    lowest = teeth[teeth[:, 0] < 10]
    assert len(lowest) > 100 and np.median(lowest[:, 1]) > 160
    # The skin surface: its highest point is the vertex, centred over the head, its most anterior the face.
    vertices, _, report = volume_surface(
        cranium, VolumeSelection(above=-300, opening_mm=2, fill="slices", closing_mm=8)
    )
    assert report.genus == 0 and 2.8 < report.volume_ml / 1000 < 3.6
    top = vertices[np.argmax(vertices[:, 2])]
    assert top[2] > 75 and abs(top[0]) < 40 and abs(top[1]) < 60  # near the top slice (80.25 mm)
    assert vertices[:, 2].max() - vertices[:, 2].min() > 150
    front = vertices[np.argmax(vertices[:, 1])]
    assert front[1] > 100 and abs(front[0]) < 20 and front[2] < -20  # the nose: midline, low, in front


def test_read_volume_dispatches_inv3(cranium):
    volume = read_volume(CRANIUM)
    assert volume.data.shape == cranium.data.shape and np.array_equal(volume.affine, cranium.affine)


def test_synthetic_archive_round_trips(tmp_path, ramp):
    path = write_inv3(
        tmp_path / "ramp.inv3", {"main.plist": main_plist(), "matrix.dat": ramp.tobytes(), "mask_0.plist": b"<plist/>"}
    )
    volume = read_inv3(path)
    assert volume.data.dtype == np.int16 and np.array_equal(volume.data, ramp)
    assert volume.voxel_mm == pytest.approx((2.0, 0.75, 0.5))  # spacing is stored (x, y, z)
    # Voxel (z, y, x) = (2, 3, 4) is the last one: +2 mm above, +1.125 mm in front, -1 mm to the left of centre.
    assert np.allclose(volume.affine @ (2, 3, 4, 1.0), (-1.0, 1.125, 2.0, 1.0))
    assert np.allclose(volume.affine @ (1, 1.5, 2, 1.0), (0, 0, 0, 1.0))


def test_synthetic_float_matrix_is_read_little_endian(tmp_path, ramp):
    values = ramp.astype("<f4") / 4
    path = write_inv3(
        tmp_path / "float.inv3", {"main.plist": main_plist(dtype="float32"), "matrix.dat": values.tobytes()}
    )
    volume = read_inv3(path)
    assert volume.data.dtype == np.float32 and np.array_equal(volume.data, values)


def test_matrix_named_in_the_metadata_is_used(tmp_path, ramp):
    meta = plistlib.loads(main_plist())
    meta["matrix"]["filename"] = "image.raw"
    path = write_inv3(
        tmp_path / "named.inv3",
        {"main.plist": plistlib.dumps(meta), "image.raw": ramp.tobytes(), "matrix.dat": b"\0" * 4},
    )
    assert np.array_equal(read_inv3(path).data, ramp)


def test_truncated_matrix_is_refused(tmp_path, ramp):
    path = write_inv3(tmp_path / "short.inv3", {"main.plist": main_plist(), "matrix.dat": ramp.tobytes()[:-10]})
    with pytest.raises(InputError, match="110 bytes but shape") as err:
        read_inv3(path)
    assert err.value.source == str(path)


def test_truncated_archive_is_refused(tmp_path, ramp):
    good = write_inv3(tmp_path / "good.inv3", {"main.plist": main_plist(), "matrix.dat": ramp.tobytes() * 50})
    cut = tmp_path / "cut.inv3"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(InputError, match="truncated") as err:
        read_inv3(cut)
    assert err.value.source == str(cut)


def test_missing_matrix_is_refused(tmp_path):
    path = write_inv3(tmp_path / "nomatrix.inv3", {"main.plist": main_plist()})
    with pytest.raises(InputError, match="'matrix.dat'.*not in the archive") as err:
        read_inv3(path)
    assert err.value.source == str(path)


def test_missing_main_plist_is_refused(tmp_path, ramp):
    path = write_inv3(tmp_path / "noplist.inv3", {"matrix.dat": ramp.tobytes()})
    with pytest.raises(InputError, match="no main.plist") as err:
        read_inv3(path)
    assert str(path) in str(err.value)


@pytest.mark.parametrize(
    "content",
    [b"definitely not an archive\n" * 20, gzip.compress(b"plain text, gzipped" * 40)],
    ids=["text", "gzip-not-tar"],
)
def test_not_a_tar_is_refused(tmp_path, content):
    path = tmp_path / "fake.inv3"
    path.write_bytes(content)
    with pytest.raises(InputError, match="not a readable") as err:
        read_inv3(path)
    assert err.value.source == str(path)


def test_missing_and_empty_files_are_refused(tmp_path):
    with pytest.raises(InputError, match="file not found") as err:
        read_volume(tmp_path / "absent.inv3")
    assert err.value.source == str(tmp_path / "absent.inv3")
    empty = tmp_path / "empty.inv3"
    empty.touch()
    with pytest.raises(InputError, match="empty file"):
        read_inv3(empty)


@pytest.mark.parametrize(
    ("meta", "message"),
    [
        (b"<plist><dict><key>matrix</key>", "not a valid property list"),
        (plistlib.dumps({"spacing": [1.0, 1.0, 1.0]}), "missing the `matrix`"),
        (main_plist(shape=(3, 4)), "matrix.shape must be 3 positive integers"),
        (main_plist(shape=(3, 0, 5)), "matrix.shape must be 3 positive integers"),
        (main_plist(dtype="complex64"), "integer or float"),
        (main_plist(dtype="nonsense"), "not a numpy dtype"),
        (main_plist(spacing=(1.0, -1.0, 1.0)), "spacing must be 3 finite numbers"),
        (main_plist(orientation=2), "orientation 2 is not supported"),
    ],
    ids=["xml", "no-matrix", "shape-2d", "shape-zero", "complex", "dtype", "spacing", "coronal"],
)
def test_bad_metadata_is_refused(tmp_path, ramp, meta, message):
    path = write_inv3(tmp_path / "bad.inv3", {"main.plist": meta, "matrix.dat": ramp.tobytes()})
    with pytest.raises(InputError, match=message) as err:
        read_inv3(path)
    assert str(path) in err.value.source and "main.plist" in err.value.source
