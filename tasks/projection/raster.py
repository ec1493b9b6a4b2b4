"""Faces of a patch to print pixels: each pixel centre inside a face (or within the bleed past the patch
outline) is one point on that face, given by its barycentric coordinates.

The pixel grid is aligned with the page: pixel (row, col) covers x in [x0 + col * px, x0 + (col + 1) * px),
y likewise with y down, where `px = 25.4 / dpi` mm and (x0, y0) is a multiple of `px`. A pixel centre on an
edge shared by two faces goes to the lower face index. Bleed pixels (outside every face but within
`bleed_mm` of a covered pixel) take the face of the nearest covered pixel, with that face's barycentric
coordinates extrapolated: the face's plane continues past the cut line, so the texture does too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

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
    owner = np.full((H, W), -1, np.int32)
    inv, ok = affine_inverse(tris)
    for f in np.flatnonzero(ok):
        c0, r0 = np.floor((tris[f].min(axis=0) - lo) / px - 0.5).astype(int)
        c1, r1 = np.ceil((tris[f].max(axis=0) - lo) / px - 0.5).astype(int)
        rr, cc = np.mgrid[max(r0, 0):min(r1, H - 1) + 1, max(c0, 0):min(c1, W - 1) + 1]
        q = np.stack([lo[0] + (cc.ravel() + 0.5) * px, lo[1] + (rr.ravel() + 0.5) * px], axis=1)
        l12 = (q - tris[f, 0]) @ inv[f].T
        inside = (l12 >= -INSIDE_EPS).all(axis=1) & (l12.sum(axis=1) <= 1 + INSIDE_EPS)
        r, c = rr.ravel()[inside], cc.ravel()[inside]
        free = owner[r, c] < 0
        owner[r[free], c[free]] = f
    covered = owner >= 0
    if bleed_mm > 0 and covered.any():
        dist, (ir, ic) = ndimage.distance_transform_edt(~covered, return_indices=True)
        bleed = ~covered & (dist * px <= bleed_mm)
        face_grid = np.where(bleed, owner[ir, ic], owner)
    else:
        face_grid = owner
    rows, cols = np.nonzero(face_grid >= 0)
    face = face_grid[rows, cols]
    q = np.stack([lo[0] + (cols + 0.5) * px, lo[1] + (rows + 0.5) * px], axis=1)
    bary = barycentric(q, tris[face], inv[face])
    return Raster(float(lo[0]), float(lo[1]), px, (int(H), int(W)), rows.astype(np.int32), cols.astype(np.int32),
                  face.astype(np.int32), bary, covered[rows, cols])


def points_3d(vertices: np.ndarray, faces: np.ndarray, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """(P, 3) points of a mesh at barycentric coordinates `bary` (P, 3) of faces `face` (P,)."""
    return np.einsum("pi,pij->pj", bary, np.asarray(vertices, float)[np.asarray(faces)[face]])
