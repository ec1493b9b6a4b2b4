"""Tabu search over cut trees until the patch (faces and smallest tabs) is overlap-free.

The state is a fold tree, the flat layout along it, and for each cut edge the face carrying its tab
(drawn at the smallest tab level during the search, shaped to its corner wedges). The energy is the
number of overlapping pairs among all faces and tabs. Moves act near sampled overlapping pairs:

- *tree move*: remove a fold edge on the tree path between the two faces (preferring edges that move
  few faces, and at most `max_moved_frac` of them where the path allows) and reconnect the two
  subtrees through a cut edge joining them. One side moves rigidly
  (the smaller one), so only pairs across the two sides and the tabs whose corner wedges change are
  re-tested (`unfold_moves`).
- *tab flip*: move a tab to the other 2D copy of its cut edge.

Each iteration evaluates a sampled neighbourhood in one vectorised batch and applies its best move,
even when it is worse (tabu search: edges changed recently are tabu for a few iterations). A move is
scored by its change in overlapping pairs plus `block_weight` per *blocked* tab (a cut edge whose tab
fits its corner wedges on neither side, a topological defect that only a tree change removes);
reconnections that would make a bad leaf of the cut tree are proposed last. A best move much worse
than the current state widens the neighbourhood first; after `patience` iterations without a new best
the search returns to the best state (walking its bad leaves away topologically if it has blocked
tabs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nestcraft.tasks.unfold.cuttree import TreeOrder, layout, tree_order
from nestcraft.tasks.unfold.leaves import LeafCounter, repair_leaves
from nestcraft.tasks.unfold.meshgraph import MeshGraph
from nestcraft.tasks.unfold.moves import Batch, evaluate_moves
from nestcraft.tasks.unfold.overlap import as_quads, boxes, frames, overlapping_pairs
from nestcraft.tasks.unfold.tabs import TabShaper


@dataclass(frozen=True)
class SearchParams:
    """Neighbourhood sampled per iteration, tabu tenure, and the full re-layout period."""

    pairs: int = 3  # overlapping pairs looked at
    paths: int = 3  # fold edges removed per pair (on its tree path)
    joins: int = 3  # reconnecting cut edges per removed edge
    tenure: int = 10  # iterations an edge stays tabu after it changed
    block_weight: int = 4  # score of a blocked tab (fitting on neither side), in overlapping pairs
    max_worsen: int = 8  # a best move scoring worse than this is not taken before widening
    max_widen: int = 4  # widest neighbourhood (times paths, joins doubled) tried before a bad move is taken
    max_candidates: int = 64  # tree moves evaluated per iteration at most
    patience: int = 150  # iterations without a new best before returning to the best state
    strict_leaves: bool = False  # never propose a move that makes a bad leaf
    small_bias: float = 1.0  # path edges are drawn with weight 1 / (faces moved) ** small_bias
    max_moved_frac: float = 0.1  # path edges moving more than this fraction of faces are skipped if others exist
    rebuild_every: int = 200  # moves between full re-layouts (bounds round-off drift)


class CutTreeSearch:
    """Mutable search state for one seed; see the module docstring."""

    def __init__(self, g: MeshGraph, shaper: TabShaper, eps: float, fold: np.ndarray,
                 rng: np.random.Generator, params: SearchParams = SearchParams(),
                 leaves: LeafCounter | None = None):
        self.g, self.shaper, self.eps, self.rng, self.params = g, shaper, eps, rng, params
        self.leaves = leaves
        self.nf, self.ne = g.n_faces, g.n_edges
        self.level = len(shaper.spec.heights_mm) - 1
        self.fold = fold.copy()
        caps = shaper.all_caps(fold)  # start each tab on a side where it fits (side 0 if both or neither)
        side = (~shaper.fits(np.arange(g.n_edges), caps[:, 0]) & shaper.fits(np.arange(g.n_edges), caps[:, 1]))
        self.owner = np.where(g.interior & ~fold, g.edge_faces[np.arange(g.n_edges), side.astype(np.int64)], -1)
        order = np.argsort(g.edges.reshape(-1), kind="stable")
        counts = np.bincount(g.edges.reshape(-1), minlength=len(g.vertices))
        self.vertex_edges = np.split(order // 2, np.cumsum(counts)[:-1])
        self.tabu = np.zeros(self.ne, np.int64)
        self.widen = 1
        self.iterations = 0
        self.moves = 0
        self.rebuild()
        self.best_key = (self.energy, self.n_blocked)
        self.best_at = 0
        self.best_state = self.snapshot()

    # ---- state -------------------------------------------------------------------------------------
    def rebuild(self) -> None:
        """Lay the patch out from the tree and recompute all polygons and overlapping pairs."""
        g, nf = self.g, self.nf
        self.tree: TreeOrder = tree_order(g, self.fold)
        self.deg = np.bincount(g.edges[~self.fold].reshape(-1), minlength=len(g.vertices))
        self.xy = layout(g, self.tree)
        self.caps = self.shaper.all_caps(self.fold)
        fits = [self.shaper.fits(np.arange(self.ne), self.caps[:, s]) for s in (0, 1)]
        self.blocked = g.interior & ~self.fold & ~(fits[0] | fits[1])
        self.n_blocked = int(self.blocked.sum())
        self.poly = np.zeros((nf + self.ne, 4, 2))
        self.poly[:nf] = as_quads(self.xy)
        self.active = np.zeros(nf + self.ne, bool)
        self.active[:nf] = True
        cut = np.flatnonzero(self.owner >= 0)
        if len(cut):
            self.poly[nf + cut] = self.tab_polys(cut, self.owner[cut], self.xy[self.owner[cut]])
            self.active[nf + cut] = True
        self.fr = frames(self.poly)
        self.bb = boxes(self.poly)
        ids = np.flatnonzero(self.active)
        self.pairs = ids[overlapping_pairs(self.poly[ids], self.eps, self.fr[ids])]

    @property
    def energy(self) -> int:
        return len(self.pairs)

    def snapshot(self) -> tuple[np.ndarray, np.ndarray]:
        """The search state as (fold, owner) copies."""
        return self.fold.copy(), self.owner.copy()

    def _sides(self, edges: np.ndarray, faces: np.ndarray) -> np.ndarray:
        return (self.g.edge_faces[edges, 0] != faces).astype(np.int64)

    def tab_polys(self, edges, faces, face_xy, caps=None) -> np.ndarray:
        sides = self._sides(np.asarray(edges), np.asarray(faces))
        if caps is None:
            caps = self.caps[edges, sides]
        return self.shaper.quads(edges, sides, face_xy, caps, self.level)

    def face_of(self, pid: np.ndarray) -> np.ndarray:
        pid = np.asarray(pid)
        return np.where(pid < self.nf, pid, self.owner[np.maximum(pid - self.nf, 0)])

    # ---- neighbourhood -----------------------------------------------------------------------------
    def _path_edges(self, a: int, b: int) -> list[tuple[int, int]]:
        """Fold edges on the tree path between faces a and b, as (edge, child face)."""
        t = self.tree
        depth, parent, pedge = t.depth, t.parent, t.parent_edge
        out = []
        while a != b:
            if depth[a] >= depth[b]:
                out.append((int(pedge[a]), a))
                a = int(parent[a])
            else:
                out.append((int(pedge[b]), b))
                b = int(parent[b])
        return out

    def _candidates(self) -> tuple[list, list]:
        """Sample tree moves `(edge_out, child, edge_in)` near overlapping pairs and at a blocked tab,
        and tab flips."""
        rng, nf, p, it = self.rng, self.nf, self.params, self.iterations
        sample = self.pairs[rng.choice(len(self.pairs), size=min(p.pairs, len(self.pairs)), replace=False)]
        t = self.tree
        cut = np.flatnonzero(self.owner >= 0)
        cut = cut[self.tabu[cut] <= it]
        ta, tb = t.tin[self.g.edge_faces[cut, 0]], t.tin[self.g.edge_faces[cut, 1]]
        moves, flips = [], []

        def add(edge_out: int, child: int) -> None:
            lo, hi = t.tin[child], t.tin[child] + t.size[child]
            crossing = cut[((ta >= lo) & (ta < hi)) != ((tb >= lo) & (tb < hi))]
            for e_in in self._joins(edge_out, rng.permutation(crossing).tolist()):
                move = (edge_out, child, e_in)
                if move not in moves:
                    moves.append(move)

        for i, j in sample.tolist():
            flips += [q - nf for q in (i, j) if q >= nf and self.tabu[q - nf] <= it and q - nf not in flips]
            a, b = (int(x) for x in self.face_of(np.array([i, j])))
            if a == b:
                continue
            path = [pe for pe in self._path_edges(a, b) if self.tabu[pe[0]] <= it]
            if not path:
                continue
            size = t.size[[c for _, c in path]]
            moved = np.minimum(size, nf - size)
            if p.max_moved_frac < 1.0 and (moved <= p.max_moved_frac * nf).any():
                keep = np.flatnonzero(moved <= p.max_moved_frac * nf)
                path, moved = [path[k] for k in keep], moved[keep]
            weight = 1.0 / moved ** p.small_bias
            n_paths = min(p.paths * self.widen, len(path))
            for q in rng.choice(len(path), size=n_paths, replace=False, p=weight / weight.sum()):
                add(*path[q])
        if self.n_blocked:  # free a blocked tab: cut a fold edge at one of its ends
            blocked = np.flatnonzero(self.blocked)
            v = int(self.g.edges[blocked[rng.integers(len(blocked))], rng.integers(2)])
            at_v = [e for e in self.vertex_edges[v].tolist() if self.fold[e] and self.tabu[e] <= it]
            for q in rng.choice(len(at_v), size=min(p.paths, len(at_v)), replace=False):
                e = at_v[q]
                fa, fb = self.g.edge_faces[e]
                add(e, int(fa if t.parent_edge[fa] == e else fb))
        if len(moves) > p.max_candidates:
            keep = np.sort(rng.choice(len(moves), size=p.max_candidates, replace=False))
            moves = [moves[k] for k in keep]
        return moves, flips

    def _joins(self, edge_out: int, crossing: list[int]) -> list[int]:
        """Up to `joins` reconnecting edges, those that make no bad leaf first (only those if strict)."""
        n = self.params.joins * (2 if self.widen > 1 else 1)
        if self.leaves is None:
            return crossing[:n]
        good, worse = [], []
        for e_in in crossing[:6 * n]:
            (good if self.leaves.delta(self.deg, self.fold, edge_out, e_in) <= 0 else worse).append(e_in)
            if len(good) == n:
                break
        return good if self.params.strict_leaves else (good + worse)[:n]

    def _evaluate(self, moves: list, flips: list) -> Batch:
        return evaluate_moves(self, moves, flips)

    def _apply(self, b: Batch, c: int) -> None:
        g, nf = self.g, self.nf
        opt = int(b.best_opt[c])
        rows = (b.rows_cand == c) & ((b.rows_opt < 0) | (b.rows_opt == opt))
        keep_new = (b.pair_cand == c) & ((b.pair_opt < 0) | (b.pair_opt == opt))
        lo, hi, sub = b.moving[c]
        pf = self.face_of(self.pairs)
        tf = self.tree.tin[pf]
        mv = ((tf >= lo) & (tf < hi)) == sub
        kind = b.kind[c]
        if kind[0] == "tree":
            _, e_out, child, e_in = kind
            gone = np.isin(self.pairs, nf + self.vertex_edges_near(e_out, e_in)) | (self.pairs == nf + e_in)
            drop = gone.any(axis=1) | (mv[:, 0] != mv[:, 1])
            order_faces = self.tree.order
            faces = order_faces[lo:hi] if sub else np.concatenate([order_faces[:lo], order_faces[hi:]])
            self.xy[faces] = np.einsum("ij,fvj->fvi", b.rot[c], self.xy[faces]) + b.shift[c]
            self.active[nf + e_in] = False
            self.owner[e_in] = -1
            self.fold[e_in], self.fold[e_out] = True, False
            np.add.at(self.deg, g.edges[e_out], 1)
            np.add.at(self.deg, g.edges[e_in], -1)
            self.owner[e_out] = b.owners[c, opt]
            self.active[nf + e_out] = True
            self.tabu[[e_in, e_out]] = self.iterations + self.params.tenure
        else:
            e = kind[1]
            drop = (self.pairs == nf + e).any(axis=1)
            self.owner[e] = b.owners[c, 0]
            self.tabu[e] = self.iterations + self.params.tenure
        ids, polys = b.rows_id[rows], b.rows_poly[rows]
        if kind[0] == "tree":
            new = b.rows_new[rows]
            self.blocked[ids[new] - nf] = b.rows_blocked[rows][new]
            self.blocked[e_in] = False
            self.n_blocked += int(b.dblocked[c])
        self.poly[ids], self.bb[ids] = polys, boxes(polys)
        self.fr[ids] = frames(polys)
        self.pairs = np.concatenate([self.pairs[~drop], b.pair_ids[keep_new]])
        if kind[0] == "tree":
            self.tree = tree_order(g, self.fold)
            for v in {int(x) for x in (*g.edges[kind[1]], *g.edges[kind[3]])}:
                for e, s, end, cap in self.shaper.vertex_caps(v, self.fold):
                    self.caps[e, s, end] = cap
        self.moves += 1
        if self.moves % self.params.rebuild_every == 0:
            self.rebuild()

    def vertex_edges_near(self, e_out: int, e_in: int) -> np.ndarray:
        """Cut edges (other than e_out) whose tab corners touch the ends of e_out or e_in."""
        verts = (*self.g.edges[e_out], *self.g.edges[e_in])
        near = np.unique(np.concatenate([self.vertex_edges[v] for v in verts]))
        return near[(self.owner[near] >= 0) & (near != e_in)]

    # ---- driver ------------------------------------------------------------------------------------
    def step(self) -> None:
        """One iteration: evaluate a sampled neighbourhood and apply its best move (ties at random).

        The move score is the change in overlapping pairs plus `block_weight` per blocked tab made; a best
        move worse than `max_worsen` is not taken. After `patience` iterations without a new best the
        search returns to the best state found.
        """
        p = self.params
        self.iterations += 1
        if self.iterations - self.best_at > p.patience:
            self.restore(self.best_state)
            if self.n_blocked and self.leaves is not None:  # kick: walk bad leaves away topologically
                self.restore((repair_leaves(self.g, self.fold, self.leaves, self.rng), self.owner))
            self.best_at = self.iterations
        moves, flips = self._candidates()
        if not moves and not flips:
            return
        batch = self._evaluate(moves, flips)
        score = batch.delta + p.block_weight * batch.dblocked
        if score.min() > p.max_worsen and self.widen < p.max_widen:
            self.widen *= 2  # look at a wider neighbourhood before taking a bad move
            return
        self.widen = 1
        c = int(self.rng.choice(np.flatnonzero(score == score.min())))
        self._apply(batch, c)
        key = (self.energy, self.n_blocked)
        if key < self.best_key:
            self.best_key, self.best_at = key, self.iterations
            self.best_state = self.snapshot()

    def restore(self, state: tuple[np.ndarray, np.ndarray]) -> None:
        """Go back to a snapshot (fold, owner) and forget the tabu list."""
        self.fold = state[0].copy()
        cut = self.g.interior & ~self.fold
        self.owner = np.where(cut, np.where(state[1] >= 0, state[1], self.g.edge_faces[:, 0]), -1)
        self.tabu[:] = 0
        self.rebuild()
