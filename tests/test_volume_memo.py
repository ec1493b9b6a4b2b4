"""read_volume reuses the voxels of the file it read last only while the file's bytes are the same."""

from __future__ import annotations

import nibabel as nib
import numpy as np
import pytest

from nestcraft.errors import InputError
from nestcraft.tasks.input.volume import read_volume


def _write(path, data: np.ndarray) -> None:
    nib.save(nib.Nifti1Image(data, np.diag([1.0, 1.0, 2.0, 1.0])), str(path))


def test_same_file_gives_the_same_read_only_volume(tmp_path):
    path = tmp_path / "labels.nii.gz"
    data = np.zeros((6, 7, 8), np.int16)
    data[2:4, 2:5, 3:6] = 5
    _write(path, data)
    first, again = read_volume(path), read_volume(path)
    assert again is first
    assert not first.data.flags.writeable and not first.affine.flags.writeable
    np.testing.assert_array_equal(first.data, data)


def test_changed_bytes_are_read_again(tmp_path):
    path = tmp_path / "labels.nii.gz"
    data = np.zeros((6, 7, 8), np.int16)
    _write(path, data)
    before = read_volume(path)
    data[1, 1, 1] = 9  # same size, same header, other voxels
    _write(path, data)
    after = read_volume(path)
    assert after is not before and int(after.data[1, 1, 1]) == 9 and int(before.data[1, 1, 1]) == 0


def test_a_truncated_copy_is_still_refused(tmp_path):
    path = tmp_path / "labels.nii.gz"
    _write(path, np.ones((20, 20, 20), np.int16))
    read_volume(path)
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(InputError, match="labels.nii.gz"):
        read_volume(path)
