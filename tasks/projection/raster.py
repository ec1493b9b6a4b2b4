"""Faces of a patch to print pixels: each pixel centre inside a face (or within the bleed past the patch
outline) is one point on that face, given by its barycentric coordinates.

The pixel grid is aligned with the page: pixel (row, col) covers x in [x0 + col * px, x0 + (col + 1) * px),
y likewise with y down, where `px = 25.4 / dpi` mm and (x0, y0) is a multiple of `px`. A pixel centre on an
edge shared by two faces goes to the lower face index. Bleed pixels (outside every face but
within `bleed_mm` of the patch) take the nearest face, with that face's barycentric coordinates
extrapolated: the face's plane continues past the cut line, so the texture does too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nestcraft.tasks.projection.rays import per_face

MM_PER_INCH = 25.4
INSIDE_EPS = 1e-9  # barycentric slack of the inside test (pixel centres on an edge count as inside)


@dataclass(frozen=True)
class Raster:
    """The covered pixels of one patch.

    x0, y0 : float, page position (mm) of the top-left corner of pixel (0, 0).
    px : float, pixel size (mm).
    shape : (H, W), the grid.
    rows, cols : (P,) int32, covered pixels, row-major order.
    face : (P,) int32, the face each pixel samples.
    bary : (P, 3) float64, barycentric coordinates of the pixel centre in that face (outside [0, 1] in the bleed).
    inside : (P,) bool, the pixel centre lies on its face (False: bleed).
    """

    x0: float
    y0: float
    px: float
    shape: tuple[int, int]
    rows: np.ndarray
    cols: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    inside: np.ndarray

    def centres(self) -> np.ndarray:
        """(P, 2) page positions (mm) of the covered pixel centres."""
        return np.stack([self.x0 + (self.cols + 0.5) * self.px, self.y0 + (self.rows + 0.5) * self.px], axis=1)

    def image(self, values: np.ndarray, fill=0) -> np.ndarray:
        """(H, W, ...) grid of per-pixel `values` (P, ...) in their dtype, `fill` where nothing is covered."""
        values = np.asarray(values)
        out = np.full(self.shape + values.shape[1:], fill, dtype=values.dtype)
        out[self.rows, self.cols] = values
        return out


def affine_inverse(tris: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per triangle, the map from a 2D point to its last two barycentric coordinates.

    tris : (F, 3, 2) float64. Returns (F, 2, 2) inverse edge matrices and (F,) bool nondegenerate.
    """
    e = np.stack([tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]], axis=2)  # columns: edge 01, edge 02
    det = e[:, 0, 0] * e[:, 1, 1] - e[:, 0, 1] * e[:, 1, 0]
    scale = np.maximum(np.abs(e).max(axis=(1, 2)), np.finfo(float).tiny) ** 2
    ok = np.abs(det) > 1e-12 * scale
    safe = np.where(ok, det, 1.0)
    inv = np.stack([np.stack([e[:, 1, 1], -e[:, 0, 1]], 1), np.stack([-e[:, 1, 0], e[:, 0, 0]], 1)], 1)
    return inv / safe[:, None, None], ok


def barycentric(points: np.ndarray, tris: np.ndarray, inv: np.ndarray | None = None) -> np.ndarray:
    """(P, 3) barycentric coordinates of 2D `points` (P, 2) in triangles `tris` (P, 3, 2)."""
    if inv is None:
        inv, _ = affine_inverse(tris)
    l12 = np.einsum("pij,pj->pi", inv, points - tris[:, 0])
    return np.column_stack([1.0 - l12.sum(axis=1), l12])


