"""Exact overlap tests between small convex 2D polygons (faces and tabs of a patch).

Every polygon is stored as four counter-clockwise corners, `(N, 4, 2)`: a triangle repeats its first
corner, a pointed tab its apex. Two convex polygons overlap when no side normal of either separates
them (the separating-axis theorem); the *depth* of a pair is the smallest overlap of their projections
over those normals. If the depth is at most `touch_depth`, the intersection lies in a strip that thin,
so its area is at most `TOL.overlap_area_mm2`: the pair only touches (shared edges and corners). A
larger depth means the interiors really intersect, so no overlap is ever hidden by the tolerance.

Each polygon carries a *frame*: its unit side normals `(N, 4, 2)`, and per normal the lowest projection
of its corners (offset, `(N, 4)`) and the projection's width (`(N, 4)`), so it projects onto normal k
as `[offset_k, offset_k + width_k]`. Widths do not change under rigid motions, so moved polygons only
rotate normals and shift offsets. The broad phase hashes boxes into a uniform grid. Reductions over
the 4 corners are written out, which is several times faster in numpy than reducing a length-4 axis.
"""

from __future__ import annotations

import numpy as np

from nestcraft.tolerances import TOL


class Frames:
    """Side normals `(N, 4, 2)`, offsets `(N, 4)` and widths `(N, 4)` of polygons (see module doc),
    packed in one `(N, 16)` array so that selecting polygons is a single gather."""

    def __init__(self, data: np.ndarray):
        self.data = data

    @classmethod
    def of(cls, normals: np.ndarray, offsets: np.ndarray, widths: np.ndarray) -> Frames:
        return cls(np.concatenate([normals.reshape(-1, 8), offsets, widths], axis=1))

    @property
    def normals(self) -> np.ndarray:
        return self.data[:, :8].reshape(-1, 4, 2)

    @property
    def offsets(self) -> np.ndarray:
        return self.data[:, 8:12]

    @property
    def widths(self) -> np.ndarray:
        return self.data[:, 12:]

    def __len__(self) -> int:
        return len(self.data)

    def __getitem__(self, idx) -> Frames:
        return Frames(self.data[idx])

    def __setitem__(self, idx, other: Frames) -> None:
        self.data[idx] = other.data

    def moved(self, rot: np.ndarray, shift: np.ndarray) -> Frames:
        """Frames after `p -> rot @ p + shift`, per polygon: `rot (N, 2, 2)`, `shift (N, 2)`."""
        n = np.einsum("nij,nkj->nki", rot, self.normals)
        offsets = self.offsets + n[..., 0] * shift[:, None, 0] + n[..., 1] * shift[:, None, 1]
        return Frames.of(n, offsets, self.widths)

    @staticmethod
    def concat(parts: list[Frames]) -> Frames:
        return Frames(np.concatenate([p.data for p in parts]))


def as_quads(triangles: np.ndarray) -> np.ndarray:
    """`(N, 3, 2)` triangles to `(N, 4, 2)` polygons (first corner repeated)."""
    return np.concatenate([triangles, triangles[:, :1]], axis=1)


def _max4(x: np.ndarray) -> np.ndarray:
    return np.maximum(np.maximum(x[..., 0], x[..., 1]), np.maximum(x[..., 2], x[..., 3]))


def _min4(x: np.ndarray) -> np.ndarray:
    return np.minimum(np.minimum(x[..., 0], x[..., 1]), np.minimum(x[..., 2], x[..., 3]))


def frames(polygons: np.ndarray) -> Frames:
    """Frames of polygons `(N, 4, 2)`; a zero-length side reuses side 0's normal.

    Offsets and widths come from the actual projections, so the separating-axis test stays exact for
    any set of axes containing all side normals.
    """
    side = np.roll(polygons, -1, axis=1) - polygons
    n = np.stack([-side[..., 1], side[..., 0]], axis=-1)
    length = np.sqrt(n[..., 0] ** 2 + n[..., 1] ** 2)
    short = length <= 0.0
    n = np.where(short[..., None], n[:, :1], n)
    length = np.where(short, length[:, :1], length)
    n = n / np.where(length > 0, length, 1.0)[..., None]
    proj = n[:, :, None, 0] * polygons[:, None, :, 0] + n[:, :, None, 1] * polygons[:, None, :, 1]
    offsets = _min4(proj)  # the true interval, so that any axis (even a near-degenerate side's) is exact
    return Frames.of(n, offsets, _max4(proj) - offsets)


def touch_depth(polygons: np.ndarray, tol=TOL) -> float:
    """Largest separating-axis depth whose intersection area is provably below `tol.overlap_area_mm2`.

    The intersection of a pair lies within a strip of width `depth` across a polygon of diameter at most
    `D`, so its area is at most `depth * D`.
    """
    d = np.linalg.norm(polygons[:, :, None, :] - polygons[:, None, :, :], axis=3).max() if len(polygons) else 1.0
    return tol.overlap_area_mm2 / max(float(d), 1.0)


def boxes(polygons: np.ndarray) -> np.ndarray:
    """Axis-aligned boxes `(N, 4)`: xmin, ymin, xmax, ymax."""
    x, y = polygons[..., 0], polygons[..., 1]
    return np.stack([_min4(x), _min4(y), _max4(x), _max4(y)], axis=1)


