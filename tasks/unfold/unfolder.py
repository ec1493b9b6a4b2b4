"""Unfold a closed triangle mesh into one overlap-free patch with glue tabs (the unfolding engine).

`unfold` checks the mesh, then runs `streams` seeded search *streams*: each starts from a minimum spanning
tree of the dual graph (fold weights from edge lengths with seeded noise), removes leaves of the cut tree
where no tab fits (`leaves.repair_leaves`) and runs the tabu search (`unfold_search`) until faces and
tabs are overlap-free, restarting from a fresh tree when it stalls. Every budget counts iterations,
never seconds. The result is defined as for a serial run of the streams:

- stream 0 runs first; if it succeeds within `SOLO_ITERATIONS`, it is the result (most meshes end there);
- otherwise every stream runs for up to `max_iterations` (stream 0 continuing), and the result is the
  stream that succeeded in the fewest iterations (ties: lower stream);
- if none succeeded, the tree with the fewest overlapping pairs and blocked tabs (ties: lower stream) is
  split greedily into patches that are each overlap-free (`finish.split_patches`).

After the solo phase the streams are spread over `workers` forked processes (each process steps its
streams in turn, one iteration at a time). A stream stops early only when it can no longer be the
result: another stream has succeeded in fewer iterations than it could. So the net does not depend on
`workers`, on which process runs faster or on the machine's load; a worker that makes no progress for
`HANG_S` seconds is an error, never a different result. The chosen tree is laid out again from scratch,
checked exactly, its tabs grown to the largest size that fits, labelled and returned as `Piece`s.

Determinism: the same mesh, seed, `streams` and `max_iterations` give the same net bit for bit.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import time
from dataclasses import dataclass, replace

import numpy as np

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
from nestcraft.workers import run_logger

NOISE = 0.25  # seeded noise on the fold weights, relative to the mean edge length
SOLO_ITERATIONS = 60  # stream 0 runs alone this long; if it succeeds, the other streams never run
STREAMS = 2  # seeded search streams
MAX_ITERATIONS = 4000  # default budget per stream: 3 times what the hardest Takahashi mesh needs (1,299)
HANG_S = 600.0  # a worker process with no search iteration in this long is reported as hung (an error)
POLL_S = 0.5  # how often the parent looks at its worker processes while waiting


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
    iterations without success, until solved or a given total of iterations."""

    def __init__(self, s: _Setup, stream: int, seed: int):
        self.s, self.stream = s, stream
        self.rng = np.random.default_rng([seed, stream])
        self.attempt = max(600, 2 * s.g.n_faces)
        self.total, self.restarts, self.best, self.search = 0, 0, None, None

    @property
    def solved(self) -> bool:
        return self.search is not None and not self.search.energy

    def advance(self, limit: int) -> bool:
        """Search until solved or `limit` iterations in all (restarts included); True when solved."""
        s = self.s
        while True:
            if self.search is None:
                self.search = CutTreeSearch(s.g, s.shaper, s.eps, _initial_tree(s, self.rng), self.rng,
                                            s.params, s.leaves)
            search = self.search
            while search.energy and search.iterations < self.attempt:
                if self.total >= limit:
                    return False
                search.step()
                self.total += 1
            if not search.energy:
                return True
            self._keep_best()
            self.search = None
            self.restarts += 1

    def _keep_best(self) -> None:
        if self.best is None or self.search.best_key < self.best[0]:
            self.best = (self.search.best_key, self.search.best_state)

    def outcome(self) -> _Outcome | None:
        """Where the stream got to (None if it never started: it was beaten before its first tree)."""
        if self.search is None and self.best is None:
            return None
        if self.solved:
            fold, owner, key = self.search.fold.copy(), self.search.owner.copy(), (0, 0)
        else:
            if self.search is not None:
                self._keep_best()
            key, (fold, owner) = self.best
        return _Outcome(self.stream, self.solved, self.total, fold, owner, key, self.restarts)


def _beaten(stream: int, total: int, solved_at) -> bool:
    """Whether a stream unsolved after `total` iterations can no longer be the result: another stream
    succeeded in at most `total` iterations (its success would come at `total + 1` or later)."""
    return any(0 <= solved_at[j] and (solved_at[j], j) < (total + 1, stream) for j in range(len(solved_at)))


def _run_group(streams: list[_Stream], budget: int, solved_at, progress=None) -> list[_Outcome]:
    """Step `streams` in turn, one iteration each, until every one is solved (published in `solved_at`),
    has spent `budget` iterations, or is beaten; `progress[k]` counts stream k's iterations."""
    active = list(streams)
    while active:
        for st in list(active):
            if _beaten(st.stream, st.total, solved_at):
                active.remove(st)
                continue
            if st.advance(min(st.total + 1, budget)):
                solved_at[st.stream] = st.total
                active.remove(st)
            elif st.total >= budget:
                active.remove(st)
            if progress is not None:
                progress[st.stream] = st.total
    return [o for o in (st.outcome() for st in streams) if o is not None]


