"""Which plane opens a level: the ranked views are tried in order until one cuts validly and is accepted.

`candidates` walks the viewpoint ranking as the search visits it: planes that cut every child evenly first
(`even_first`), duplicates (d and -d give one plane) and the first `start` distinct planes passed over, and
a `precheck` that rejects a plane before cutting. `try_plane` is one attempt: the cut with its fallbacks
(convex cavities, then shared cavities) and the `accept` test after (the stability check).
`search_planes` takes the first plane in that order that cuts and is accepted.

With several worker processes (`nestcraft.workers.submit`), up to `window` attempts run at once, the next
ones in rank order started while an earlier one is still being tested: the answer is still the first
accepted plane in rank order, with the same attempts listed before it, so a parallel search and a serial
one choose the same cut. At most `window - 1` attempts past the chosen one are computed and dropped.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import dataclass

import numpy as np

from nestcraft.errors import BudgetError, MeshError, NestingError
from nestcraft.tasks.cut.envelope import CutResult, cut_level
from nestcraft.tasks.cut.even_planes import even_first
from nestcraft.tasks.stability.assembly import Stopped
from nestcraft.tolerances import TOL
from nestcraft.workers import Job

DUPLICATE_PLANE_DEG = 5.0  # directions closer than this (up to sign) give the same plane
DROPPED = "dropped: a plane before it was chosen"  # an attempt the search no longer needed (never listed)


@dataclass(frozen=True)
class CutAttempt:
    """One direction of the ranking as the fallback saw it."""

    rank: int  # index in the ranking
    reason: str  # "ok", "skipped: ...", or why the cut or the acceptance test failed
    cut_s: float = 0.0  # wall time of the cut
    check_s: float = 0.0  # wall time of the acceptance test (stability)

    @property
    def ok(self) -> bool:
        return self.reason == "ok"


@dataclass(frozen=True)
class Candidate:
    """A direction of the ranking as the search visits it: to be cut (`skip` None) or passed over, and why."""

    rank: int  # index in the ranking
    direction: np.ndarray  # unit normal (the ranking's row when it is zero)
    skip: str | None = None


@dataclass(frozen=True)
class Outcome:
    """One attempted plane: its cut (None if it failed), why it failed, and what `accept` kept (e.g. the
    stability result)."""

    result: CutResult | None
    attempt: CutAttempt
    kept: object = None


Accept = Callable[[CutResult], "str | None | tuple[str | None, object]"]


def candidates(ranking_directions: np.ndarray, children: list[tuple[np.ndarray, np.ndarray]],
               point: np.ndarray | Callable[[np.ndarray], np.ndarray], start: int = 0,
               precheck: Callable[[np.ndarray], str | None] | None = None) -> list[Candidate]:
    """Every direction of the ranking in the order the search visits it, each marked cut or passed over:
    even cuts first (unless `start` asks for a given view), a zero direction, one whose plane matches an
    already seen one (within DUPLICATE_PLANE_DEG, up to sign), the first `start` distinct planes, and what
    `precheck(normal)` rejects are passed over."""
    D = np.asarray(ranking_directions, float).reshape(-1, 3)
    order = even_first(D, children, point) if start == 0 and len(children) > 1 else range(len(D))
    cos_dup = np.cos(np.radians(DUPLICATE_PLANE_DEG))
    out: list[Candidate] = []
    seen: list[tuple[int, np.ndarray]] = []
    for i in order:
        d = D[i]
        if not np.linalg.norm(d) > 0:
            out.append(Candidate(int(i), d, "skipped: zero direction"))
            continue
        d = d / np.linalg.norm(d)
        dup = next((j for j, e in seen if abs(float(d @ e)) >= cos_dup), None)
        if dup is not None:
            out.append(Candidate(int(i), d, f"skipped: same plane as direction {dup}"))
            continue
        seen.append((int(i), d))
        if len(seen) <= start:
            out.append(Candidate(int(i), d, f"skipped: start at distinct plane {start}"))
            continue
        why = precheck(d) if precheck is not None else None
        out.append(Candidate(int(i), d, f"skipped: {why}" if why else None))
    return out


def try_plane(outer: tuple[np.ndarray, np.ndarray], children: list[tuple[np.ndarray, np.ndarray]], rank: int,
              normal: np.ndarray, point: np.ndarray, mm_per_unit: float, face_budget: int, tol=TOL,
              min_gap_mm: float | None = None, accept: Accept | None = None, token: str | None = None) -> Outcome:
    """Cut along one plane (with convex cavities if that fails, and with shared cavities at the paper's gap
    if that fails too), then `accept` the cut: it returns None or why not, or (that, something to keep).
    A module-level function of plain arguments, so a worker process can run it. With a `token` (a file's
    path), each phase starts only while that file exists: the search removes it when the plane is no longer
    needed, and the attempt ends as DROPPED. An `accept` marked `stoppable` is also given `stop` (whether the
    token is gone), which it asks while it runs, and ends with `Stopped`: a dropped plane's stability test
    stops within a motion sample instead of keeping a worker busy for seconds after the search returned."""
    t0 = time.perf_counter()
    if token is not None and not os.path.exists(token):
        return Outcome(None, CutAttempt(rank, DROPPED))
    try:
        result = cut_level(*outer, children, normal, point, mm_per_unit, face_budget, tol, min_gap_mm=min_gap_mm)
    except (NestingError, BudgetError, MeshError) as exc:
        if getattr(exc, "outer_cut", False):  # convex cavities would not change the outer's own cut
            return Outcome(None, CutAttempt(rank, str(exc), time.perf_counter() - t0))
        if token is not None and not os.path.exists(token):
            return Outcome(None, CutAttempt(rank, DROPPED, time.perf_counter() - t0))
        try:  # the same plane with convex cavities, which part cleanly
            result = cut_level(*outer, children, normal, point, mm_per_unit, face_budget, tol, hull_cavities=True,
                               min_gap_mm=min_gap_mm)
        except (NestingError, BudgetError, MeshError) as hull_exc:
            why = f"{exc}; with convex cavities: {hull_exc}"
            result = None
            if min_gap_mm is not None and len(children) > 1:  # cavities at the paper's gap, close ones shared
                if token is not None and not os.path.exists(token):
                    return Outcome(None, CutAttempt(rank, DROPPED, time.perf_counter() - t0))
                try:
                    result = cut_level(*outer, children, normal, point, mm_per_unit, face_budget, tol,
                                       hull_cavities=True, min_gap_mm=min_gap_mm, shared_cavities=True)
                except (NestingError, BudgetError, MeshError) as shared_exc:
                    why += f"; with shared cavities: {shared_exc}"
            if result is None:
                return Outcome(None, CutAttempt(rank, why, time.perf_counter() - t0))
    t1 = time.perf_counter()
    if token is not None and not os.path.exists(token):
        return Outcome(None, CutAttempt(rank, DROPPED, t1 - t0))
    if accept is None:
        verdict = None
    elif token is not None and getattr(accept, "stoppable", False):  # it stops as soon as the token is gone
        try:
            verdict = accept(result, stop=lambda: not os.path.exists(token))
        except Stopped:
            return Outcome(None, CutAttempt(rank, DROPPED, t1 - t0, time.perf_counter() - t1))
    else:
        verdict = accept(result)
    why, kept = verdict if isinstance(verdict, tuple) else (verdict, None)
    return Outcome(result, CutAttempt(rank, why or "ok", t1 - t0, time.perf_counter() - t1), kept)


@dataclass(frozen=True)
class PlaneSearch:
    """The first accepted cut, every direction visited up to it, and what its `accept` kept."""

    result: CutResult
    attempts: list[CutAttempt]
    kept: object = None


def search_planes(
    outer: tuple[np.ndarray, np.ndarray],
    children: list[tuple[np.ndarray, np.ndarray]],
    ranking_directions: np.ndarray,
    point: np.ndarray | Callable[[np.ndarray], np.ndarray],
    mm_per_unit: float,
    face_budget: int,
    max_attempts: int = 8,
    tol=TOL,
    *,
    start: int = 0,
    precheck: Callable[[np.ndarray], str | None] | None = None,
    accept: Accept | None = None,
    min_gap_mm: float | None = None,
    submit: Callable[[Callable, dict], Job] | None = None,
    window: int = 1,
) -> PlaneSearch:
    """Cut along the first plane, in the order of `candidates`, that gives a valid and accepted cut; at most
    `max_attempts` planes are cut. `point` is the planes' point, or a function of the normal giving it (see
    `plane_point`); `min_gap_mm` is the cavities' smallest gap (see `cut_level`).

    `submit(try_plane, kwargs)` runs an attempt (`nestcraft.workers.submit`: in a worker process, whose
    `accept` must then be picklable); up to `window` run at once. Without it, each runs here, one by one.

    Raises NestingError listing every reason when no attempted plane works.
    """
    visits = candidates(ranking_directions, children, point, start, precheck)
    cut_at = [k for k, c in enumerate(visits) if c.skip is None][:max(0, max_attempts)]
    if len(cut_at) == max_attempts:  # the search stops after its last allowed cut
        visits = visits[: cut_at[-1] + 1] if cut_at else []

    width = max(1, int(window)) if submit is not None else 1
    tokens = tempfile.mkdtemp(prefix="nestcraft-planes-") if width > 1 else None

    def launch(j: int) -> Job:
        c = visits[cut_at[j]]
        kwargs = dict(outer=outer, children=children, rank=c.rank, normal=c.direction,
                      point=point(c.direction) if callable(point) else point, mm_per_unit=mm_per_unit,
                      face_budget=face_budget, tol=tol, min_gap_mm=min_gap_mm, accept=accept)
        if tokens is None:
            return Job(value=try_plane(**kwargs))
        token = os.path.join(tokens, str(j))
        open(token, "w").close()
        return submit(try_plane, {**kwargs, "token": token})

    jobs: dict[int, Job] = {}
    outcomes: dict[int, Outcome] = {}
    launched, chosen = 0, None
    try:
        while chosen is None and len(outcomes) < len(cut_at):
            first_ok = min((j for j, o in outcomes.items() if o.attempt.ok), default=len(cut_at))
            while launched < first_ok and len(jobs) < width:  # never past a plane already known to work
                jobs[launched] = launch(launched)
                launched += 1
            running = [job.future for job in jobs.values() if job.future is not None and not job.done()]
            if running and not any(job.done() for job in jobs.values()):
                wait(running, return_when=FIRST_COMPLETED)
            for j in [j for j, job in jobs.items() if job.done()]:
                outcomes[j] = jobs.pop(j).result()
            earliest = next((j for j in range(len(cut_at)) if j not in outcomes), len(cut_at))
            chosen = next((j for j in range(earliest) if outcomes[j].attempt.ok), None)
    finally:  # the attempts still running are no longer needed: they stop at their next phase
        for job in jobs.values():
            if job.future is not None:
                job.future.cancel()
        if tokens is not None:
            shutil.rmtree(tokens, ignore_errors=True)
    attempts: list[CutAttempt] = []
    for k, c in enumerate(visits):
        if c.skip is not None:
            attempts.append(CutAttempt(c.rank, c.skip))
            continue
        j = cut_at.index(k)
        attempts.append(outcomes[j].attempt)
        if j == chosen:
            return PlaneSearch(outcomes[j].result, attempts, outcomes[j].kept)
    told = "; ".join(f"[{a.rank}] {a.reason}" for a in attempts if not a.reason.startswith("skipped: start"))
    raise NestingError(f"no valid cut in {len(cut_at)} attempts: {told}", "cut")

