"""The faster raster and per-face sums give the former bytes: every Raster field and every per_face value equal
bit for bit (signed zeros too) to the implementation they replace, kept here as the reference, on patches with
pixel centres on shared edges, exact distance ties in the bleed, holes, notches and degenerate faces."""

from __future__ import annotations

import numpy as np
import pytest

from nestcraft.tasks.projection.raster import (
    MM_PER_INCH,
    Raster,
    _free_pixels,
    _pixels,
    _ranges,
    affine_inverse,
    rasterize,
)
from nestcraft.tasks.projection.rays import per_face


# -- the former implementation (rays.per_face and raster.rasterize before 8da59b7), the reference ---------------
def ref_per_face(face: np.ndarray, bary: np.ndarray, corners: np.ndarray) -> np.ndarray:
    out = np.zeros((len(face), corners.shape[2]))
    for j in range(corners.shape[2]):
        col = out[:, j]
        for k in range(corners.shape[1]):
            c = corners[:, k, j][face]
            col += bary[:, k] * c if k < bary.shape[1] else c
    return out


def ref_near_free(tris, lo, px, H, W, grow, free):
    count = np.zeros((H + 1, W + 1), np.int64)
    count[1:, 1:] = np.cumsum(np.cumsum(free.reshape(H, W), axis=0), axis=1)
    xy_lo, xy_hi = tris.min(axis=1), tris.max(axis=1)
    c0 = np.clip(np.floor((xy_lo[:, 0] - grow - lo[0]) / px - 0.5).astype(np.int64) - 1, 0, W - 1)
    c1 = np.clip(np.ceil((xy_hi[:, 0] + grow - lo[0]) / px - 0.5).astype(np.int64) + 1, 0, W - 1)
    r0 = np.clip(np.floor((xy_lo[:, 1] - grow - lo[1]) / px - 0.5).astype(np.int64) - 1, 0, H - 1)
    r1 = np.clip(np.ceil((xy_hi[:, 1] + grow - lo[1]) / px - 0.5).astype(np.int64) + 1, 0, H - 1)
    inside = count[r1 + 1, c1 + 1] - count[r0, c1 + 1] - count[r1 + 1, c0] + count[r0, c0]
    return inside > 0


def ref_distance_outside(q, tris):
    out = np.full(len(q), np.inf)
    for i in range(3):
        a, b = tris[:, i], tris[:, (i + 1) % 3]
        ab = b - a
        t = np.clip(((q - a) * ab).sum(axis=1) / np.maximum((ab * ab).sum(axis=1), np.finfo(float).tiny), 0.0, 1.0)
        out = np.minimum(out, np.linalg.norm(q - (a + t[:, None] * ab), axis=1))
    return out


def ref_rasterize(faces_2d, dpi, bleed_mm=1.0) -> Raster:
    tris = np.asarray(faces_2d, float)
    px = MM_PER_INCH / float(dpi)
    pad = bleed_mm + 2 * px
    lo = np.floor((tris.reshape(-1, 2).min(axis=0) - pad) / px) * px
    hi = tris.reshape(-1, 2).max(axis=0) + pad
    W, H = (np.ceil((hi - lo) / px)).astype(int)
    inv, ok = affine_inverse(tris)
    good = np.flatnonzero(ok)
    face, lin = _pixels(tris[good], lo, px, H, W, 0.0)
    grid = np.full(H * W, np.iinfo(np.int32).max, np.int32)
    np.minimum.at(grid, lin, good[face].astype(np.int32))
    grid[grid == np.iinfo(np.int32).max] = -1
    lin = np.flatnonzero(grid >= 0)
    face, inside = grid[lin], np.ones(len(lin), bool)
    if bleed_mm > 0:
        near = ref_near_free(tris[good], lo, px, H, W, bleed_mm, grid < 0)
        bf, blin = _pixels(tris[good][near], lo, px, H, W, bleed_mm)
        free = grid[blin] < 0
        bf, blin = good[near][bf[free]], blin[free]
        rows, cols = np.divmod(blin, W)
        q = np.stack([lo[0] + (cols + 0.5) * px, lo[1] + (rows + 0.5) * px], axis=1)
        d = ref_distance_outside(q, tris[bf])
        order = np.lexsort((d, blin))
        blin, bf, d = blin[order], bf[order], d[order]
        first = np.flatnonzero(np.r_[len(blin) > 0, blin[1:] != blin[:-1]])
        blin = blin[first]
        keep = d[first] <= bleed_mm
        inside = np.zeros(H * W, bool)
        inside[lin] = True
        grid[blin[keep]] = bf[first][keep]
        lin = np.flatnonzero(grid >= 0)
        face, inside = grid[lin], inside[lin]
    rows, cols = np.divmod(lin, W)
    q = np.stack([lo[0] + (cols + 0.5) * px, lo[1] + (rows + 0.5) * px], axis=1)
    corners = np.zeros((len(tris), 3, 3))
    corners[:, :2, 1:] = np.transpose(inv, (0, 2, 1))
    corners[:, 2, 1:] = -np.einsum("fij,fj->fi", inv, tris[:, 0])
    corners[:, :, 0] = -corners[:, :, 1:].sum(axis=2)
    corners[:, 2, 0] += 1.0
    bary = ref_per_face(face, q, corners)
    return Raster(float(lo[0]), float(lo[1]), px, (int(H), int(W)), rows.astype(np.int32), cols.astype(np.int32),
                  face.astype(np.int32), bary, inside)