def _worker(s: _Setup, mine: list[int], seed: int, budget: int, solved_at, progress, conn) -> None:
    """Process entry: run a group of streams, send their outcomes (or the error text)."""
    try:
        conn.send(_run_group([_Stream(s, k, seed) for k in mine], budget, solved_at, progress))
    except Exception as exc:  # reported to the parent, which raises
        conn.send(f"{type(exc).__name__}: {exc}")
    finally:
        conn.close()


def _collect(procs: list, conns: list, groups: list[list[int]], progress) -> tuple[list[_Outcome], list[str]]:
    """Wait for every worker's outcomes; a worker that died, or made no iteration for `HANG_S`, is an error."""
    outcomes, errors = [], []
    for p, c, group in zip(procs, conns, groups, strict=True):
        seen, since = -1, time.monotonic()
        while not c.poll(POLL_S):
            done = sum(progress[k] for k in group)
            if done != seen:
                seen, since = done, time.monotonic()
            if not p.is_alive() and not c.poll(0):
                errors.append(f"worker for streams {group} exited with code {p.exitcode} without a result")
                break
            if time.monotonic() - since > HANG_S:
                errors.append(f"worker for streams {group} made no search iteration in {HANG_S:.0f} s (hung)")
                p.terminate()
                break
        else:
            msg = c.recv()
            if isinstance(msg, str):
                errors.append(msg)
            else:
                outcomes += msg
        p.join(timeout=5.0)
    return outcomes, errors


def _run_streams(s: _Setup, seed: int, streams: int, workers: int, budget: int) -> list[_Outcome]:
    """Stream 0 alone for `SOLO_ITERATIONS`; then all streams, spread over `workers` processes (stream k in
    process k mod workers, process 0 being this one). The outcomes are those of a serial run (see the
    module docstring)."""
    first = _Stream(s, 0, seed)
    if first.advance(min(SOLO_ITERATIONS, budget)) or streams == 1:
        first.advance(budget)
        return [first.outcome()]
    workers = max(1, min(workers, streams))
    groups = [list(range(w, streams, workers)) for w in range(workers)]
    if workers == 1:
        return _run_group([first] + [_Stream(s, k, seed) for k in groups[0][1:]], budget, [-1] * streams)
    ctx = mp.get_context("fork")
    solved_at = ctx.RawArray("q", [-1] * streams)
    progress = ctx.RawArray("q", [0] * streams)
    procs, conns = [], []
    try:
        for group in groups[1:]:
            parent_end, child_end = ctx.Pipe(duplex=False)
            p = ctx.Process(target=_worker, args=(s, group, seed, budget, solved_at, progress, child_end),
                            daemon=True)
            p.start()
            child_end.close()
            procs.append(p)
            conns.append(parent_end)
        outcomes = _run_group([first] + [_Stream(s, k, seed) for k in groups[0][1:]], budget, solved_at)
        more, errors = _collect(procs, conns, groups[1:], progress)
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
            p.join(timeout=5.0)
    if errors:
        raise UnfoldError(f"search worker failed: {errors[0]}")
    return sorted(outcomes + more, key=lambda o: o.stream)


def unfold(vertices: np.ndarray, faces: np.ndarray, name: str = "piece", seed: int = 0, workers: int = 2, *,
           max_iterations: int = MAX_ITERATIONS, streams: int = STREAMS, allow_open: bool = False,
           tabs: TabSpec = TabSpec(), params: SearchParams = SearchParams()) -> UnfoldResult:
    """Unfold a triangle mesh into one overlap-free patch with one glue tab per cut edge.

    Parameters
    ----------
    vertices : (V, 3) float64, mm at print scale.
    faces : (F, 3) int64, counter-clockwise seen from outside.
    name : piece name (patches of a split are named `name.1`, `name.2`, ...).
    seed : seeds the search streams (stream k uses `[seed, k]`).
    workers : processes the streams run in after the solo phase (1 = all in this process); the net
        does not depend on it.
    max_iterations : iteration budget per stream; when no stream succeeds within it, the best tree is
        split into overlap-free patches.
    streams : seeded search streams (part of what the net depends on, with `seed` and `max_iterations`).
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
    ValueError
        A negative `max_iterations`, or fewer than one stream or worker.
    UnfoldError
        A worker process failed or hung.
    """
    if int(max_iterations) < 0 or int(streams) < 1 or int(workers) < 1:
        raise ValueError(f"unfold {name!r}: max_iterations must be >= 0 and streams, workers >= 1 "
                         f"(got {max_iterations}, {streams}, {workers})")
    t0 = time.monotonic()
    g = mesh_graph(vertices, faces, name, allow_open=allow_open)
    shaper = TabShaper(g, tabs)
    setup = _Setup(g, shaper, LeafCounter(g, leaf_fit(shaper)), touch_depth(as_quads(g.face_local)), params)
    outcomes = _run_streams(setup, seed, int(streams), int(workers), int(max_iterations))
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
    logger = run_logger()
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
