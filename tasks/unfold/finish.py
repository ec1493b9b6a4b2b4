"""From a searched cut tree to pieces: full re-layout, the exact final check, tab growth, labels, folds.

Also the fallback when no single patch was found in the budget: `split_patches` cuts fold edges greedily
(each cut separating the most overlapping pairs) until every patch is overlap-free. The patches become
pieces `name.1` .. `name.n` sharing the vertices: each lists all its cut edges (those it shares with
another patch too) and the tabs its faces carry, so every cut edge has one tab among them, and
`netcheck.check_net` checks them together as the one closed papermesh they are.
"""

from __future__ import annotations

import numpy as np

from nestcraft.net import Fold, Piece, Tab
from nestcraft.tasks.unfold.cuttree import layout, patches, tree_order
from nestcraft.tasks.unfold.folds import cut_labels, fold_angles, fold_kind, label_text
from nestcraft.tasks.unfold.meshgraph import MeshGraph
from nestcraft.tasks.unfold.overlap import as_quads, overlapping_pairs
from nestcraft.tasks.unfold.tabs import LEAF, TabShaper, grow_tabs, output_polygon

GAP_MM = 50.0  # distance between patches laid side by side while checking them (no shared frame)


def layout_patches(g: MeshGraph, fold: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Faces `(F, 3, 2)` (y up) of every patch, patches side by side so they cannot interact, and the
    patch of each face `(F,)`."""
    tree = tree_order(g, fold, forest=True)
    xy = layout(g, tree)
    patch = patches(tree)
    x = 0.0
    for p in range(int(patch.max()) + 1):
        sel = patch == p
        lo, hi = xy[sel].reshape(-1, 2).min(axis=0), xy[sel].reshape(-1, 2).max(axis=0)
        xy[sel] += np.array([x - lo[0], -lo[1]])
        x += hi[0] - lo[0] + GAP_MM
    return xy, patch


def probe_tabs(g: MeshGraph, shaper: TabShaper, fold: np.ndarray, owner: np.ndarray,
               xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cut edges `(C,)`, their owner sides `(C,)` and smallest-level tabs `(C, 4, 2)` (as in the search)."""
    cut = np.flatnonzero(g.interior & ~fold)
    sides = (g.edge_faces[cut, 0] != owner[cut]).astype(np.int64)
    caps = shaper.all_caps(fold)[cut, sides]
    level = len(shaper.spec.heights_mm) - 1
    return cut, sides, shaper.quads(cut, sides, xy[g.edge_faces[cut, sides]], caps, level)


def overlaps(g: MeshGraph, xy: np.ndarray, cut: np.ndarray, tab_polys: np.ndarray, eps: float) -> np.ndarray:
    """All overlapping pairs `(K, 2)` among faces (ids 0..F-1) and tabs (ids F + index in `cut`)."""
    return overlapping_pairs(np.concatenate([as_quads(xy), tab_polys]), eps)


def split_patches(g: MeshGraph, shaper: TabShaper, fold: np.ndarray, owner: np.ndarray,
                  eps: float) -> tuple[np.ndarray, np.ndarray]:
    """Cut fold edges until all patches are overlap-free; returns the new (fold, owner).

    Each round cuts the fold edge lying on the tree paths of the most overlapping pairs (ties: lowest
    edge), its tab on the child's side. An isolated face with its tabs never overlaps, so this ends.
    """
    fold, owner = fold.copy(), owner.copy()
    nf = g.n_faces
    while True:
        xy, _ = layout_patches(g, fold)
        cut, sides, polys = probe_tabs(g, shaper, fold, owner, xy)
        pairs = overlaps(g, xy, cut, polys, eps)
        if not len(pairs):
            return fold, owner
        tree = tree_order(g, fold, forest=True)
        face = np.where(pairs < nf, pairs, g.edge_faces[cut[np.maximum(pairs - nf, 0)],
                                                         sides[np.maximum(pairs - nf, 0)]])
        votes = np.zeros(g.n_edges, np.int64)
        for a, b in face.tolist():
            while a != b:
                if tree.depth[a] < tree.depth[b]:
                    a, b = b, a
                votes[tree.parent_edge[a]] += 1
                a = int(tree.parent[a])
        e = int(np.argmax(votes))
        if votes[e] == 0:
            raise ValueError("split_patches: a face overlaps its own tabs")
        fold[e] = False
        fa, fb = g.edge_faces[e]
        owner[e] = fa if tree.parent_edge[fa] == e else fb


def finish(g: MeshGraph, shaper: TabShaper, fold: np.ndarray, owner: np.ndarray, eps: float,
           name: str) -> tuple[list[Piece], int]:
    """Pieces (one per patch) with grown tabs, labels and folds, and the final overlap count.

    The layout is recomputed from the tree, checked exactly (all face and tab pairs), tabs grown where
    they fit, and each patch moved to its own page-frame origin (y down, faces counter-clockwise as
    seen on the page).
    """
    nf = g.n_faces
    xy, patch = layout_patches(g, fold)
    cut, sides, probes = probe_tabs(g, shaper, fold, owner, xy)
    if len(overlaps(g, xy, cut, probes, eps)):
        raise ValueError("finish: the layout overlaps; split it first")
    spec = shaper.spec
    shared = shaper.all_caps(fold)
    full = shaper.all_caps(fold, share=LEAF)
    cand = []
    for lev in range(len(spec.heights_mm)):
        for flip in (0, 1):
            s = sides ^ flip
            owners_xy = xy[g.edge_faces[cut, s]]
            for caps in (full, shared):
                cand.append(shaper.quads(cut, s, owners_xy, caps[cut, s], lev, strict=True))
    cand = np.stack(cand, axis=1) if len(cut) else np.zeros((0, 0, 4, 2))
    choice = grow_tabs(as_quads(xy), probes, cand, eps)
    m = cand.shape[1]
    tab_polys = np.array([probes[i] if c == m else cand[i, c] for i, c in enumerate(choice)]).reshape(-1, 4, 2)
    tab_side = np.array([sides[i] if c == m else sides[i] ^ ((c // 2) % 2) for i, c in enumerate(choice)],
                        np.int64)
    final = len(overlaps(g, xy, cut, tab_polys, eps))
    labels = cut_labels(g, fold, patch)
    angle, convex = fold_angles(g)
    tab_face = g.edge_faces[cut, tab_side] if len(cut) else np.zeros(0, np.int64)
    pieces = []
    n_patches = int(patch.max()) + 1
    for p in range(n_patches):
        faces = np.flatnonzero(patch == p)
        pts = xy[faces].reshape(-1, 2)
        lo, hi = pts.min(axis=0), pts.max(axis=0)

        def page(q, lo=lo, hi=hi):
            return np.stack([q[..., 0] - lo[0], hi[1] - q[..., 1]], axis=-1)

        in_patch = np.zeros(nf, bool)
        in_patch[faces] = True
        edges_p = np.unique(g.face_edges[faces])
        piece_cuts = [e for e in edges_p.tolist() if g.interior[e] and not fold[e]]
        tabs = [Tab((int(g.edges[e, 0]), int(g.edges[e, 1])), output_polygon(page(tab_polys[i])),
                    label_text(labels[e]))
                for i, e in enumerate(cut.tolist()) if in_patch[tab_face[i]]]
        folds = [Fold((int(g.edges[e, 0]), int(g.edges[e, 1])), fold_kind(bool(convex[e])), float(angle[e]))
                 for e in edges_p.tolist() if fold[e]]
        pieces.append(Piece(
            name=name if n_patches == 1 else f"{name}.{p + 1}",
            page=0,
            vertices_3d=g.vertices.copy(),
            faces_3d=g.faces[faces].copy(),
            faces_2d=page(xy[faces]),
            cuts=g.edges[piece_cuts].reshape(-1, 2).copy(),
            tabs=tabs,
            folds=folds,
            edge_labels={(int(g.edges[e, 0]), int(g.edges[e, 1])): label_text(labels[e]) for e in piece_cuts},
        ))
    return pieces, final