def rasterize(faces_2d: np.ndarray, dpi: float, bleed_mm: float = 1.0) -> Raster:
    """The pixels at `dpi` covered by the faces of one patch and a `bleed_mm` band around its outline.

    faces_2d : (F, 3, 2) float64, page frame, mm.
    """
    tris = np.asarray(faces_2d, float)
    if tris.ndim != 3 or tris.shape[1:] != (3, 2) or len(tris) == 0:
        raise ValueError(f"faces_2d must be (F, 3, 2) with F > 0, got {tris.shape}")
    if not dpi > 0 or not bleed_mm >= 0:
        raise ValueError(f"dpi must be > 0 and bleed_mm >= 0, got dpi={dpi}, bleed_mm={bleed_mm}")
    px = MM_PER_INCH / float(dpi)
    pad = bleed_mm + 2 * px
    lo = np.floor((tris.reshape(-1, 2).min(axis=0) - pad) / px) * px
    hi = tris.reshape(-1, 2).max(axis=0) + pad
    W, H = (np.ceil((hi - lo) / px)).astype(int)
    inv, ok = affine_inverse(tris)
    good = np.flatnonzero(ok)
    face, lin = _pixels(tris[good], lo, px, H, W, 0.0)
    grid = np.full(H * W, np.iinfo(np.int32).max, np.int32)
    np.minimum.at(grid, lin, good[face].astype(np.int32))  # the lowest face wins a pixel on a shared edge
    grid[grid == np.iinfo(np.int32).max] = -1
    lin = np.flatnonzero(grid >= 0)
    face, inside = grid[lin], np.ones(len(lin), bool)
    if bleed_mm > 0:  # each free pixel within the bleed of some face takes the nearest face
        bf, blin = _free_pixels(tris[good], lo, px, H, W, bleed_mm, grid < 0)
        bf = good[bf].astype(np.int32)
        rows, cols = np.divmod(blin, W)
        d = _distance_outside(lo[0] + (cols + 0.5) * px, lo[1] + (rows + 0.5) * px, tris, bf)
        nearest = _nearest(blin, d, bf, H * W)  # per pixel the nearest face, the lowest of equals (-1: none)
        take = np.flatnonzero(nearest[1] <= bleed_mm)
        inside = np.zeros(H * W, bool)
        inside[lin] = True
        grid[take] = nearest[0][take]
        lin = np.flatnonzero(grid >= 0)
        face, inside = grid[lin], inside[lin]
    rows, cols = np.divmod(lin, W)
    q = np.empty((2, len(lin)))  # pixel centres (x, y), each coordinate contiguous (per_face reads columns)
    np.multiply(cols + 0.5, px, out=q[0])
    q[0] += lo[0]
    np.multiply(rows + 0.5, px, out=q[1])
    q[1] += lo[1]
    corners = np.zeros((len(tris), 3, 3))  # per face: (x, y, 1) -> barycentric coordinates
    corners[:, :2, 1:] = np.transpose(inv, (0, 2, 1))
    corners[:, 2, 1:] = -np.einsum("fij,fj->fi", inv, tris[:, 0])
    corners[:, :, 0] = -corners[:, :, 1:].sum(axis=2)
    corners[:, 2, 0] += 1.0
    bary = per_face(face, q.T, corners)  # the third column of (x, y, 1): corners[:, 2] added as they are
    return Raster(float(lo[0]), float(lo[1]), px, (int(H), int(W)), rows.astype(np.int32), cols.astype(np.int32),
                  face.astype(np.int32), bary, inside)


