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
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = np.maximum(va + vb + vc, tiny)
        out = a + (vb / denom)[:, None] * ab + (vc / denom)[:, None] * ac  # interior
        # edges
        w_ab = d1 / np.maximum(d1 - d3, tiny)
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        out[m] = a[m] + w_ab[m, None] * ab[m]
        w_ac = d2 / np.maximum(d2 - d6, tiny)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        out[m] = a[m] + w_ac[m, None] * ac[m]
        w_bc = (d4 - d3) / np.maximum((d4 - d3) + (d5 - d6), tiny)
        m = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        out[m] = b[m] + w_bc[m, None] * (c[m] - b[m])
    # vertices last: they take precedence
    m = (d1 <= 0) & (d2 <= 0)
    out[m] = a[m]
    m = (d3 >= 0) & (d4 <= d3)
    out[m] = b[m]
    m = (d6 >= 0) & (d5 <= d6)
    out[m] = c[m]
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
