"""Leaves of the cut tree where no tab fits, and a topological pass that removes them.

Where only one cut edge meets a vertex (a leaf of the cut tree), the edge's two 2D copies enclose a slit
as wide as the vertex's angle deficit; on a smooth surface that slit is too thin for any tab (see
`tabs.leaf_fit`). Such *bad leaves* can only be removed by changing the tree, so they are avoided from
the start: `repair_leaves` swaps edges (cut a fold edge at the leaf, fold a cut edge on the cycle this
closes) until no swap lowers their number, and the search rejects moves that create new ones.
"""

from __future__ import annotations

import numpy as np

from nestcraft.tasks.unfold.cuttree import tree_order
from nestcraft.tasks.unfold.meshgraph import MeshGraph


class LeafCounter:
    """Cut degrees of the vertices and the bad leaves they imply, for one mesh and `fit (E, 2)`."""

    def __init__(self, g: MeshGraph, fit: np.ndarray):
        self.g, self.fit = g, fit
        order = np.argsort(g.edges.reshape(-1), kind="stable")
        counts = np.bincount(g.edges.reshape(-1), minlength=len(g.vertices))
        self.vertex_edges = [a.tolist() for a in np.split(order // 2, np.cumsum(counts)[:-1])]
        self.edges = g.edges.tolist()
        self.fit_l = fit.tolist()
        self.interior = g.interior.tolist()

    def degrees(self, fold: np.ndarray) -> np.ndarray:
        """Cut edges at each vertex `(V,)` (mesh-boundary edges count as cut)."""
        return np.bincount(self.g.edges[~fold].reshape(-1), minlength=len(self.g.vertices))

    def bad(self, v: int, deg, fold, toggled: tuple[int, ...] = ()) -> bool:
        """Whether v is a bad leaf; `deg` and `fold` may be read with `toggled` edges flipped."""
        if deg != 1:
            return False
        for e in self.vertex_edges[v]:
            if (not fold[e]) != (e in toggled):
                return not self.fit_l[e][0 if self.edges[e][0] == v else 1]
        return False

    def delta(self, deg: np.ndarray, fold: np.ndarray, e_out: int, e_in: int) -> int:
        """Change in the number of bad leaves when fold edge e_out is cut and cut edge e_in folded."""
        change = 0
        verts = set(self.edges[e_out]) | set(self.edges[e_in])
        for v in verts:
            d = int(deg[v]) + (v in self.edges[e_out]) - (v in self.edges[e_in])
            change += self.bad(v, d, fold, (e_out, e_in)) - self.bad(v, int(deg[v]), fold)
        return change

    def bad_list(self, deg: np.ndarray, fold: np.ndarray) -> list[int]:
        """The bad leaves, in vertex order."""
        return [v for v in np.flatnonzero(deg == 1).tolist() if self.bad(v, 1, fold)]

    def count(self, fold: np.ndarray) -> int:
        return len(self.bad_list(self.degrees(fold), fold))


def repair_leaves(g: MeshGraph, fold: np.ndarray, counter: LeafCounter, rng: np.random.Generator,
                  max_rounds: int = 200) -> np.ndarray:
    """Fewer bad leaves by edge swaps at each of them; returns a new `fold (E,) bool` (still spanning).

    Each round visits the bad leaves in random order and applies, per leaf, the swap that lowers their
    number most; when no swap lowers it, a random swap that keeps it moves the leaf on (a random walk
    that ends where two bad leaves meet or one reaches a vertex that fits it).
    """
    fold = fold.copy()
    for _ in range(max_rounds):
        deg = counter.degrees(fold)
        bad = [v for v, d in enumerate(deg.tolist()) if d == 1 and counter.bad(v, 1, fold)]
        if not bad:
            break
        tree = tree_order(g, fold)
        for v in rng.permutation(bad).tolist():
            deg = counter.degrees(fold)
            if not counter.bad(v, int(deg[v]), fold):
                continue
            swap = _best_swap(g, fold, counter, deg, tree, v, rng)
            if swap is not None:
                fold[swap[0]], fold[swap[1]] = False, True
                tree = tree_order(g, fold)
    return fold


def _best_swap(g, fold, counter, deg, tree, v, rng):
    """The swap at bad leaf v that lowers the bad-leaf count most (random among the best; None if all
    would raise it)."""
    cut = np.flatnonzero(~fold & g.interior)
    ta, tb = tree.tin[g.edge_faces[cut, 0]], tree.tin[g.edge_faces[cut, 1]]
    options, best_key = [], 1
    for e_out in counter.vertex_edges[v]:
        if not fold[e_out]:
            continue
        fa, fb = g.edge_faces[e_out]
        child = fa if tree.parent_edge[fa] == e_out else fb
        lo, hi = tree.tin[child], tree.tin[child] + tree.size[child]
        for e_in in cut[((ta >= lo) & (ta < hi)) != ((tb >= lo) & (tb < hi))].tolist():
            key = counter.delta(deg, fold, e_out, e_in)
            if key < best_key:
                options, best_key = [], key
            if key == best_key:
                options.append((e_out, e_in))
    if not options or best_key > 0:
        return None
    return options[int(rng.integers(len(options)))]
