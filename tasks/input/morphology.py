"""Binary morphology on voxel masks with radii in millimetres, for `tasks.volume`.

Balls are exact Euclidean balls in world millimetres for any voxel size: dilation and erosion are
thresholds of `scipy.ndimage.distance_transform_edt` with `sampling` = voxel sizes (linear in the voxel
count, whatever the radius, unlike a structuring element). The caller pads masks so that nothing
touches the array border: outside the array counts as background.

On grids whose voxel sizes are multiples of 1/16 mm (1 mm templates, 0.5 mm CTs), the balls are computed by
`within_mm` instead: squared distances in whole units, exact, so the masks are the same voxel for voxel as
scipy's, in a third of its time or less. Hole filling labels the background once (`ndi.label`) instead of
growing it from the border voxel layer by voxel layer (`ndi.binary_fill_holes`), with the same result.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage as ndi

from nestcraft.errors import CatalogError

FILL_MODES = ("none", "slices", "3d")


GRID_UNITS = (1, 2, 4, 8, 16)  # voxel sizes that are whole multiples of 1/q mm get exact integer distances
# `within_mm` passes over the array twice per voxel of reach and axis, ~1 ns per voxel and byte each; scipy's
# transform costs ~200 ns per voxel whatever the radius. Past this many reach-bytes scipy is used.
MAX_WINDOW_BYTES = 96


def dilate_mm(mask: np.ndarray, radius_mm: float, spacing: tuple[float, float, float]) -> np.ndarray:
    """Voxels within `radius_mm` of the mask. mask : (I, J, K) bool, padded by at least the radius."""
    if radius_mm <= 0 or not mask.any():
        return mask.copy()
    fast = within_mm(mask, radius_mm, spacing)
    if fast is not None:
        return fast
    return ndi.distance_transform_edt(~mask, sampling=spacing) <= radius_mm


def erode_mm(mask: np.ndarray, radius_mm: float, spacing: tuple[float, float, float]) -> np.ndarray:
    """Voxels farther than `radius_mm` from the background. mask : (I, J, K) bool, padded by one voxel."""
    if radius_mm <= 0 or not mask.any():
        return mask.copy()
    fast = within_mm(~mask, radius_mm, spacing)
    if fast is not None:
        return ~fast
    return ndi.distance_transform_edt(mask, sampling=spacing) > radius_mm


def within_mm(features: np.ndarray, radius_mm: float, spacing: tuple[float, float, float]) -> np.ndarray | None:
    """Voxels whose distance to the nearest True voxel of `features` is at most `radius_mm`: the same mask as
    `ndi.distance_transform_edt(~features, sampling=spacing) <= radius_mm`, voxel for voxel.

    Why: scipy's exact transform computes every voxel's nearest feature and its float distance (1.3 CPU s on
    the 8 M voxels of Colin27's head box, twice per closing); a ball only needs the squared distances up to
    the radius. Where each voxel size is a whole number of 1/q mm (q in `GRID_UNITS`), every squared distance
    scipy computes is exactly n / q^2 for a whole n, so the test is `n <= n_max` with n_max from the same float
    comparison; n is the separable min-plus of per-axis squared offsets (u_a * k)^2 over a window of the
    radius, in uint8 or uint16 saturated just above n_max. Returns None when no q fits, the radius needs
    more than uint16 or spans too many voxels (`MAX_WINDOW_BYTES`), or there is no feature (the caller then
    uses scipy).
    """
    units = _grid_units(spacing)
    if units is None or not features.any():
        return None
    q, u = units
    n_max = math.floor((radius_mm * q) ** 2)
    while n_max >= 0 and not _inside(n_max, q, radius_mm):
        n_max -= 1
    while _inside(n_max + 1, q, radius_mm):
        n_max += 1
    if n_max < 0:  # not even the features themselves (a negative radius never gets here)
        return np.zeros(features.shape, bool)
    cap = n_max + 1  # every squared distance above n_max is held as cap
    if 2 * cap <= np.iinfo(np.uint8).max:
        dtype = np.uint8
    elif 2 * cap <= np.iinfo(np.uint16).max:
        dtype = np.uint16
    else:
        return None
    reach = [math.isqrt(n_max) // unit for unit in u]  # largest k with (u k)^2 <= n_max, per axis
    if sum(reach) * np.dtype(dtype).itemsize > MAX_WINDOW_BYTES:
        return None
    squared = np.where(features, dtype(0), dtype(cap))
    spare = np.empty_like(squared)
    for axis in range(3):
        if reach[axis]:
            _min_plus(squared, spare, axis, u[axis], reach[axis], cap)
            squared, spare = spare, squared
    return squared <= n_max


def _grid_units(spacing: tuple[float, float, float]) -> tuple[int, tuple[int, int, int]] | None:
    """(q, voxel sizes in 1/q mm) for the smallest q of `GRID_UNITS` making every size whole, else None."""
    for q in GRID_UNITS:
        scaled = [float(s) * q for s in spacing]  # exact: q is a power of two
        if all(v.is_integer() and 0 < v < 2**20 for v in scaled):
            return q, tuple(int(v) for v in scaled)
    return None


def _inside(n: int, q: int, radius_mm: float) -> bool:
    """scipy's test for a voxel at squared distance n / q^2 mm^2: sqrt in float64, then <= radius."""
    return bool(np.sqrt(np.float64(n) / np.float64(q * q)) <= radius_mm)


def _min_plus(squared: np.ndarray, out: np.ndarray, axis: int, unit: int, reach: int, cap: int) -> None:
    """out[x] = min over |k| <= reach of squared[x + k e_axis] + (unit k)^2, saturated at cap (`out` is
    another array of the same shape and type, overwritten)."""
    out[...] = squared
    n = squared.shape[axis]
    for k in range(1, min(reach, n - 1) + 1):
        step = squared.dtype.type((unit * k) ** 2)
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis], hi[axis] = slice(0, n - k), slice(k, n)
        lo, hi = tuple(lo), tuple(hi)
        np.minimum(out[lo], squared[hi] + step, out=out[lo])  # the nearer feature k voxels ahead
        np.minimum(out[hi], squared[lo] + step, out=out[hi])  # and k voxels behind
    np.minimum(out, squared.dtype.type(cap), out=out)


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

    The 3-D fill after the slices is skipped: it never changes anything there (one labelling of the box, 0.07
    CPU s on Colin27's head). A background voxel the last slice pass leaves is in an in-plane 4-connected
    background region that reaches its slice's edge, and that whole region stays background: so every
    6-connected background component reaches the array's faces, and none is enclosed.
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
            # In-plane connectivity: every slice is filled on its own, open only at its in-plane edges.
            out = _fill_enclosed(out, structure, [a for a in range(3) if a != axis])
        return out
    return _fill_enclosed(out, ndi.generate_binary_structure(3, 1), [0, 1, 2])


def _fill_enclosed(mask: np.ndarray, structure: np.ndarray, open_axes: list[int]) -> np.ndarray:
    """The mask with every background component (connected by `structure`) that touches no array face
    across `open_axes` filled in.

    The same as `ndi.binary_fill_holes(mask, structure)` (for "3d"; for a slice structure, the same as on a
    mask padded with a background slice at both ends of its slice axis), which grows the outside from the
    border voxel layer by voxel layer (0.2 CPU s per fill on Colin27's head box); one labelling of the
    background does it at once.
    """
    labels, count = ndi.label(~mask, structure)
    if count == 0:
        return mask.copy()
    outside = np.zeros(count + 1, bool)
    for axis in open_axes:
        outside[np.take(labels, 0, axis=axis)] = True
        outside[np.take(labels, -1, axis=axis)] = True
    outside[0] = False  # label 0 is the mask itself
    return ~outside[labels]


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