# -- patches --------------------------------------------------------------------------------------------------
def grid_patch(n: int, cell: float, jitter: float, drop: float, seed: int) -> np.ndarray:
    """(F, 3, 2) an n x n grid of squares of side `cell` mm, each split in two, vertices moved by up to
    `jitter` mm, a share `drop` of the triangles removed (holes and notches: bleed inside the patch)."""
    rng = np.random.default_rng(seed)
    xy = np.stack(np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij"), axis=-1).reshape(-1, 2) * cell
    xy = xy + rng.uniform(-jitter, jitter, xy.shape) + 5.0
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    tris = tris[rng.permutation(len(tris))]  # face order is not the grid's
    keep = rng.random(len(tris)) >= drop
    return xy[tris[keep]]


PATCHES = {
    # integer corners on 1 mm pixels (dpi 25.4): centres on shared edges, exact ties of bleed distances
    "exact grid": (grid_patch(6, 4.0, 0.0, 0.2, 1), 25.4, 2.5),
    "exact grid, no bleed": (grid_patch(6, 4.0, 0.0, 0.2, 1), 25.4, 0.0),
    "half-pixel grid": (grid_patch(5, 2.5, 0.0, 0.3, 2), 50.8, 1.0),
    "jittered": (grid_patch(8, 3.0, 0.9, 0.15, 3), 120.0, 1.0),
    "jittered, wide bleed": (grid_patch(7, 2.0, 0.6, 0.25, 4), 200.0, 3.0),
    "fine": (grid_patch(4, 6.0, 1.5, 0.0, 5), 300.0, 1.0),
}


def assert_same_raster(got: Raster, want: Raster) -> None:
    assert (got.x0, got.y0, got.px, got.shape) == (want.x0, want.y0, want.px, want.shape)
    for name in ("rows", "cols", "face", "inside", "bary"):
        a, b = getattr(got, name), getattr(want, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        assert np.array_equal(a, b), name
    assert np.array_equal(np.signbit(got.bary), np.signbit(want.bary))  # signed zeros too


@pytest.mark.parametrize("name", list(PATCHES))
def test_rasterize_gives_the_former_raster_bit_for_bit(name):
    tris, dpi, bleed = PATCHES[name]
    got, want = rasterize(tris, dpi, bleed), ref_rasterize(tris, dpi, bleed)
    assert_same_raster(got, want)
    if bleed:
        assert (~got.inside).sum() > 50  # the bleed (nearest-face) path ran on many pixels


def test_rasterize_with_a_degenerate_face():
    tris = grid_patch(5, 3.0, 0.4, 0.1, 6)
    tris = np.concatenate([tris, tris[:1, [0, 0, 1]]])  # a face with a repeated corner: never rasterised
    assert_same_raster(rasterize(tris, 150.0, 1.5), ref_rasterize(tris, 150.0, 1.5))


@pytest.mark.parametrize("share", [0.0, 0.03, 0.5, 0.97, 1.0])
def test_free_pixels_are_the_scanned_pixels_left_free_in_order(share):
    rng = np.random.default_rng(8)
    tris = grid_patch(4, 3.0, 0.5, 0.0, 9)
    H, W, px, grow = 90, 80, 0.2, 0.7
    lo = np.array([4.0, 4.5])
    free = rng.random(H * W) < share
    free[:W] = True  # a run across the first rows
    free[W:2 * W + 3] = False
    f, lin = _pixels(tris, lo, px, H, W, grow)
    got = _free_pixels(tris, lo, px, H, W, grow, free)
    assert np.array_equal(got[0], f[free[lin]]) and np.array_equal(got[1], lin[free[lin]])


def test_a_bleed_pixel_equally_near_two_faces_takes_the_lower_one():
    # Two triangles mirrored about x = 10.5 (a column of 1 mm pixel centres): the free pixels on that column
    # below their tips are exactly as near to both; the face listed first (index 0) wins, as before.
    right = np.array([[12.0, 2.0], [16.0, 2.0], [12.0, 8.0]])
    left = right.copy()
    left[:, 0] = 21.0 - left[:, 0]
    for order in ([right, left], [left, right]):
        tris = np.array(order)
        r = rasterize(tris, 25.4, 2.0)
        on_axis = (~r.inside) & (r.x0 + (r.cols + 0.5) * r.px == 10.5)
        assert on_axis.sum() >= 2
        assert (r.face[on_axis] == 0).all()
        assert_same_raster(r, ref_rasterize(tris, 25.4, 2.0))


@pytest.mark.parametrize("sort", [False, True])  # short runs of faces (a gather) and long ones (repeat)
def test_per_face_is_the_former_row_major_sum(sort):
    rng = np.random.default_rng(7)
    P, F = 20000, 40
    face = rng.integers(0, F, P)
    if sort:
        face = np.sort(face)
    corners = rng.normal(size=(F, 3, 3)) * rng.choice([0.0, 1.0, -1.0, 1e-300, 1e12], size=(F, 3, 3))
    bary = rng.normal(size=(P, 3)) * rng.choice([0.0, -0.0, 1.0], size=(P, 3))
    for b in (bary, bary[:, :2], np.asfortranarray(bary)):  # with and without the column of ones
        got, want = per_face(face, b, corners), ref_per_face(face, b, corners)
        assert np.array_equal(got, want) and np.array_equal(np.signbit(got), np.signbit(want))
    assert per_face(face[:0], bary[:0], corners).shape == (0, 3)


def test_ranges_helper_unchanged():
    which, value = _ranges(np.array([2, 5, 4]), np.array([4, 4, 6]))  # the second range is empty
    assert which.tolist() == [0, 0, 0, 2, 2, 2] and value.tolist() == [2, 3, 4, 4, 5, 6]
