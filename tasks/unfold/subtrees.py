"""Partition a patch's fold tree into few connected sub-trees that each fit a box, and re-attach them.

Cutting tree edges splits a patch into sub-trees whose faces keep their places, so each stays
overlap-free. `partition` runs a bottom-up greedy (each face takes its children's open sub-trees,
smallest hull first, while the union fits; the rest are closed as patches), then merges neighbouring
patches while the union fits, over `TRIALS` seeded roots and orders: fewest patches, then the smallest
bounding rectangles, then the fewest new cuts. `reattach` then joins patches across any other shared
edge, hinging the smaller rigidly onto the larger, where the union fits and nothing overlaps exactly.

Every new cut holds a *safe tab* while partitioning: on one face's copy of the edge, with base angles
half the other face's angles there, so it lies inside the other face's old footprint (free in this
patch), and two safe tabs in one footprint are separated by its angle bisectors. Patch sizes include
them, so the final (grown) tabs can always fall back on them. Box sizes are in the piece's units.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nestcraft.net import Piece
from nestcraft.tasks.unfold.cuttree import hinge
from nestcraft.tasks.unfold.meshgraph import MeshGraph
from nestcraft.tasks.unfold.overlap import as_quads, cross_overlaps
from nestcraft.tasks.unfold.rectfit import FIT_REL, convex_hull, fit_scale, poly_area, rect_area

TRIALS = 8  # seeded partitions tried (roots and child orders); the fewest patches win


@dataclass
class TreeState:
    """A piece in a y-up frame: mesh graph, fold tree, existing tabs, per-face hulls and safe tabs.

    `reattach` moves faces (`xy`, `tab_quad`, `safe`, `face_hull`) and records the edges it joins."""

    piece: Piece
    g: MeshGraph
    flip: float  # 1.0 for a y-up input frame, -1.0 for y-down (internal y = flip * input y)
    xy: np.ndarray  # (F, 3, 2) y-up, counter-clockwise
    fold: np.ndarray  # (E,) bool
    tab_face: np.ndarray  # (T,) face owning each existing tab
    tab_quad: np.ndarray  # (T, 4, 2) y-up
    face_hull: list  # per face: hull of its corners and own tabs
    tree_edges: np.ndarray  # (K,) fold edge ids
    safe: np.ndarray  # (E, 2, 4, 2) safe tab on each side of each fold edge (NaN elsewhere)
    eps: float
    area: float  # faces + existing tabs, piece units^2
    nbrs: list = field(default_factory=list)  # per face: (neighbour, fold edge) in the tree
    tab_edge: np.ndarray = None  # (T,) edge of each existing tab
    removed: np.ndarray = None  # (T,) existing tabs dropped (their edge became a fold by `reattach`)
    joined: set = field(default_factory=set)  # cut edges `reattach` made folds
    blob_area: np.ndarray = None  # (F,) area of each face and its own tabs
    next_label: int = 1
    prefix: str = ""
    labels: dict = field(default_factory=dict)  # cut edge (sorted pair) -> label text


@dataclass
class Patch:
    """A connected sub-tree of the fold tree: its faces, the safe tabs it holds `(edge, side)`, its hull."""

    faces: list
    tabs: list
    hull: np.ndarray


def fits(hull: np.ndarray, box: tuple[float, float]) -> bool:
    """Whether a convex hull fits the box: cheap reject (area) and accept (upright) first, then exact."""
    if len(hull) >= 3 and poly_area(hull) > box[0] * box[1]:
        return False
    lo, hi = hull.min(axis=0), hull.max(axis=0)
    size = hi - lo
    if (size[0] <= box[0] and size[1] <= box[1]) or (size[0] <= box[1] and size[1] <= box[0]):
        return True
    return fit_scale(hull, box, is_hull=True)[0] >= 1.0 - FIT_REL


def _hull_area(hull: np.ndarray) -> float:
    return poly_area(hull) if len(hull) >= 3 else 0.0


def _rooted(p: TreeState, root: int) -> tuple[list[int], np.ndarray, np.ndarray]:
    """Breadth-first order, parent and parent edge of the fold tree from `root`."""
    g = p.g
    parent = np.full(g.n_faces, -1, np.int64)
    parent_edge = np.full(g.n_faces, -1, np.int64)
    seen = np.zeros(g.n_faces, bool)
    order = [root]
    seen[root] = True
    for v in order:
        for u, e in p.nbrs[v]:
            if not seen[u]:
                seen[u] = True
                parent[u], parent_edge[u] = v, e
                order.append(u)
    return order, parent, parent_edge


def _centroid(p: TreeState) -> int:
    """The face whose removal leaves the smallest largest sub-tree."""
    order, parent, _ = _rooted(p, 0)
    size = np.ones(p.g.n_faces, np.int64)
    biggest = np.zeros(p.g.n_faces, np.int64)
    for v in order[::-1]:
        if parent[v] >= 0:
            size[parent[v]] += size[v]
            biggest[parent[v]] = max(biggest[parent[v]], size[v])
    n = len(order)
    return min(order, key=lambda v: (max(biggest[v], n - size[v]), v))


def _close(p: TreeState, box: tuple[float, float], comp: Patch, kids: list, parent_edge: np.ndarray,
           merge: bool) -> tuple[Patch, list[Patch]] | None:
    """Face `comp` with its children's open sub-trees `kids [(child, patch)]`: merge each (if `merge`)
    while the union fits, close the others, each closed one's safe tab on its side if it fits there, else
    on comp's. The new comp and the closed patches, or None if a tab fits neither side."""
    g = p.g
    closed = []
    for c, oc in kids:
        merged = convex_hull(np.vstack([comp.hull, oc.hull])) if merge else None
        if merge and fits(merged, box):
            comp = Patch(comp.faces + oc.faces, comp.tabs + oc.tabs, merged)
        else:
            closed.append((c, oc))
    done = []
    for c, oc in closed:
        e = int(parent_edge[c])
        sc = 0 if g.edge_faces[e, 0] == c else 1
        hull = convex_hull(np.vstack([oc.hull, p.safe[e, sc]]))
        if fits(hull, box):
            done.append(Patch(oc.faces, oc.tabs + [(e, sc)], hull))
            continue
        hull = convex_hull(np.vstack([comp.hull, p.safe[e, 1 - sc]]))
        if not fits(hull, box):
            return None
        comp = Patch(comp.faces, comp.tabs + [(e, 1 - sc)], hull)
        done.append(oc)
    return comp, done


