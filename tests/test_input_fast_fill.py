"""`fill_holes(mask, "slices")` leaves out the 3-D fill after its slice passes: on masks with cavities,
tunnels, open ends and shapes touching the box, a 3-D fill of its result (scipy's) changes nothing, and the
result is the slice passes followed by the 3-D fill, as scipy computes them."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage as ndi

from nestcraft.tasks.input import morphology as morph
from tests.test_input_morphology import _scipy_fill  # the slice fill as specified, with scipy


def _masks():
    rng = np.random.default_rng(2026)
    for seed in range(40):
        shape = tuple(int(n) for n in rng.integers(3, 30, 3))
        noise = ndi.gaussian_filter(np.random.default_rng(seed).random(shape), float(rng.uniform(0.6, 2.5)))
        yield f"blobs-{seed}", noise > float(np.quantile(noise, rng.uniform(0.2, 0.8)))
    shell = np.zeros((14, 14, 14), bool)
    shell[2:12, 2:12, 2:12] = True
    shell[4:10, 4:10, 4:10] = False
    shell[6:8, 6:8, 6:8] = True  # a cavity holding an island
    yield "shell with island", shell
    cup = np.zeros((12, 12, 12), bool)
    cup[1:11, 1:11, :] = True
    cup[3:9, 3:9, 2:] = False  # open at the box's face along axis 2
    yield "cup open at the box", cup
    knot = np.zeros((16, 16, 16), bool)
    knot[2:14, 2:14, 7:9] = True
    knot[4:12, 4:12, 7:9] = False  # a ring: its hole is open along axis 2 only
    knot[7:9, 2:14, 2:14] |= True
    yield "ring and plate", knot


@pytest.mark.parametrize(("name", "mask"), list(_masks()))
def test_slice_fill_needs_no_3d_fill_after_it(name, mask):
    filled = morph.fill_holes(mask, "slices")
    np.testing.assert_array_equal(ndi.binary_fill_holes(filled), filled, err_msg=name)
    np.testing.assert_array_equal(filled, _scipy_fill(mask, "slices"), err_msg=name)