def _ranges(start: np.ndarray, stop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For integer ranges [start, stop] (inclusive, possibly empty): (which range, value) of every member."""
    n = np.maximum(stop - start + 1, 0)
    which = np.repeat(np.arange(len(n)), n)
    offsets = np.cumsum(n) - n
    return which, start[which] + np.arange(int(n.sum())) - offsets[which]


def _spans(tris: np.ndarray, lo: np.ndarray, px: float, H: int, W: int, grow: float
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(N,) triangle index, row, first and last column (c0 > c1: empty) of the scanline spans of `_pixels`, in
    triangle order, then row."""
    y = tris[:, :, 1]
    r0 = np.maximum(np.ceil((y.min(axis=1) - grow - lo[1]) / px - 0.5), 0).astype(np.int64)
    r1 = np.minimum(np.floor((y.max(axis=1) + grow - lo[1]) / px - 0.5), H - 1).astype(np.int64)
    f, row = _ranges(r0, r1)
    yc = lo[1] + (row + 0.5) * px
    slack = max(grow, INSIDE_EPS * px)
    ylo, yhi = yc - slack, yc + slack
    xl, xr = np.full(len(f), np.inf), np.full(len(f), -np.inf)
    for i in range(3):  # the x-extent of each edge within the band [ylo, yhi]
        a, b = tris[f, i], tris[f, (i + 1) % 3]
        dy = b[:, 1] - a[:, 1]
        flat = np.abs(dy) < 1e-15
        sdy = np.where(flat, 1.0, dy)
        ta, tb = (ylo - a[:, 1]) / sdy, (yhi - a[:, 1]) / sdy
        t0 = np.where(flat, 0.0, np.maximum(np.minimum(ta, tb), 0.0))
        t1 = np.where(flat, 1.0, np.minimum(np.maximum(ta, tb), 1.0))
        valid = (t0 <= t1) & (~flat | ((a[:, 1] >= ylo) & (a[:, 1] <= yhi)))
        x0, x1 = a[:, 0] + t0 * (b[:, 0] - a[:, 0]), a[:, 0] + t1 * (b[:, 0] - a[:, 0])
        xl = np.where(valid, np.minimum(xl, np.minimum(x0, x1)), xl)
        xr = np.where(valid, np.maximum(xr, np.maximum(x0, x1)), xr)
    ok = xl <= xr
    f, row, xl, xr = f[ok], row[ok], xl[ok] - slack, xr[ok] + slack
    c0 = np.maximum(np.ceil((xl - lo[0]) / px - 0.5), 0).astype(np.int64)
    c1 = np.minimum(np.floor((xr - lo[0]) / px - 0.5), W - 1).astype(np.int64)
    return f, row, c0, c1


def _pixels(tris: np.ndarray, lo: np.ndarray, px: float, H: int, W: int, grow: float
            ) -> tuple[np.ndarray, np.ndarray]:
    """(N,) triangle index and row-major pixel index of every pixel centre on a triangle (grow = 0) or possibly
    within `grow` of it (a superset: the triangle's x-span over the rows within `grow`, widened by `grow`),
    by scanlines, in triangle order."""
    f, row, c0, c1 = _spans(tris, lo, px, H, W, grow)
    span, col = _ranges(c0, c1)
    return f[span], row[span] * W + col


def _free_pixels(tris: np.ndarray, lo: np.ndarray, px: float, H: int, W: int, grow: float, free: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The pairs of `_pixels(tris, ..., grow)` whose pixel is `free` ((H * W,) bool), in the same order: each
    span is cut to the runs of free pixels it crosses, so the pixels already taken are never listed."""
    f, row, c0, c1 = _spans(tris, lo, px, H, W, grow)
    first, last = row * W + c0, row * W + c1  # flat, inclusive
    edge = np.flatnonzero(np.diff(np.concatenate([[False], free, [False]]).view(np.int8)))
    run0, run1 = edge[0::2], edge[1::2] - 1  # the free runs (flat, inclusive), in order
    lo_run = np.searchsorted(run1, first)  # the first run ending at or after the span's start
    hi_run = np.searchsorted(run0, last, side="right") - 1  # the last run starting at or before its end
    span, run = _ranges(lo_run, hi_run)
    cut, lin = _ranges(np.maximum(first[span], run0[run]), np.minimum(last[span], run1[run]))
    return f[span[cut]], lin


def _distance_outside(qx: np.ndarray, qy: np.ndarray, tris: np.ndarray, which: np.ndarray) -> np.ndarray:
    """(N,) distance from points (qx, qy) outside triangles `tris[which]` (tris: (T, 3, 2)) to them: the nearest
    of their three edges. Per coordinate, with each triangle's edge vectors formed once: the same sums as on
    (N, 2) rows (a row sum of two terms is their one rounded addition)."""
    out = np.full(len(qx), np.inf)
    x, y = tris[:, :, 0], tris[:, :, 1]
    for i in range(3):
        k = (i + 1) % 3
        ex, ey = x[:, k] - x[:, i], y[:, k] - y[:, i]  # (T,) edge i -> k
        length2 = np.maximum(ex * ex + ey * ey, np.finfo(float).tiny)
        ax, ay, ex, ey = x[which, i], y[which, i], ex[which], ey[which]
        dx, dy = qx - ax, qy - ay
        t = np.clip((dx * ex + dy * ey) / length2[which], 0.0, 1.0)
        dx, dy = qx - (ax + t * ex), qy - (ay + t * ey)
        np.minimum(out, np.sqrt(dx * dx + dy * dy), out=out)
    return out


def _nearest(pixel: np.ndarray, d: np.ndarray, face: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel of a flat grid of `n`, from candidates (pixel, distance d, face): (n,) int32 the nearest
    candidate's face, the lowest face of equals (-1: no candidate), and (n,) float64 its distance (inf: none;
    NaN distances lose, as in a sort)."""
    best = np.full(n, np.inf)
    np.fmin.at(best, pixel, d)
    win = d == best[pixel]
    owner = np.full(n, np.iinfo(np.int32).max, np.int32)
    np.minimum.at(owner, pixel[win], face[win])
    owner[owner == np.iinfo(np.int32).max] = -1
    return owner, best


def points_3d(vertices: np.ndarray, faces: np.ndarray, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """(P, 3) points of a mesh at barycentric coordinates `bary` (P, 3) of faces `face` (P,)."""
    return np.einsum("pi,pij->pj", bary, np.asarray(vertices, float)[np.asarray(faces)[face]])