def greedy(p: TreeState, box: tuple[float, float], root: int, rng: np.random.Generator,
           noise: float) -> list[Patch] | None:
    """Bottom-up over the tree from `root`: each face takes its children's open sub-trees, smallest hull
    first (hull areas times `1 + noise * U(0, 1)`), while the union fits; the others are closed as
    patches (`_close`). Where a new cut's tab then fits neither side, all children are closed instead.
    None if a tab still fits neither side."""
    order, parent, parent_edge = _rooted(p, root)
    children: dict[int, list[int]] = {v: [] for v in order}
    for v in order[1:]:
        children[int(parent[v])].append(v)
    open_: dict[int, Patch] = {}
    done: list[Patch] = []
    for v in order[::-1]:
        kids = children[v]
        keys = [_hull_area(open_[c].hull) * (1.0 + noise * rng.random()) for c in kids]
        ordered = [(kids[i], open_.pop(kids[i])) for i in np.argsort(keys, kind="stable")]
        base = Patch([v], [], p.face_hull[v])
        joined = _close(p, box, base, ordered, parent_edge, True) or _close(p, box, base, ordered, parent_edge, False)
        if joined is None:
            return None
        open_[v] = joined[0]
        done += joined[1]
    return done + [open_[root]]


def _between(p: TreeState, patches: list[Patch]) -> list[tuple[int, int, int]]:
    """Tree edges `(edge, i, j)`, i < j, joining two of `patches`."""
    patch_of = np.full(p.g.n_faces, -1, np.int64)
    for i, q in enumerate(patches):
        patch_of[q.faces] = i
    ends = patch_of[p.g.edge_faces[p.tree_edges]]
    keep = (ends[:, 0] >= 0) & (ends[:, 1] >= 0) & (ends[:, 0] != ends[:, 1])
    return [(int(e), int(min(a, b)), int(max(a, b))) for e, (a, b) in zip(p.tree_edges[keep], ends[keep],
                                                                             strict=True)]


def merge(p: TreeState, patches: list[Patch], box: tuple[float, float]) -> list[Patch]:
    """Merge neighbouring patches while some union (less the tab of the cut between them) fits; each
    round takes the union with the smallest bounding rectangle."""
    limit = box[0] * box[1]
    while True:
        area = [p.blob_area[q.faces].sum() for q in patches]
        best = None
        for e, i, j in _between(p, patches):
            if area[i] + area[j] > limit:
                continue
            tabs = [t for t in patches[i].tabs + patches[j].tabs if t[0] != e]
            pts = [p.face_hull[f] for f in patches[i].faces + patches[j].faces] + [p.safe[t] for t in tabs]
            hull = convex_hull(np.vstack(pts))
            if fits(hull, box):
                key = (rect_area(hull), e)
                if best is None or key < best[0]:
                    best = (key, i, j, Patch(patches[i].faces + patches[j].faces, tabs, hull))
        if best is None:
            return patches
        _, i, j, union = best
        patches = [q for k, q in enumerate(patches) if k not in (i, j)] + [union]


