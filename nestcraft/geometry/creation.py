"""Procedural meshes: the icosphere and the midpoint subdivision it is built by.

trimesh.creation.icosphere gives the same vertices and faces (tests/test_geometry.py) but numbers them in
another order; the seeded surface sampling and the decimation downstream depend on that order, so this one
is kept to keep the papermeshes and benchmarks as they are.
"""

from __future__ import annotations

import numpy as np

_GOLDEN = (1 + 5**0.5) / 2
_ICOSAHEDRON_V = np.array(
    [[-1, _GOLDEN, 0], [1, _GOLDEN, 0], [-1, -_GOLDEN, 0], [1, -_GOLDEN, 0], [0, -1, _GOLDEN], [0, 1, _GOLDEN],
     [0, -1, -_GOLDEN], [0, 1, -_GOLDEN], [_GOLDEN, 0, -1], [_GOLDEN, 0, 1], [-_GOLDEN, 0, -1], [-_GOLDEN, 0, 1]],
    float,
)
_ICOSAHEDRON_F = np.array(
    [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
     [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
     [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], np.int64
)


def icosphere(level: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere, outward, subdivided `level` times.

    Returns
    -------
    vertices : (10 * 4**level + 2, 3) float64, on the unit sphere
    faces : (20 * 4**level, 3) int64
    """
    V = _ICOSAHEDRON_V / np.linalg.norm(_ICOSAHEDRON_V, axis=1, keepdims=True)
    F = _ICOSAHEDRON_F.copy()
    for _ in range(level):
        V, F = subdivide(V, F)
        V /= np.linalg.norm(V, axis=1, keepdims=True)
    return V, F


def subdivide(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Midpoint subdivision, each face into 4; the old vertices keep their indices, edge midpoints follow.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64

    Returns
    -------
    vertices : (V + E, 3) float64
    faces : (4 F, 3) int64: the faces at corner 0 of every face, then at corner 1, at corner 2, then the middle ones
    """
    V, F = vertices, faces
    e = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    uniq, inv = np.unique(e[:, 0] * len(V) + e[:, 1], return_inverse=True)
    mid = (V[uniq // len(V)] + V[uniq % len(V)]) / 2
    m = inv.reshape(-1, 3) + len(V)
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    ab, bc, ca = m[:, 0], m[:, 1], m[:, 2]
    F = np.concatenate([np.stack(x, axis=1) for x in ([a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca])])
    return np.vstack([V, mid]), F
