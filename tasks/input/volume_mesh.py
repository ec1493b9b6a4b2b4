"""Topology of the triangle surfaces that marching cubes gives: weld, components, orientation, genus.

Helpers for `tasks.volume`; pure numpy/scipy on (V, 3) / (F, 3) arrays, no mesh class.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from nestcraft.tolerances import TOL


@dataclass(frozen=True)
class Topology:
    """Topological facts of a triangle surface.

    closed: every undirected edge has exactly two faces; oriented: every directed edge occurs once and
    its twin occurs too (consistent winding); manifold: closed, oriented and one fan of faces around
    each vertex (no pinched vertices). `genus` is the total over the components, from the Euler
    characteristic chi = V - E + F = 2 * components - 2 * genus; it is only meaningful when `manifold`.
    """

    closed: bool
    oriented: bool
    manifold: bool
    components: int
    euler: int
    genus: int


def weld(vertices: np.ndarray, faces: np.ndarray, tol: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices closer than `tol`, drop degenerate and duplicate faces and unreferenced vertices.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    tol : welding distance; default `TOL.weld_frac` times the bounding-box diagonal.

    Returns
    -------
    vertices : (V', 3) float64, in order of first use by the faces (deterministic)
    faces : (F', 3) int64
    """
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    if tol is None:
        tol = TOL.weld_frac * float(np.linalg.norm(np.ptp(vertices, axis=0)))
    if tol > 0:
        # Vertices in the same tol-sized cell become the one with the lowest index. Marching cubes
        # only duplicates vertices exactly, so cell boundaries do not matter here.
        group, first = _group_rows(np.floor((vertices - vertices.min(axis=0)) / tol).astype(np.int64))
        faces = first[group][faces]
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])]
    # Duplicate faces (same vertex set, either winding) are removed keeping the first one.
    _, first_face = _group_rows(np.sort(faces, axis=1))
    faces = faces[np.sort(first_face)]
    used, new_faces = np.unique(faces.ravel(), return_inverse=True)
    return vertices[used], new_faces.reshape(-1, 3).astype(np.int64)


def _group_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Equal rows of an (N, k) int64 array: group id of each row (N,) and lowest row index per group."""
    order = np.lexsort(rows.T[::-1])  # stable, so each group lists its rows in index order
    ordered = rows[order]
    starts = np.ones(len(rows), bool)
    starts[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    group = np.empty(len(rows), np.int64)
    group[order] = np.cumsum(starts) - 1
    return group, order[starts]


def face_components(faces: np.ndarray, n_vertices: int) -> tuple[int, np.ndarray]:
    """Connected components of a surface (faces sharing a vertex are connected).

    Returns
    -------
    count : number of components that own at least one face
    labels : (F,) int64, component of each face, numbered 0.. in order of first face
    """
    faces = np.asarray(faces, np.int64)
    if len(faces) == 0:
        return 0, np.zeros(0, np.int64)
    rows = np.concatenate([faces[:, 0], faces[:, 1]])
    cols = np.concatenate([faces[:, 1], faces[:, 2]])
    graph = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(n_vertices, n_vertices))
    _, vertex_label = connected_components(graph, directed=False)
    face_label = vertex_label[faces[:, 0]]
    _, first, renumbered = np.unique(face_label, return_index=True, return_inverse=True)
    order = np.argsort(np.argsort(first))  # number components by their first face
    return len(first), order[renumbered.ravel()].astype(np.int64)


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Enclosed volume (positive for outward winding), by the divergence theorem."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def topology(faces: np.ndarray, n_vertices: int) -> Topology:
    """Closedness, orientation, vertex-manifoldness, components and genus of a surface.

    Parameters
    ----------
    faces : (F, 3) int64, indices into a vertex array of length `n_vertices` (unreferenced vertices
        are ignored).
    """
    faces = np.asarray(faces, np.int64)
    n_faces = len(faces)
    if n_faces == 0:
        return Topology(False, False, False, 0, 0, 0)
    tail = faces.ravel()  # half-edge h = 3 * face + corner goes tail -> head
    head = faces[:, [1, 2, 0]].ravel()
    undirected = np.minimum(tail, head) * n_vertices + np.maximum(tail, head)
    _, edge_count = np.unique(undirected, return_counts=True)
    closed = bool(np.all(edge_count == 2))
    key = tail * n_vertices + head
    twin_key = head * n_vertices + tail
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    oriented = bool(np.all(np.diff(sorted_key) > 0))
    pos = np.clip(np.searchsorted(sorted_key, twin_key), 0, len(key) - 1)
    oriented = oriented and bool(np.all(sorted_key[pos] == twin_key))
    n_used = len(np.unique(tail))
    components, _ = face_components(faces, n_vertices)
    manifold = False
    if closed and oriented:
        # Around vertex a, corner (f, c) is followed by the corner at a of the face holding the twin of
        # the half-edge a -> b leaving (f, c). The cycles of this permutation are the fans at the vertices.
        twin = order[pos]
        twin_face, twin_corner = np.divmod(twin, 3)
        successor = 3 * twin_face + (twin_corner + 1) % 3
        graph = coo_matrix((np.ones(3 * n_faces, np.int8), (np.arange(3 * n_faces), successor)),
                           shape=(3 * n_faces, 3 * n_faces))
        fans, _ = connected_components(graph, directed=True, connection="weak")
        manifold = fans == n_used
    n_edges = len(edge_count)
    euler = int(n_used - n_edges + n_faces)
    genus = (2 * components - euler) // 2
    return Topology(closed, oriented, bool(manifold), int(components), euler, int(genus))
