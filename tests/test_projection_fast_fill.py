"""The colour step's cheaper array work gives the former bytes: `fill_covered` writes what the former boolean
mask assignment wrote (row-major and column-major colours, empty and full coverage), and `to_uint8` in one
temporary equals the former `rint(clip(rgb) * 255)` for float32, float64 and integer input, halves and values
outside [0, 1] included."""

from __future__ import annotations

import numpy as np
import pytest

from nestcraft.tasks.projection.colour import to_uint8
from nestcraft.tasks.projection.step import fill_covered


def former_to_uint8(rgb) -> np.ndarray:
    return np.rint(np.clip(rgb, 0.0, 1.0) * 255.0).astype(np.uint8)


@pytest.mark.parametrize("share", [0.0, 0.3, 1.0])
@pytest.mark.parametrize("order", ["C", "F"])
def test_fill_covered_equals_the_mask_assignment(share, order):
    rng = np.random.default_rng(int(share * 10))
    covered = (rng.random((37, 53)) < share).astype(np.uint8)
    P = int(covered.sum())
    rgb = np.asarray(rng.integers(0, 255, (P, 3), dtype=np.uint8), order=order)
    want = np.full((37, 53, 3), 255, np.uint8)
    want[covered.astype(bool)] = rgb
    got = np.full((37, 53, 3), 255, np.uint8)
    fill_covered(got, covered, rgb)
    assert np.array_equal(got, want)
    if 0 < share < 1:
        assert (got != 255).any() and (got == 255).all(axis=2).any()  # some colours, some white


def test_fill_covered_needs_one_colour_per_covered_pixel():
    covered = np.eye(4, dtype=np.uint8)
    with pytest.raises(ValueError, match="4 covered pixels but 3 colours"):
        fill_covered(np.zeros((4, 4, 3), np.uint8), covered, np.zeros((3, 3), np.uint8))


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.int64])
def test_to_uint8_equals_the_former(dtype):
    rng = np.random.default_rng(5)
    x = rng.uniform(-0.2, 1.2, (3, 4001))
    x[:, :256] = (np.arange(256) + 0.5) / 255.0  # halves: rint's ties to even
    x[:, 256:260] = [0.0, 1.0, -0.0, 0.5]
    x = x.astype(dtype) if dtype is not np.int64 else rng.integers(-2, 3, (3, 4001))
    for rgb in (x.T, np.ascontiguousarray(x.T)):  # as mix_inks gives (a transposed view) and row-major
        got, want = to_uint8(rgb), former_to_uint8(rgb)
        assert got.dtype == np.uint8 and got.shape == want.shape and np.array_equal(got, want)
    if dtype is not np.int64:
        assert len(np.unique(to_uint8(x))) == 256  # every level met
