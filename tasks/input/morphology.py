"""Binary morphology on voxel masks with radii in millimetres, for `tasks.volume`.

Balls are exact Euclidean balls in world millimetres for any voxel size: dilation and erosion are
thresholds of `scipy.ndimage.distance_transform_edt` with `sampling` = voxel sizes (linear in the voxel
count, whatever the radius, unlike a structuring element). The caller pads masks so that nothing
touches the array border: outside the array counts as background.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage as ndi

from nestcraft.errors import CatalogError

FILL_MODES = ("none", "slices", "3d")


def dilate_mm(mask: np.ndarray, radius_mm: float, spacing: tuple[float, float, float]) -> np.ndarray:
    """Voxels within `radius_mm` of the mask. mask : (I, J, K) bool, padded by at least the radius."""
    if radius_mm <= 0 or not mask.any():
        return mask.copy()
    return ndi.distance_transform_edt(~mask, sampling=spacing) <= radius_mm


def erode_mm(mask: np.ndarray, radius_mm: float, spacing: tuple[float, float, float]) -> np.ndarray:
    """Voxels farther than `radius_mm` from the background. mask : (I, J, K) bool, padded by one voxel."""
    if radius_mm <= 0 or not mask.any():
        return mask.copy()
    return ndi.distance_transform_edt(mask, sampling=spacing) > radius_mm


def close_mm(mask: np.ndarray, radius_mm: float, spacing: tuple[float, float, float]) -> np.ndarray:
    """Ball closing: bridges gaps and tunnels narrower than about 2 * radius (removes handles)."""
    return erode_mm(dilate_mm(mask, radius_mm, spacing), radius_mm, spacing) | mask


def open_mm(mask: np.ndarray, radius_mm: float, spacing: tuple[float, float, float]) -> np.ndarray:
    """Ball opening: removes specks and bridges thinner than about 2 * radius."""
    return dilate_mm(erode_mm(mask, radius_mm, spacing), radius_mm, spacing) & mask


def fill_holes(mask: np.ndarray, mode: str) -> np.ndarray:
    """Fill cavities: "none", "3d" (enclosed background in 3-D) or "slices".

    "slices" first fills, along each of the three array axes, every region of background enclosed
    within its slice, then fills in 3-D. It closes shapes that are open at the edge of the scan (a head
    cropped at the neck), where a 3-D fill alone does nothing.
    """
    if mode not in FILL_MODES:
        raise CatalogError(f"fill must be one of {FILL_MODES}, got {mode!r}", "VolumeSelection.fill")
    if mode == "none":
        return mask.copy()
    out = mask.copy()
    if mode == "slices":
        for axis in range(3):
            structure = np.zeros((3, 3, 3), bool)
            index = [slice(None)] * 3
            index[axis] = 1
            structure[tuple(index)] = ndi.generate_binary_structure(2, 1)
            # Pad the slice axis with a background slice on each side: with in-plane connectivity the
            # border seeds of the end slices do not spread, so every real slice is filled on its own.
            widths = [(0, 0)] * 3
            widths[axis] = (1, 1)
            padded = np.pad(out, widths)
            filled = ndi.binary_fill_holes(padded, structure=structure)
            out = filled[tuple(slice(1, -1) if a == axis else slice(None) for a in range(3))]
    return ndi.binary_fill_holes(out)


def keep_component(mask: np.ndarray, seed: np.ndarray | None = None) -> np.ndarray:
    """Keep one 6-connected component: the largest, or the one nearest to `seed` (index coordinates).

    Ties are broken by the lowest label (scan order), so the result is deterministic.
    """
    labels, count = ndi.label(mask)
    if count <= 1:
        return mask.copy()
    if seed is None:
        sizes = np.bincount(labels.ravel())[1:]
        return labels == int(np.argmax(sizes)) + 1
    points = np.argwhere(labels > 0)
    nearest = points[int(np.argmin(((points - np.asarray(seed)) ** 2).sum(axis=1)))]
    return labels == labels[tuple(nearest)]


def bounding_box(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and one-past-last index of the true voxels on each axis: (3,) int64 each."""
    nonzero = [np.flatnonzero(mask.any(axis=tuple(a for a in range(3) if a != axis))) for axis in range(3)]
    lo = np.array([n[0] for n in nonzero], np.int64)
    hi = np.array([n[-1] + 1 for n in nonzero], np.int64)
    return lo, hi


def padded_crop(mask: np.ndarray, pad: int) -> tuple[np.ndarray, np.ndarray]:
    """The mask's bounding box grown by `pad` voxels on every side (zeros beyond the array).

    Returns
    -------
    crop : (I', J', K') bool
    origin : (3,) int64, index in `mask` of the crop's voxel (0, 0, 0); may be negative
    """
    lo, hi = bounding_box(mask)
    crop = np.pad(mask[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]], pad)
    return crop, lo - pad
