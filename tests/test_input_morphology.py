"""The fast ball morphology and hole filling of tasks/input/morphology.py against scipy's, voxel for voxel."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage as ndi

from nestcraft.tasks.input import morphology as morph


def _blobs(shape: tuple[int, int, int], seed: int, level: float = 0.5, sigma: float = 1.5) -> np.ndarray:
    """A random mask of blobs with tunnels and cavities (smoothed noise, thresholded)."""
    rng = np.random.default_rng(seed)
    return ndi.gaussian_filter(rng.random(shape), sigma) > level


def _scipy_fill(mask: np.ndarray, mode: str) -> np.ndarray:
    """The hole filling as it was, with ndi.binary_fill_holes (slices padded along their axis)."""
    out = mask.copy()
    if mode == "slices":
        for axis in range(3):
            structure = np.zeros((3, 3, 3), bool)
            index = [slice(None)] * 3
            index[axis] = 1
            structure[tuple(index)] = ndi.generate_binary_structure(2, 1)
            widths = [(0, 0)] * 3
            widths[axis] = (1, 1)
            filled = ndi.binary_fill_holes(np.pad(out, widths), structure=structure)
            out = filled[tuple(slice(1, -1) if a == axis else slice(None) for a in range(3))]
    return ndi.binary_fill_holes(out)


@pytest.mark.parametrize(("spacing", "radius"), [
    ((1.0, 1.0, 1.0), 6.0), ((1.0, 1.0, 1.0), 3.0), ((1.0, 1.0, 1.0), 2.5), ((1.0, 1.0, 1.0), 1.0),
    ((1.0, 1.0, 1.0), 0.5), ((0.5, 1.0, 1.25), 2.3), ((0.75, 0.75, 1.5), 1.5), ((2.0, 2.0, 3.0), 7.0),
    ((0.0625, 0.0625, 0.0625), 0.4),
])
def test_ball_dilation_and_erosion_match_scipy_edt(spacing, radius):
    mask = np.pad(_blobs((26, 31, 23), seed=int(radius * 10), level=0.5), 8)
    grown = morph.dilate_mm(mask, radius, spacing)
    assert morph.within_mm(mask, radius, spacing) is not None  # the exact integer path was taken
    np.testing.assert_array_equal(grown, ndi.distance_transform_edt(~mask, sampling=spacing) <= radius)
    assert grown.sum() > mask.sum() if radius >= min(spacing) else (grown == mask).all()
    solid = np.pad(_blobs((26, 31, 23), seed=3, level=0.47, sigma=2.5), 2)
    shrunk = morph.erode_mm(solid, radius, spacing)
    np.testing.assert_array_equal(shrunk, ndi.distance_transform_edt(solid, sampling=spacing) > radius)
    closed = morph.close_mm(mask, radius, spacing)
    reference = (ndi.distance_transform_edt(ndi.distance_transform_edt(~mask, sampling=spacing) <= radius,
                                            sampling=spacing) > radius) | mask
    np.testing.assert_array_equal(closed, reference)


def test_off_grid_spacing_falls_back_to_scipy():
    mask = np.pad(_blobs((20, 20, 20), seed=5), 5)
    spacing = (0.9, 1.1, 1.0)  # no power-of-two unit makes 0.9 whole
    assert morph.within_mm(mask, 2.0, spacing) is None
    np.testing.assert_array_equal(morph.dilate_mm(mask, 2.0, spacing),
                                  ndi.distance_transform_edt(~mask, sampling=spacing) <= 2.0)


def test_radius_spanning_many_voxels_falls_back():
    mask = np.zeros((9, 9, 9), bool)
    mask[4, 4, 4] = True
    spacing = (0.0625, 0.0625, 0.0625)  # 4 mm is 64 voxels: 3 x 64 passes of uint16 would be slower than scipy
    assert morph.within_mm(mask, 4.0, spacing) is None
    assert morph.within_mm(mask, 0.25, spacing) is not None
    np.testing.assert_array_equal(morph.dilate_mm(mask, 4.0, spacing),
                                  ndi.distance_transform_edt(~mask, sampling=spacing) <= 4.0)


def test_radius_too_large_for_uint16_falls_back():
    mask = np.zeros((9, 9, 9), bool)
    mask[4, 4, 4] = True
    assert morph.within_mm(mask, 200.0, (1.0, 1.0, 1.0)) is None  # 200^2 > 65535 / 2
    assert morph.dilate_mm(mask, 200.0, (1.0, 1.0, 1.0)).all()


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("mode", ["3d", "slices"])
def test_fill_holes_matches_binary_fill_holes(seed, mode):
    rng = np.random.default_rng(seed)
    shape = tuple(int(n) for n in rng.integers(4, 28, 3))
    mask = _blobs(shape, seed, level=float(rng.uniform(0.45, 0.55)), sigma=float(rng.uniform(0.7, 2.0)))
    filled = morph.fill_holes(mask, mode)
    np.testing.assert_array_equal(filled, _scipy_fill(mask, mode))
    assert (filled >= mask).all()


def test_fill_holes_fills_a_cavity_and_an_open_ended_tube_by_slices():
    shell = np.zeros((12, 12, 12), bool)
    shell[2:10, 2:10, 2:10] = True
    shell[4:8, 4:8, 4:8] = False  # an enclosed cavity
    assert morph.fill_holes(shell, "3d")[5, 5, 5]
    tube = np.zeros((12, 12, 12), bool)
    tube[2:10, 2:10, :] = True
    tube[4:8, 4:8, :] = False  # open at both ends of axis 2: only the slices fill it
    assert not morph.fill_holes(tube, "3d")[5, 5, 5]
    assert morph.fill_holes(tube, "slices")[5, 5, 5]
