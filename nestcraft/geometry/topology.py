"""Connectivity of triangle meshes: edges, welding, components, closedness, orientation and genus.

Arrays in, arrays out (`faces : (F, 3) int64` indexing a `(V, 3)` vertex array); pure numpy/scipy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from nestcraft.tolerances import TOL


def unique_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Undirected edges of a triangle mesh.

    Parameters
    ----------
    faces : (F, 3) int64

    Returns
    -------
    edges : (E, 2) int64, sorted vertex pairs in lexicographic order
    edge_of_corner : (F, 3) int64, index into `edges` of face edge (f[i], f[i+1])
    counts : (E,) int64, faces per edge
    """
    F = np.asarray(faces, dtype=np.int64)
    pairs = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    n = int(F.max()) + 1 if len(F) else 1
    keys = pairs[:, 0] * n + pairs[:, 1]
    uniq, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    edges = np.stack([uniq // n, uniq % n], axis=1)
    return edges, inverse.reshape(-1, 3), counts


def vertex_adjacency(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """(V, V) float64 symmetric 0/1 matrix: 1 where two vertices share an edge."""
    e = np.asarray(faces, np.int64)[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    A = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n_vertices, n_vertices)).tocsr()
    return ((A + A.T) > 0).astype(np.float64)


def weld(vertices: np.ndarray, faces: np.ndarray, tol: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices closer than `tol`, then drop degenerate and duplicate faces and unused vertices.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    tol : merge distance in model units; default `TOL.weld_frac` times the bounding-box diagonal. Vertices
        chained by distances up to `tol` merge into one; 0 merges exact duplicates only.

    Returns
    -------
    vertices : (V2, 3) float64, each merged cluster keeps its lowest-index vertex, in index order
    faces : (F2, 3) int64, first occurrence of each face (either winding) kept, orientation unchanged
    """
    V = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(V) == 0 or len(F) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    if tol is None:
        tol = TOL.weld_frac * float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    # exact duplicates first (a sort), then chains of near ones among the distinct points (a KD-tree)
    group, first = _group_rows(V)
    pairs = cKDTree(V[first]).query_pairs(tol, output_type="ndarray") if tol > 0 else np.zeros((0, 2), np.int64)
    if len(pairs):
        graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(first),) * 2)
        _, label = connected_components(graph, directed=False)
        lowest = np.full(label.max() + 1, len(V), dtype=np.int64)
        np.minimum.at(lowest, label, first)
        first = lowest[label]
    rep = first[group]
    F = rep[F]
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])]
    _, first = _group_rows(np.sort(F, axis=1))
    F = F[np.sort(first)]
    used, F = np.unique(F, return_inverse=True)
    return V[used], F.reshape(-1, 3).astype(np.int64)


def _group_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Equal rows of an (N, k) array: group id of each row (N,) int64 and lowest row index per group."""
    order = np.lexsort(rows.T[::-1])  # stable, so each group lists its rows in index order
    ordered = rows[order]
    starts = np.ones(len(rows), bool)
    starts[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    group = np.empty(len(rows), np.int64)
    group[order] = np.cumsum(starts) - 1
    return group, order[starts]


def face_components(faces: np.ndarray, n_vertices: int) -> tuple[int, np.ndarray]:
    """Connected components of a surface (faces sharing a vertex are connected).

    Parameters
    ----------
    faces : (F, 3) int64
    n_vertices : length of the vertex array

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
    graph = sp.coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(n_vertices, n_vertices))
    _, vertex_label = connected_components(graph, directed=False)
    face_label = vertex_label[faces[:, 0]]
    _, first, renumbered = np.unique(face_label, return_index=True, return_inverse=True)
    order = np.argsort(np.argsort(first))  # number components by their first face
    return len(first), order[renumbered.ravel()].astype(np.int64)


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
    n_used = int(np.count_nonzero(np.bincount(tail, minlength=n_vertices)))  # np.unique is 20x slower here (numpy 2.4)
    components, _ = face_components(faces, n_vertices)
    manifold = False
    if closed and oriented:
        # Around vertex a, corner (f, c) is followed by the corner at a of the face holding the twin of
        # the half-edge a -> b leaving (f, c). The cycles of this permutation are the fans at the vertices.
        twin = order[pos]
        twin_face, twin_corner = np.divmod(twin, 3)
        successor = 3 * twin_face + (twin_corner + 1) % 3
        graph = sp.coo_matrix((np.ones(3 * n_faces, np.int8), (np.arange(3 * n_faces), successor)),
                              shape=(3 * n_faces, 3 * n_faces))
        fans, _ = connected_components(graph, directed=True, connection="weak")
        manifold = fans == n_used
    n_edges = len(edge_count)
    euler = int(n_used - n_edges + n_faces)
    genus = (2 * components - euler) // 2
    return Topology(closed, oriented, bool(manifold), int(components), euler, int(genus))


def join_meshes(meshes) -> tuple[np.ndarray, np.ndarray]:
    """One mesh from several: (V, 3) float64 and (F, 3) int64 from an iterable of (vertices, faces) pairs,
    face indices shifted by the vertices before them."""
    meshes = [(np.asarray(v, np.float64), np.asarray(f, np.int64)) for v, f in meshes]
    offsets = np.cumsum([0] + [len(v) for v, _ in meshes[:-1]])
    return (np.concatenate([v for v, _ in meshes]),
            np.concatenate([f + o for (_, f), o in zip(meshes, offsets, strict=True)]))
