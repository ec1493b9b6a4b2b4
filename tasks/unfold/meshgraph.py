"""Topology of a closed triangle mesh for unfolding: edges, the dual graph and each face laid flat.

The unfolder needs, per undirected edge, the two faces and the corner at which each face starts the edge,
and per face its triangle in its own plane. `mesh_graph` builds these and rejects meshes that cannot be
unfolded (open, non-manifold, degenerate, inconsistently or inward oriented, disconnected) with a
`MeshError` naming the faces or edges at fault.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from nestcraft.errors import MeshError
from nestcraft.tolerances import TOL

NEXT = np.array([1, 2, 0])
MAX_NAMED = 10  # faces or edges named in an error message (readability, not a tolerance)


@dataclass(frozen=True)
class MeshGraph:
    """Edges, dual graph and flat faces of a triangle mesh.

    edges : (E, 2) int64, sorted vertex pairs in lexicographic order.
    edge_faces : (E, 2) int64, the faces using the edge; the second is -1 on a boundary edge.
    edge_corners : (E, 2) int64, k such that the edge runs from corner k to corner k+1 of that face.
    face_edges : (F, 3) int64, edge id of side k (corner k to k+1) of each face.
    lengths : (E,) float64, 3D edge lengths, mm.
    face_local : (F, 3, 2) float64, each face in its own plane, counter-clockwise, corner 0 at the origin.
    normals : (F, 3) float64, unit outward normals.
    """

    vertices: np.ndarray
    faces: np.ndarray
    edges: np.ndarray
    edge_faces: np.ndarray
    edge_corners: np.ndarray
    face_edges: np.ndarray
    lengths: np.ndarray
    face_local: np.ndarray
    normals: np.ndarray

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    @property
    def n_edges(self) -> int:
        return len(self.edges)

    @property
    def interior(self) -> np.ndarray:
        """(E,) bool: edges with two faces (dual-graph edges)."""
        return self.edge_faces[:, 1] >= 0


def _named(items) -> str:
    items = list(items)
    more = f" ... and {len(items) - MAX_NAMED} more" if len(items) > MAX_NAMED else ""
    return ", ".join(str(i) for i in items[:MAX_NAMED]) + more


def _count_holes(boundary: np.ndarray) -> int:
    """Connected groups of boundary edges `(B, 2)` (one per hole)."""
    verts, inv = np.unique(boundary, return_inverse=True)
    inv = inv.reshape(-1, 2)
    graph = coo_matrix((np.ones(len(inv)), (inv[:, 0], inv[:, 1])), shape=(len(verts), len(verts)))
    return int(connected_components(graph, directed=False)[0])


def mesh_graph(vertices: np.ndarray, faces: np.ndarray, source: str = "mesh",
               allow_open: bool = False) -> MeshGraph:
    """Check a triangle mesh and build its unfolding topology.

    Parameters
    ----------
    vertices : (V, 3) float64, mm at print scale.
    faces : (F, 3) int64, counter-clockwise seen from outside.
    source : name used in error messages.
    allow_open : accept boundary edges (they become neither folds nor cuts).

    Raises
    ------
    MeshError
        Open (with the number of holes), non-manifold edges, degenerate faces, inconsistent or inward
        orientation, or several connected components.
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or not np.isfinite(v).all():
        raise MeshError(f"vertices must be a finite (V, 3) array, got shape {v.shape}", source)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise MeshError(f"faces must be a non-empty (F, 3) array, got shape {f.shape}", source)
    if f.min() < 0 or f.max() >= len(v):
        raise MeshError(f"faces index vertices outside 0..{len(v) - 1}", source)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cross = np.cross(b - a, c - a)
    double_area = np.linalg.norm(cross, axis=1)
    scale = float(np.ptp(v[np.unique(f)], axis=0).max())
    degenerate = np.flatnonzero((double_area <= TOL.geometric_eps * scale**2)
                                | (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0]))
    if len(degenerate):
        raise MeshError(f"{len(degenerate)} degenerate (zero-area) faces: {_named(degenerate)}", source)

    directed = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)  # side 3*face + k runs corner k -> k+1
    edges, inverse, counts = np.unique(np.sort(directed, axis=1), axis=0, return_inverse=True,
                                       return_counts=True)
    inverse = inverse.reshape(-1)
    if (counts > 2).any():
        bad = np.flatnonzero(counts > 2)
        bad_faces = np.unique(np.flatnonzero(np.isin(inverse, bad)) // 3)
        raise MeshError(f"{len(bad)} non-manifold edges (3 or more faces), edges "
                        f"{_named(tuple(map(int, e)) for e in edges[bad])}; faces {_named(bad_faces)}", source)
    order = np.argsort(inverse, kind="stable")
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    side = np.full((len(edges), 2), -1, np.int64)
    side[:, 0] = order[start]
    two = counts == 2
    side[two, 1] = order[start[two] + 1]
    same_dir = two & (directed[side[:, 0], 0] == directed[np.maximum(side[:, 1], 0), 0])
    if same_dir.any():
        bad_faces = np.unique(side[same_dir] // 3)
        raise MeshError(f"inconsistently oriented faces (an edge used twice in the same direction): "
                        f"faces {_named(bad_faces)}", source)
    boundary = np.flatnonzero(~two)
    if len(boundary) and not allow_open:
        holes = _count_holes(edges[boundary])
        raise MeshError(f"mesh is open: {holes} hole{'s' if holes != 1 else ''} "
                        f"({len(boundary)} boundary edges); close it or pass allow_open=True", source)
    edge_faces = np.where(side >= 0, side // 3, -1)
    edge_corners = np.where(side >= 0, side % 3, -1)
    face_edges = np.empty(3 * len(f), np.int64)
    face_edges[side[side >= 0]] = np.nonzero(side >= 0)[0]
    face_edges = face_edges.reshape(-1, 3)

    ints = np.flatnonzero(two)
    dual = coo_matrix((np.ones(len(ints)), (edge_faces[ints, 0], edge_faces[ints, 1])), shape=(len(f), len(f)))
    n_comp, comp = connected_components(dual, directed=False)
    if n_comp > 1:
        raise MeshError(f"mesh has {n_comp} connected components (face counts "
                        f"{sorted(np.bincount(comp).tolist())}); unfold each separately", source)
    if not len(boundary):
        volume = float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)
        if volume <= 0:
            raise MeshError(f"faces are oriented inward (signed volume {volume:.6g} mm^3); flip them", source)

    lengths = np.linalg.norm(v[edges[:, 1]] - v[edges[:, 0]], axis=1)
    e01, e02 = b - a, c - a
    l01 = np.linalg.norm(e01, axis=1)
    local = np.zeros((len(f), 3, 2))
    local[:, 1, 0] = l01
    local[:, 2, 0] = np.einsum("ij,ij->i", e02, e01) / l01
    local[:, 2, 1] = double_area / l01
    return MeshGraph(v, f, edges.astype(np.int64), edge_faces, edge_corners, face_edges, lengths, local,
                     cross / double_area[:, None])
