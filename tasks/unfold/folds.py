"""Folds and edge labels of an unfolding: dihedral angles, mountain/valley, boundary-ordered cut labels.

Seen from the printed front (the outside of the model), a convex edge is a mountain fold and a concave
one a valley; the fold angle is the angle between the two face normals (0 = flat). Cut edges are numbered
1, 2, ... in the order they are first met walking each patch boundary counter-clockwise from its lowest
face, so neighbouring cuts get neighbouring numbers; a tab and the edge it glues to share the number.
"""

from __future__ import annotations

import numpy as np

from nestcraft.tasks.unfold.meshgraph import MeshGraph


def fold_angles(g: MeshGraph) -> tuple[np.ndarray, np.ndarray]:
    """Fold angle and convexity of every edge.

    Returns
    -------
    angle_deg : (E,) float64, angle between the face normals in degrees (NaN on boundary edges).
    convex : (E,) bool, True when the edge is convex (a mountain fold seen from outside).
    """
    ok = g.interior
    fa, fb = g.edge_faces[ok, 0], g.edge_faces[ok, 1]
    angle = np.full(g.n_edges, np.nan)
    cosine = np.clip(np.einsum("ij,ij->i", g.normals[fa], g.normals[fb]), -1.0, 1.0)
    angle[ok] = np.degrees(np.arccos(cosine))
    apex_b = g.vertices[g.faces[fb, (g.edge_corners[ok, 1] + 2) % 3]]
    convex = np.zeros(g.n_edges, bool)
    convex[ok] = np.einsum("ij,ij->i", g.normals[fa], apex_b - g.vertices[g.edges[ok, 0]]) <= 0
    return angle, convex


def fold_kind(convex: bool) -> str:
    """'mountain' for a convex edge, 'valley' for a concave one (seen from the printed outside)."""
    return "mountain" if convex else "valley"


def boundary_loop(g: MeshGraph, fold: np.ndarray, start: tuple[int, int]) -> list[tuple[int, int]]:
    """The boundary of the patch containing side `start = (face, k)`, counter-clockwise.

    Parameters
    ----------
    fold : (E,) bool, uncut edges (inside the patch).
    start : a side of a face whose edge is not a fold.

    Returns
    -------
    The sides `(face, k)` (corner k to k+1) along the boundary, starting with `start`.
    """
    loop = [start]
    f, k = start
    while True:
        f, k = f, (k + 1) % 3
        while fold[g.face_edges[f, k]]:  # pivot around the corner through folds to the next open side
            e = g.face_edges[f, k]
            j = 1 if g.edge_faces[e, 0] == f else 0
            f, k = int(g.edge_faces[e, j]), (int(g.edge_corners[e, j]) + 1) % 3
        if (f, k) == start:
            return loop
        loop.append((f, k))


def cut_labels(g: MeshGraph, fold: np.ndarray, patch_of_face: np.ndarray) -> np.ndarray:
    """Label numbers `(E,)` int64 of cut edges (1, 2, ...), 0 on folds and mesh-boundary edges.

    Patches are visited in the order of their lowest boundary face; each boundary is walked from that
    face's first open side, and an edge takes the next number when it is first met.
    """
    labels = np.zeros(g.n_edges, np.int64)
    nxt = 1
    patch = np.asarray(patch_of_face)
    has_open = np.flatnonzero(~fold[g.face_edges].all(axis=1))  # faces on a patch boundary
    first = np.unique(patch[has_open], return_index=True)[1]
    for f0 in np.sort(has_open[first]):
        k0 = next(k for k in range(3) if not fold[g.face_edges[f0, k]])
        for f, k in boundary_loop(g, fold, (int(f0), k0)):
            e = g.face_edges[f, k]
            if g.interior[e] and labels[e] == 0:
                labels[e] = nxt
                nxt += 1
    return labels


def label_text(number: int, prefix: str = "") -> str:
    """Printed label of a cut edge: the piece prefix (added by the caller) and the raw number."""
    return f"{prefix}{int(number)}"