def depths(pa: np.ndarray, fa: Frames, pb: np.ndarray, fb: Frames) -> np.ndarray:
    """Separating-axis depth `(P,)` of polygon pairs `pa, pb (P, 4, 2)` with their frames.

    The smallest projection overlap over the 8 side normals; negative when separated.
    """
    def half(f: Frames, q: np.ndarray) -> np.ndarray:
        n = f.normals
        pr = n[:, :, None, 0] * q[:, None, :, 0] + n[:, :, None, 1] * q[:, None, :, 1]
        return np.minimum(f.offsets + f.widths, _max4(pr)) - np.maximum(f.offsets, _min4(pr))

    return _min4(np.minimum(half(fa, pb), half(fb, pa)))


def _expand(starts: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All (i, j) with starts[i] <= j < ends[i], as two index arrays."""
    counts = np.maximum(ends - starts, 0)
    total = int(counts.sum())
    rows = np.repeat(np.arange(len(starts)), counts)
    offset = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    return rows, np.repeat(starts, counts) + offset


def _cell_size(*bbs: np.ndarray) -> float:
    """Grid cell edge: twice the median box size (so most boxes fall in 1 to 4 cells)."""
    sizes = np.concatenate([np.maximum(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]) for b in bbs])
    return max(2.0 * float(np.median(sizes)), 1e-9)


def _cells(bb: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Grid cells covered by each box: `(key, box index)` arrays, one entry per (cell, box)."""
    i0, j0 = np.floor(bb[:, 0] / cell).astype(np.int64), np.floor(bb[:, 1] / cell).astype(np.int64)
    nx = np.floor(bb[:, 2] / cell).astype(np.int64) - i0 + 1
    ny = np.floor(bb[:, 3] / cell).astype(np.int64) - j0 + 1
    box, k = _expand(np.zeros(len(bb), np.int64), nx * ny)
    ci, cj = i0[box] + k % nx[box], j0[box] + k // nx[box]
    return ci * _KEY + cj, box


_KEY = np.int64(1) << 32  # cell key = column * _KEY + row (rows and columns stay far below 2**31)


def cross_candidates(bb_a: np.ndarray, bb_b: np.ndarray, cell: float | None = None) -> np.ndarray:
    """Pairs `(K, 2)` (index in a, index in b) of intersecting boxes, through a uniform grid.

    A pair is reported once, in the cell holding the lower-left corner of the boxes' intersection.
    """
    if not len(bb_a) or not len(bb_b):
        return np.zeros((0, 2), np.int64)
    cell = _cell_size(bb_a, bb_b) if cell is None else cell
    ka, ia = _cells(bb_a, cell)
    kb, ib = _cells(bb_b, cell)
    order = np.argsort(kb, kind="stable")
    kb, ib = kb[order], ib[order]
    r, j = _expand(np.searchsorted(kb, ka, side="left"), np.searchsorted(kb, ka, side="right"))
    a, b, key = ia[r], ib[j], ka[r]
    x0 = np.maximum(bb_a[a, 0], bb_b[b, 0])
    y0 = np.maximum(bb_a[a, 1], bb_b[b, 1])
    keep = ((x0 <= np.minimum(bb_a[a, 2], bb_b[b, 2])) & (y0 <= np.minimum(bb_a[a, 3], bb_b[b, 3]))
            & (key == np.floor(x0 / cell).astype(np.int64) * _KEY + np.floor(y0 / cell).astype(np.int64)))
    return np.stack([a[keep], b[keep]], axis=1)


def self_candidates(bb: np.ndarray) -> np.ndarray:
    """Pairs `(K, 2)` (i < j) of boxes `(N, 4)` that intersect."""
    pairs = cross_candidates(bb, bb)
    return pairs[pairs[:, 0] < pairs[:, 1]]


def overlapping_pairs(polygons: np.ndarray, eps: float, fr: Frames | None = None) -> np.ndarray:
    """All overlapping pairs `(K, 2)` (i < j, sorted) among `polygons (N, 4, 2)` at touch depth `eps`."""
    cand = self_candidates(boxes(polygons))
    if not len(cand):
        return cand
    fr = frames(polygons) if fr is None else fr
    i, j = cand[:, 0], cand[:, 1]
    out = cand[depths(polygons[i], fr[i], polygons[j], fr[j]) > eps]
    return out[np.lexsort((out[:, 1], out[:, 0]))]


def cross_overlaps(pa: np.ndarray, pb: np.ndarray, eps: float, bb_a=None, bb_b=None,
                   fa: Frames | None = None, fb: Frames | None = None) -> np.ndarray:
    """Overlapping pairs `(K, 2)` (index in a, index in b) between two polygon sets `(N, 4, 2)`."""
    cand = cross_candidates(boxes(pa) if bb_a is None else bb_a, boxes(pb) if bb_b is None else bb_b)
    if not len(cand):
        return cand
    i, j = cand[:, 0], cand[:, 1]
    fa = frames(pa[i]) if fa is None else fa[i]
    fb = frames(pb[j]) if fb is None else fb[j]
    return cand[depths(pa[i], fa, pb[j], fb) > eps]
