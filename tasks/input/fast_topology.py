"""`topology` of nestcraft.geometry.topology without its one slow line, for the closing loop of `volume_surface`.

Why: numpy 2.4's `np.unique` of a plain int array takes a hash path that costs 0.5 CPU s on the 1.1 M
half-edge tails of Colin27's head (the sort-based forms and `np.bincount` take a few ms); `topology` counts
the referenced vertices that way, once per closing try. This copy counts them with `np.bincount` and is
otherwise the same code, so it returns the same `Topology` (tested against it). Proposed for
nestcraft/geometry/topology.py (not this module's to edit): `n_used = int(np.count_nonzero(np.bincount(tail,
minlength=n_vertices)))` in place of `len(np.unique(tail))`; then this module can go.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from nestcraft.geometry.topology import Topology, face_components


def topology(faces: np.ndarray, n_vertices: int) -> Topology:
    """Closedness, orientation, vertex-manifoldness, components and genus of a surface (as
    `nestcraft.geometry.topology.topology`). faces : (F, 3) int64 indexing `n_vertices` vertices."""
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
    n_used = int(np.count_nonzero(np.bincount(tail, minlength=n_vertices)))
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