def partition(p: TreeState, box: tuple[float, float], seed: int) -> list[Patch] | None:
    """The best of `TRIALS` seeded partitions: fewest patches, then smallest rectangles, fewest new cuts."""
    best, best_key = None, None
    centroid = _centroid(p)
    for trial in range(TRIALS):
        rng = np.random.default_rng([seed, trial])
        root = 0 if trial == 0 else centroid if trial == 1 else int(rng.integers(p.g.n_faces))
        found = greedy(p, box, root, rng, 0.0 if trial < 2 else 0.5)
        if found is None:
            continue
        found = merge(p, found, box)
        key = (len(found), round(sum(rect_area(q.hull) for q in found), 6), sum(len(q.tabs) for q in found))
        if best_key is None or key < best_key:
            best, best_key = found, key
    return best


# -- re-attaching patches across other shared edges ----------------------------------------------------------
def _polys(p: TreeState, q: Patch, skip: int = -1) -> np.ndarray:
    """Faces, existing tabs and safe tabs `(N, 4, 2)` of a patch, without the tabs of edge `skip`."""
    faces = np.array(q.faces, np.int64)
    tabs = np.flatnonzero(np.isin(p.tab_face, faces) & ~p.removed & (p.tab_edge != skip))
    new = [t for t in q.tabs if t[0] != skip]
    parts = [as_quads(p.xy[faces]), p.tab_quad[tabs]]
    if new:
        parts.append(p.safe[[e for e, _ in new], [s for _, s in new]])
    return np.concatenate(parts)


def _move(p: TreeState, faces: list, rot: np.ndarray, shift: np.ndarray) -> None:
    """Move faces rigidly with their tabs (existing and safe) and hulls: `p -> rot @ p + shift`."""
    faces_a = np.array(faces, np.int64)
    p.xy[faces_a] = p.xy[faces_a] @ rot.T + shift
    tabs = np.isin(p.tab_face, faces_a)
    p.tab_quad[tabs] = p.tab_quad[tabs] @ rot.T + shift
    for s in range(2):
        sides = p.tree_edges[np.isin(p.g.edge_faces[p.tree_edges, s], faces_a)]
        p.safe[sides, s] = p.safe[sides, s] @ rot.T + shift
    for f in faces:
        p.face_hull[f] = p.face_hull[f] @ rot.T + shift


def reattach(p: TreeState, patches: list[Patch], box: tuple[float, float]) -> list[Patch]:
    """Join patches across any edge they share: the smaller one is hinged rigidly onto the other along it
    (its faces keep their relative places), where the union fits and nothing overlaps exactly; the edge
    becomes a fold and loses its tab. Each round takes the join with the smallest bounding rectangle."""
    g = p.g
    limit = box[0] * box[1]
    while True:
        patch_of = np.empty(g.n_faces, np.int64)
        for i, q in enumerate(patches):
            patch_of[q.faces] = i
        ends = patch_of[g.edge_faces[g.interior]]
        edges = np.flatnonzero(g.interior)[ends[:, 0] != ends[:, 1]]
        if not len(edges):
            return patches
        size = np.array([len(q.faces) for q in patches])
        area = np.array([p.blob_area[q.faces].sum() for q in patches])
        fa, fb = g.edge_faces[edges, 0], g.edge_faces[edges, 1]
        a_first = (size[patch_of[fa]] > size[patch_of[fb]]) | (
            (size[patch_of[fa]] == size[patch_of[fb]]) & (patch_of[fa] < patch_of[fb]))
        anchor, mover = np.where(a_first, fa, fb), np.where(a_first, fb, fa)
        rot, shift = hinge(g, edges, mover, p.xy[mover], p.xy[anchor])
        options = []
        for k, e in enumerate(edges.tolist()):
            i, j = int(patch_of[anchor[k]]), int(patch_of[mover[k]])
            if area[i] + area[j] > limit:
                continue
            hull = convex_hull(np.vstack([patches[i].hull, patches[j].hull @ rot[k].T + shift[k]]))
            if fits(hull, box):
                options.append((rect_area(hull), e, k, i, j, hull))
        for _, e, k, i, j, hull in sorted(options, key=lambda o: o[:2]):
            moved = _polys(p, patches[j], e) @ rot[k].T + shift[k]
            if len(cross_overlaps(_polys(p, patches[i], e), moved, p.eps)):
                continue
            _move(p, patches[j].faces, rot[k], shift[k])
            p.removed |= p.tab_edge == e
            if not p.fold[e]:
                p.joined.add(e)
            tabs = [t for t in patches[i].tabs + patches[j].tabs if t[0] != e]
            union = Patch(patches[i].faces + patches[j].faces, tabs, hull)
            patches = [q for n, q in enumerate(patches) if n not in (i, j)] + [union]
            break
        else:
            return patches
