"""Spanning trees of the dual graph and the flat layout of a patch along one.

A cut tree is stored as `fold : (E,) bool`, the uncut edges; they form a spanning tree of the faces
(the dual graph), and every other interior edge is cut. `tree_order` roots the tree at face 0 and gives
the preorder with parents and subtree sizes, so a subtree is a contiguous run of the preorder.
`layout` unfolds the faces along the tree: each child is hinged onto its parent across their shared edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nestcraft.tasks.unfold.meshgraph import MeshGraph


@dataclass(frozen=True)
class TreeOrder:
    """A rooted fold tree: `order (F,)` preorder, `tin (F,)` position in it, `size (F,)` subtree sizes,
    `parent (F,)` (-1 at the root), `parent_edge (F,)` and `depth (F,)`."""

    order: np.ndarray
    tin: np.ndarray
    size: np.ndarray
    parent: np.ndarray
    parent_edge: np.ndarray
    depth: np.ndarray


def kruskal(g: MeshGraph, weights: np.ndarray) -> np.ndarray:
    """Minimum spanning tree of the dual graph by edge weight `(E,)`; returns `fold (E,) bool`.

    Ties are broken by edge index (stable sort), so the tree is deterministic.
    """
    parent = list(range(g.n_faces))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    fold = np.zeros(g.n_edges, bool)
    candidates = np.flatnonzero(g.interior)
    ef = g.edge_faces.tolist()
    for e in candidates[np.argsort(weights[candidates], kind="stable")].tolist():
        ra, rb = find(ef[e][0]), find(ef[e][1])
        if ra != rb:
            parent[ra] = rb
            fold[e] = True
    return fold


def tree_order(g: MeshGraph, fold: np.ndarray, root: int = 0, forest: bool = False) -> TreeOrder:
    """Root the fold tree at `root` (iterative depth-first search, neighbours in side order).

    With `forest`, the folds may form several trees (patches); each is rooted at its lowest face and
    laid out after the previous one in the preorder. Otherwise they must span the faces.
    """
    n = g.n_faces
    fe = g.face_edges.tolist()
    ef = g.edge_faces.tolist()
    fold_l = fold.tolist()
    parent = [-1] * n
    parent_edge = [-1] * n
    depth = [0] * n
    order: list[int] = []
    seen = [False] * n
    for start in [root] + (list(range(n)) if forest else []):
        if seen[start]:
            continue
        seen[start] = True
        stack = [start]
        while stack:
            f = stack.pop()
            order.append(f)
            for e in reversed(fe[f]):
                if fold_l[e]:
                    a, b = ef[e]
                    h = b if a == f else a
                    if not seen[h]:
                        seen[h] = True
                        parent[h], parent_edge[h], depth[h] = f, e, depth[f] + 1
                        stack.append(h)
    if len(order) != n:
        raise ValueError(f"fold edges do not span the faces ({len(order)} of {n} reached)")
    order_a = np.array(order, np.int64)
    tin = np.empty(n, np.int64)
    tin[order_a] = np.arange(n)
    size = np.ones(n, np.int64)
    for f in order[::-1]:  # children before parents
        if parent[f] >= 0:
            size[parent[f]] += size[f]
    return TreeOrder(order_a, tin, size, np.array(parent, np.int64), np.array(parent_edge, np.int64),
                     np.array(depth, np.int64))


def patches(tree: TreeOrder) -> np.ndarray:
    """Patch index `(F,)` of every face (patches numbered by their roots' preorder position)."""
    roots = tree.order[tree.parent[tree.order] < 0]
    patch_of_root = np.full(len(tree.order), -1, np.int64)
    patch_of_root[roots] = np.arange(len(roots))
    out = np.empty(len(tree.order), np.int64)
    for f in tree.order.tolist():  # parents come first in preorder
        p = tree.parent[f]
        out[f] = patch_of_root[f] if p < 0 else out[p]
    return out


def hinge(g: MeshGraph, e: np.ndarray, moving: np.ndarray, moving_xy: np.ndarray,
          anchor_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid motions `(N, 2, 2)` rotations and `(N, 2)` shifts that hinge faces onto their neighbours.

    Face `moving[i]`, currently at `moving_xy[i] (3, 2)`, is moved so that its copy of edge `e[i]`
    lands on the anchor face's copy (`anchor_xy[i] (3, 2)`); the faces then lie on opposite sides of the
    edge since both wind counter-clockwise and use the edge in opposite directions.
    """
    j = (g.edge_faces[e, 0] != moving).astype(np.int64)  # which side of the edge the moving face is
    km = g.edge_corners[e, j]
    ka = g.edge_corners[e, 1 - j]
    idx = np.arange(len(e))
    s0, s1 = moving_xy[idx, km], moving_xy[idx, (km + 1) % 3]
    d0, d1 = anchor_xy[idx, (ka + 1) % 3], anchor_xy[idx, ka]
    ds, dd = s1 - s0, d1 - d0
    norm = np.linalg.norm(ds, axis=1) * np.linalg.norm(dd, axis=1)
    c = (ds[:, 0] * dd[:, 0] + ds[:, 1] * dd[:, 1]) / norm
    s = (ds[:, 0] * dd[:, 1] - ds[:, 1] * dd[:, 0]) / norm
    rot = np.stack([np.stack([c, -s], axis=1), np.stack([s, c], axis=1)], axis=1)
    shift = 0.5 * (d0 + d1) - np.einsum("nij,nj->ni", rot, 0.5 * (s0 + s1))
    return rot, shift


def layout(g: MeshGraph, tree: TreeOrder) -> np.ndarray:
    """Face corners `(F, 3, 2)` unfolded along the tree, the root at its local frame (y up, CCW)."""
    xy = g.face_local.copy()
    levels = np.argsort(tree.depth, kind="stable")
    bounds = np.searchsorted(tree.depth[levels], np.arange(1, tree.depth.max() + 2))
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        child = levels[lo:hi]
        rot, shift = hinge(g, tree.parent_edge[child], child, g.face_local[child], xy[tree.parent[child]])
        xy[child] = np.einsum("nij,nvj->nvi", rot, g.face_local[child]) + shift[:, None, :]
    return xy
