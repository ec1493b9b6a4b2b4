"""Unfold a closed triangle mesh into one overlap-free patch with glue tabs (the unfolding engine).

`unfold` checks the mesh, then runs seeded search *streams*: each starts from a minimum spanning tree
of the dual graph (fold weights from edge lengths with seeded noise), removes leaves of the cut tree
where no tab fits (`leaves.repair_leaves`) and runs the tabu search (`unfold_search`) until faces and
tabs are overlap-free, restarting from a fresh tree when it stalls. Stream 0 runs alone first; if it
has not succeeded after `SOLO_ITERATIONS`, streams 1 .. workers-1 start in forked processes while it
continues. The result is the stream that succeeded in the fewest iterations (ties: lower stream), and
a stream stops as soon as another has succeeded in fewer, so the net does not depend on which process
finished first. The winner's tree is laid out again from scratch, checked exactly, its
tabs grown to the largest size that fits, labelled and returned as `Piece`s. If no stream succeeds in
time, the best tree is split greedily (each cut separating the most overlapping pairs) into patches
that are each overlap-free.

Determinism: the same mesh, seed, `workers` and budgets give the same net bit for bit, as long as a
stream succeeds within `max_seconds` (the time budget is the only non-deterministic stop).
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import time
from dataclasses import dataclass, replace

import numpy as np
from prefect import get_run_logger

from nestcraft.caching import step_task
from nestcraft.errors import UnfoldError
from nestcraft.net import Net, Piece, Tab, net_to_dataset
from nestcraft.store import Store
from nestcraft.tasks.unfold.cuttree import kruskal
from nestcraft.tasks.unfold.finish import finish, split_patches
from nestcraft.tasks.unfold.leaves import LeafCounter, repair_leaves
from nestcraft.tasks.unfold.meshgraph import MeshGraph, mesh_graph
from nestcraft.tasks.unfold.overlap import as_quads, touch_depth
from nestcraft.tasks.unfold.search import CutTreeSearch, SearchParams
from nestcraft.tasks.unfold.tabs import TabShaper, TabSpec, leaf_fit

NOISE = 0.25  # seeded noise on the fold weights, relative to the mean edge length
GRACE_S = 30.0  # extra wait for a worker process beyond the budget before it is stopped
SOLO_ITERATIONS = 60  # stream 0 runs alone this long before other streams are forked


@dataclass(frozen=True)
class UnfoldStats:
    """How the unfolding went.

    iterations : search iterations of the winning stream (all its restarts).
    seconds : wall time of `unfold`.
    n_cut_edges : cut edges (each with one tab).
    n_patches : 1 unless the budget ran out.
    overlaps_final : overlapping face/tab pairs in the returned pieces (0 by construction).
    stream : which seeded stream produced the result.
    restarts : fresh trees the winning stream started from, after the first.
    """

    iterations: int
    seconds: float
    n_cut_edges: int
    n_patches: int
    overlaps_final: int
    stream: int
    restarts: int


@dataclass(frozen=True)
class UnfoldResult:
    """The pieces (one per patch, normally exactly one) and the statistics."""

    pieces: list[Piece]
    stats: UnfoldStats

    @property
    def piece(self) -> Piece:
        """The single piece; raises `UnfoldError` if the mesh had to be split."""
        if len(self.pieces) != 1:
            raise UnfoldError(f"unfolded into {len(self.pieces)} patches, not one", self.pieces[0].name)
        return self.pieces[0]


@dataclass(frozen=True)
class _Setup:
    g: MeshGraph
    shaper: TabShaper
    leaves: LeafCounter
    eps: float
    params: SearchParams


@dataclass(frozen=True)
class _Outcome:
    stream: int
    solved: bool
    iterations: int
    fold: np.ndarray
    owner: np.ndarray
    best_key: tuple[int, int]
    restarts: int


def _initial_tree(s: _Setup, rng: np.random.Generator) -> np.ndarray:
    g = s.g
    weights = -g.lengths + NOISE * g.lengths.mean() * rng.random(g.n_edges)
    return repair_leaves(g, kruskal(g, weights), s.leaves, rng)


class _Stream:
    """One seeded search stream, resumable: search, restarting from a fresh tree after `attempt`
    iterations without success, until solved or `stop(iterations)` (budget spent, or another stream
    succeeded in fewer iterations)."""

    def __init__(self, s: _Setup, stream: int, seed: int):
        self.s, self.stream = s, stream
        self.rng = np.random.default_rng([seed, stream])
        self.attempt = max(600, 2 * s.g.n_faces)
        self.total, self.restarts, self.best, self.search = 0, 0, None, None

    def run(self, stop) -> _Outcome:
        s = self.s
        while True:
            if self.search is None:
                self.search = CutTreeSearch(s.g, s.shaper, s.eps, _initial_tree(s, self.rng), self.rng,
                                            s.params, s.leaves)
            search = self.search
            while search.energy and search.iterations < self.attempt:
                if stop(self.total):
                    return self._outcome(False)
                search.step()
                self.total += 1
            if not search.energy:
                return self._outcome(True)
            self._keep_best()
            self.search = None
            self.restarts += 1

    def _keep_best(self) -> None:
        if self.best is None or self.search.best_key < self.best[0]:
            self.best = (self.search.best_key, self.search.best_state)

    def _outcome(self, solved: bool) -> _Outcome:
        if solved:
            fold, owner, key = self.search.fold.copy(), self.search.owner.copy(), (0, 0)
        else:
            self._keep_best()
            key, (fold, owner) = self.best
        return _Outcome(self.stream, solved, self.total, fold, owner, key, self.restarts)


def _budget(deadline: float, max_iterations: int | None):
    def spent(it: int) -> bool:
        return (max_iterations is not None and it >= max_iterations) or time.monotonic() > deadline

    return spent


def _stop_rule(stream: int, solved_at, spent, max_iterations):
    """Stop when another stream succeeded in fewer iterations (ties: lower stream), or when the budget
    is spent; the time budget only applies while no stream has succeeded, so that the winner does not
    depend on how fast the processes ran."""
    n = len(solved_at)

    def stop(it: int) -> bool:
        done = [(solved_at[j], j) for j in range(n) if solved_at[j] >= 0]
        if any(d < (it, stream) for d in done):
            return True
        return spent(it) if not done else max_iterations is not None and it >= max_iterations

    return stop


def _worker(s: _Setup, stream: int, seed: int, deadline: float, max_iterations, solved_at, conn) -> None:
    """Process entry: run one stream, publish its success, send the outcome (or the error text)."""
    try:
        outcome = _Stream(s, stream, seed).run(_stop_rule(stream, solved_at, _budget(deadline, max_iterations),
                                                          max_iterations))
        if outcome.solved:
            solved_at[stream] = outcome.iterations
        conn.send(outcome)
    except Exception as exc:  # reported to the parent, which raises
        conn.send(f"{type(exc).__name__}: {exc}")
    finally:
        conn.close()


def _run_streams(s: _Setup, seed: int, workers: int, deadline: float, max_iterations) -> list[_Outcome]:
    """Stream 0 alone for `SOLO_ITERATIONS` (most meshes end there); then streams 1.. in forked
    processes while stream 0 continues here."""
    spent = _budget(deadline, max_iterations)
    first = _Stream(s, 0, seed)
    solo = first.run(lambda it: it >= SOLO_ITERATIONS or spent(it))
    if solo.solved:
        return [solo]
    if workers <= 1 or spent(first.total):
        return [first.run(spent)]
    ctx = mp.get_context("fork")
    solved_at = ctx.RawArray("q", [-1] * workers)
    procs, conns = [], []
    for k in range(1, workers):
        parent_end, child_end = ctx.Pipe(duplex=False)
        p = ctx.Process(target=_worker, args=(s, k, seed, deadline, max_iterations, solved_at, child_end),
                        daemon=True)
        p.start()
        child_end.close()
        procs.append(p)
        conns.append(parent_end)
    outcomes, errors = [], []
    try:
        mine = first.run(_stop_rule(0, solved_at, spent, max_iterations))
        if mine.solved:
            solved_at[0] = mine.iterations
        outcomes.append(mine)
    finally:
        for p, c in zip(procs, conns, strict=True):
            wait = max(deadline - time.monotonic(), 0.0) + GRACE_S
            if c.poll(wait if all(v < 0 for v in solved_at) else wait + GRACE_S):
                msg = c.recv()
                (errors if isinstance(msg, str) else outcomes).append(msg)
            else:
                p.terminate()
            p.join(timeout=5.0)
    if errors:
        raise UnfoldError(f"search worker failed: {errors[0]}")
    return outcomes


def unfold(vertices: np.ndarray, faces: np.ndarray, name: str = "piece", seed: int = 0,
           max_seconds: float = 60.0, workers: int = 2, *, max_iterations: int | None = None,
           allow_open: bool = False, tabs: TabSpec = TabSpec(),
           params: SearchParams = SearchParams()) -> UnfoldResult:
    """Unfold a triangle mesh into one overlap-free patch with one glue tab per cut edge.

    Parameters
    ----------
    vertices : (V, 3) float64, mm at print scale.
    faces : (F, 3) int64, counter-clockwise seen from outside.
    name : piece name (patches of a split are named `name.1`, `name.2`, ...).
    seed : seeds the search streams (stream k uses `[seed, k]`).
    max_seconds : time budget of the search; afterwards the best tree is split into patches.
    workers : search streams run in parallel processes (1 = in this process).
    max_iterations : iteration budget per stream (deterministic alternative to the time budget).
    allow_open : accept meshes with boundary edges.
    tabs : tab sizes (largest first, shrinking to the smallest).
    params : search parameters.

    Returns
    -------
    UnfoldResult
        `pieces` (local page frame with its own origin, y down, `page = 0`) and `stats`.

    Raises
    ------
    MeshError
        Open (unless `allow_open`), non-manifold, degenerate or inward-oriented meshes.
    """
    t0 = time.monotonic()
    g = mesh_graph(vertices, faces, name, allow_open=allow_open)
    shaper = TabShaper(g, tabs)
    setup = _Setup(g, shaper, LeafCounter(g, leaf_fit(shaper)), touch_depth(as_quads(g.face_local)), params)
    deadline = t0 + max_seconds
    outcomes = _run_streams(setup, seed, workers, deadline, max_iterations)
    solved = [o for o in outcomes if o.solved]
    if solved:
        best = min(solved, key=lambda o: (o.iterations, o.stream))
    else:
        best = min(outcomes, key=lambda o: (o.best_key, o.stream))
    # re-checked from a fresh layout; split only if it overlaps (budget spent, or round-off at a touch)
    fold, owner = split_patches(g, shaper, best.fold, best.owner, setup.eps)
    pieces, final = finish(g, shaper, fold, owner, setup.eps, name)
    stats = UnfoldStats(best.iterations, time.monotonic() - t0, int((g.interior & ~fold).sum()), len(pieces),
                        final, best.stream, best.restarts)
    return UnfoldResult(pieces, stats)


def prefix_labels(piece: Piece, prefix: str) -> Piece:
    """A copy of `piece` whose tab and edge labels carry `prefix` before the raw number."""
    return replace(piece,
                   tabs=[Tab(t.edge, t.polygon, f"{prefix}{t.label}") for t in piece.tabs],
                   edge_labels={e: f"{prefix}{lab}" for e, lab in piece.edge_labels.items()})


# -- Prefect task ---------------------------------------------------------------------------------------------
@step_task("unfold", version="1")
def unfold_papermesh(name: str, mesh_ref: str, mm_per_unit: float, seed: int, store_url: str,
                     allow_open: bool = False) -> dict:
    """Unfold one papermesh (scaled to print size) into one patch with tabs; store the piece(s)."""
    logger = get_run_logger()
    store = Store(store_url)
    ds = store.get(mesh_ref)
    result = unfold(ds["vertices"].values * mm_per_unit, ds["faces"].values, name=name, seed=seed,
                    allow_open=allow_open)
    ref, created = store.put("unfold", net_to_dataset(Net(pages=[], pieces=result.pieces)))
    s = result.stats
    level = logger.info if s.n_patches == 1 else logger.warning
    level("%s: %d faces, %d cut edges, %d patch(es), %d iterations, %.2f s", name, len(ds["faces"]),
          s.n_cut_edges, s.n_patches, s.iterations, s.seconds)
    return {"ref": ref, "created": [ref] if created else [],
            "stats": {**dataclasses.asdict(s), "n_faces": len(ds["faces"])}}
