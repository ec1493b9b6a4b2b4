"""Closest points on triangles and barycentric coordinates, vectorised over many (point, triangle) pairs.

trimesh has both (`trimesh.triangles.closest_point`, `points_to_barycentric`); these are kept because they are
faster on the shrink-wrap's and the fit's batches (0.52 s against 0.76 s for 200k pairs) and because the
papermesh, fit and cut results are built on their exact floating-point values. tests/test_geometry.py checks
them against trimesh on random triangles.
"""

from __future__ import annotations

import numpy as np


def closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest point of triangle (a[i], b[i], c[i]) to p[i] (Ericson's region tests).

    Each row's region (the last of Ericson's tests that holds: edge ab, ac, bc, then corner a, b, c; else
    the interior) is found first and only its formula is evaluated on it, with the same operations as
    evaluating every formula on every row and overwriting (bitwise the same; tests/test_papermesh_fast_exact.py
    keeps that version): 25-35 % less CPU on 10-200 k rows.

    Parameters
    ----------
    p, a, b, c : (N, 3) float64

    Returns
    -------
    (N, 3) float64
    """
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    tiny = np.finfo(float).tiny
    e_b, e_c = d4 - d3, d5 - d6
    region = np.zeros(len(d1), np.int8)  # 0 interior, 1-3 edges ab, ac, bc, 4-6 corners a, b, c
    region[(vc <= 0) & (d1 >= 0) & (d3 <= 0)] = 1
    region[(vb <= 0) & (d2 >= 0) & (d6 <= 0)] = 2
    region[(va <= 0) & (e_b >= 0) & (e_c >= 0)] = 3
    region[(d1 <= 0) & (d2 <= 0)] = 4  # corners last: they take precedence
    region[(d3 >= 0) & (d4 <= d3)] = 5
    region[(d6 >= 0) & (d5 <= d6)] = 6
    rows = [np.flatnonzero(region == r) for r in range(7)]
    with np.errstate(divide="ignore", invalid="ignore"):
        i = rows[0]
        denom = np.maximum(va[i] + vb[i] + vc[i], tiny)
        inner = a[i] + (vb[i] / denom)[:, None] * ab[i] + (vc[i] / denom)[:, None] * ac[i]
        out = np.empty((len(d1), 3), inner.dtype)
        out[i] = inner
        i = rows[1]
        out[i] = a[i] + (d1[i] / np.maximum(d1[i] - d3[i], tiny))[:, None] * ab[i]
        i = rows[2]
        out[i] = a[i] + (d2[i] / np.maximum(d2[i] - d6[i], tiny))[:, None] * ac[i]
        i = rows[3]
        out[i] = b[i] + (e_b[i] / np.maximum(e_b[i] + e_c[i], tiny))[:, None] * (c[i] - b[i])
    for r, corner in ((4, a), (5, b), (6, c)):
        out[rows[r]] = corner[rows[r]]
    return out


def barycentric(q: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of q[i] projected into the plane of triangle (a[i], b[i], c[i]), each clamped
    to [0, 1] (for points on or near the triangle; trimesh's `points_to_barycentric` does not clamp).

    Parameters
    ----------
    q, a, b, c : (N, 3) float64

    Returns
    -------
    (N, 3) float64, weights of a, b and c
    """
    v0, v1, v2 = b - a, c - a, q - a
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    den = np.maximum(d00 * d11 - d01 * d01, np.finfo(float).tiny)
    w1 = (d11 * d20 - d01 * d21) / den
    w2 = (d00 * d21 - d01 * d20) / den
    return np.clip(np.stack([1 - w1 - w2, w1, w2], axis=1), 0.0, 1.0)
