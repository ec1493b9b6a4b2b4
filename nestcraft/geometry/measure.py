"""Per-face measures of triangle meshes: cross products, normals, areas, edge lengths, angles, volume.

Arrays in, arrays out: `vertices : (V, 3) float64`, `faces : (F, 3) int64`, float64 results. The same
figures as trimesh's `area_faces`, `face_normals`, `face_angles` and `volume` (tested in
tests/test_geometry.py), without building a mesh object (these run inside the repair loops).
"""

from __future__ import annotations

import numpy as np


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis, the same arithmetic as `np.cross` (whose axis handling dominates its
    cost on small arrays).

    Parameters
    ----------
    a, b : (..., 3) float64

    Returns
    -------
    (..., 3) float64
    """
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def triangles(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3, 3) float64: the corners of every face."""
    return np.asarray(vertices, np.float64)[np.asarray(faces, np.int64)]


def face_cross(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) float64: (b - a) x (c - a) of every face (a, b, c): twice the area times the unit normal."""
    tri = triangles(vertices, faces)
    return cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) float64: area of each triangle."""
    return 0.5 * np.linalg.norm(face_cross(vertices, faces), axis=1)


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) float64 unit normals by the right-hand rule (zero for degenerate faces)."""
    n = face_cross(vertices, faces)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)


def edge_lengths(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) float64: length of edge (f[i], f[i+1]) of every face."""
    tri = triangles(vertices, faces)
    return np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2)


def triangle_angles(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) float64: interior angle in radians at each corner (NaN at a corner with a zero-length edge)."""
    tri = triangles(vertices, faces)
    a = tri[:, [1, 2, 0]] - tri  # corner i -> next corner
    b = tri[:, [2, 0, 1]] - tri  # corner i -> previous corner
    sine = np.linalg.norm(cross(a, b), axis=2)
    dot = np.einsum("fij,fij->fi", a, b)
    with np.errstate(invalid="ignore"):
        ang = np.arctan2(sine, dot)
    degenerate = (np.linalg.norm(a, axis=2) == 0) | (np.linalg.norm(b, axis=2) == 0)
    return np.where(degenerate, np.nan, ang)


def face_volumes(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) float64: six times the signed volume of the tetrahedron (origin, a, b, c) of each face."""
    tri = triangles(vertices, faces)
    return np.einsum("ij,ij->i", tri[:, 0], cross(tri[:, 1], tri[:, 2]))


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Enclosed volume of a closed surface by the divergence theorem: positive when the faces wind outward."""
    return float(face_volumes(vertices, faces).sum() / 6.0)
