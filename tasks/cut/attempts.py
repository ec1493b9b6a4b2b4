"""Which plane opens a level: the ranked views are tried in order until one cuts validly and is accepted.

`candidates` walks the viewpoint ranking as the search visits it: planes that cut every child evenly first
(`even_planes.even_first`), duplicates (d and -d give one plane) and the first `start` distinct planes passed over, and
a `precheck` that rejects a plane before cutting. `try_plane` is one attempt: the cut with its fallbacks
(convex cavities, then shared cavities) and the `accept` test after (the stability check).
Its two phases run on their own too, so that worker processes can share an attempt: `cut_plane` (the
geometry) and `check_pose` (one pose of a `Posed` test, such as the cut step's two stability poses).
`plane_search.search_planes` takes the first plane in that order that cuts and is accepted.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

from nestcraft.errors import BudgetError, MeshError, NestingError, Stopped
from nestcraft.tasks.cut.envelope import CutResult, cut_level
from nestcraft.tasks.cut.even_planes import even_order
from nestcraft.tolerances import TOL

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


@runtime_checkable
class Posed(Protocol):
    """An acceptance test made of poses, each simulated on its own (so two can run in two workers at once):
    `pose(result, name, stop)` tests one and returns something with `stable`; `judge(result, done)` gives the
    verdict (None or why not, and what to keep) from the poses up to the first failure, in `poses` order."""

    poses: tuple[str, ...]

    def pose(self, result: CutResult, name: str, stop: Callable[[], bool] | None = None): ...

    def judge(self, result: CutResult, done: dict[str, object]) -> tuple[str | None, object]: ...


def candidates(ranking_directions: np.ndarray, children: list[tuple[np.ndarray, np.ndarray]],
               point: np.ndarray | Callable[[np.ndarray], np.ndarray], start: int = 0,
               precheck: Callable[[np.ndarray], str | None] | None = None, limit: int | None = None
               ) -> list[Candidate]:
    """Every direction of the ranking in the order the search visits it, each marked cut or passed over:
    even cuts first (unless `start` asks for a given view), a zero direction, one whose plane matches an
    already seen one (within DUPLICATE_PLANE_DEG, up to sign), the first `start` distinct planes, and what
    `precheck(normal)` rejects are passed over. With a `limit` the walk ends at the `limit`-th plane to cut (a
    search stops there): the directions after it are not judged, which is most of the work (placing each plane,
    its prechecks) when the first planes of the ranking cut."""
    if limit is not None and limit <= 0:
        return []
    D = np.asarray(ranking_directions, float).reshape(-1, 3)
    order = even_order(D, children, point) if start == 0 and len(children) > 1 else range(len(D))
    cuts = 0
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
        cuts += not why
        if limit is not None and cuts >= limit:
            break
    return out


def cut_plane(outer: tuple[np.ndarray, np.ndarray], children: list[tuple[np.ndarray, np.ndarray]], rank: int,
              normal: np.ndarray, point: np.ndarray, mm_per_unit: float, face_budget: int, tol=TOL,
              min_gap_mm: float | None = None, token: str | None = None) -> Outcome:
    """The geometry of one attempt: cut along one plane (with convex cavities if that fails, and with shared
    cavities at the paper's gap if that fails too). A module-level function of plain arguments, so a worker
    process can run it. With a `token` (a file's path), the cut runs only while that file exists (asked
    between its stages, `cut_level(stop=...)`): the search removes it when the plane is no longer needed, and
    the attempt ends as DROPPED."""
    t0 = time.perf_counter()
    stop = (lambda: not os.path.exists(token)) if token is not None else None
    if stop is not None and stop():
        return Outcome(None, CutAttempt(rank, DROPPED))
    tries = [dict(), dict(hull_cavities=True)]
    if min_gap_mm is not None and len(children) > 1:  # cavities at the paper's gap, close ones shared
        tries.append(dict(hull_cavities=True, shared_cavities=True))
    whys = ["", "; with convex cavities: ", "; with shared cavities: "]
    why = ""
    for k, extra in enumerate(tries):
        if k and stop is not None and stop():
            return Outcome(None, CutAttempt(rank, DROPPED, time.perf_counter() - t0))
        try:
            result = cut_level(*outer, children, normal, point, mm_per_unit, face_budget, tol, min_gap_mm=min_gap_mm,
                               stop=stop, **extra)
        except Stopped:
            return Outcome(None, CutAttempt(rank, DROPPED, time.perf_counter() - t0))
        except (NestingError, BudgetError, MeshError) as exc:
            why += whys[k] + str(exc)
            if k == 0 and getattr(exc, "outer_cut", False):  # convex cavities would not change the outer's cut
                break
            continue
        return Outcome(result, CutAttempt(rank, "ok", time.perf_counter() - t0))
    return Outcome(None, CutAttempt(rank, why, time.perf_counter() - t0))


@dataclass(frozen=True)
class PoseOutcome:
    """One pose of a `Posed` test: what `pose` returned (None: dropped, or it raised), its seconds, and what it
    raised. An error is raised again only where the pose counts (`counted`): a pose after one that failed is
    never needed, so its error must not end a search that, one pose at a time, would not have run it."""

    value: object
    seconds: float
    error: Exception | None = None

    @property
    def stood(self) -> bool:
        return self.error is None and self.value.stable


def check_pose(accept: Posed, result: CutResult, pose: str, token: str | None = None) -> PoseOutcome:
    """Run one pose of `accept` on a cut (a module-level function, so a worker process can run it). With a
    `token`, the test runs only while that file exists and stops (`Stopped`) soon after it is removed: the
    outcome is then dropped (value None)."""
    t0 = time.perf_counter()
    if token is not None and not os.path.exists(token):
        return PoseOutcome(None, 0.0)
    stop = (lambda: not os.path.exists(token)) if token is not None else None
    try:
        value = accept.pose(result, pose, stop=stop)
    except Stopped:
        return PoseOutcome(None, time.perf_counter() - t0)
    except Exception as exc:  # raised again where the pose counts (see PoseOutcome)
        return PoseOutcome(None, time.perf_counter() - t0, exc)
    return PoseOutcome(value, time.perf_counter() - t0)


def counted(poses: tuple[str, ...], done: dict[str, PoseOutcome]) -> dict[str, PoseOutcome] | None:
    """The poses a verdict counts, in `poses` order up to and including the first that did not stand; None
    while one of them is missing. Raises what a counted pose raised."""
    used: dict[str, PoseOutcome] = {}
    for name in poses:
        if name not in done:
            return None
        used[name] = done[name]
        if done[name].error is not None:
            raise done[name].error
        if not done[name].stood:
            break
    return used


def try_plane(outer: tuple[np.ndarray, np.ndarray], children: list[tuple[np.ndarray, np.ndarray]], rank: int,
              normal: np.ndarray, point: np.ndarray, mm_per_unit: float, face_budget: int, tol=TOL,
              min_gap_mm: float | None = None, accept: Accept | None = None, token: str | None = None) -> Outcome:
    """One whole attempt, here: `cut_plane`, then `accept` the cut. `accept` returns None or why not, or
    (that, something to keep); a `Posed` accept runs its poses in order, stopping at the first that fails.
    With a `token` (see `cut_plane`), an `accept` marked `stoppable` is also given `stop` (whether the token is
    gone), which it asks while it runs, and ends with `Stopped`: the attempt is then DROPPED."""
    out = cut_plane(outer, children, rank, normal, point, mm_per_unit, face_budget, tol, min_gap_mm, token)
    if out.result is None:
        return out
    cut_s, t1 = out.attempt.cut_s, time.perf_counter()
    if token is not None and not os.path.exists(token):
        return Outcome(None, CutAttempt(rank, DROPPED, cut_s))
    test = accept if accept is None or isinstance(accept, Posed) else Whole(accept)
    verdict, done = None, {}
    for name in test.poses if test is not None else ():
        done[name] = check_pose(test, out.result, name, token)
        if done[name].value is None and done[name].error is None:
            return Outcome(None, CutAttempt(rank, DROPPED, cut_s, time.perf_counter() - t1))
        used = counted(test.poses, done)
        if used is not None:
            verdict = test.judge(out.result, {n: o.value for n, o in used.items()})
            break
    why, kept = verdict if isinstance(verdict, tuple) else (verdict, None)
    return Outcome(out.result, CutAttempt(rank, why or "ok", cut_s, time.perf_counter() - t1), kept)


@dataclass(frozen=True)
class Verdict:
    """What a plain `accept` said of a cut, as the one pose of `Whole`."""

    why: str | None
    kept: object = None

    @property
    def stable(self) -> bool:
        return self.why is None


@dataclass(frozen=True)
class Whole:
    """A plain `accept` as a `Posed` test of one pose (picklable when `accept` is). It is given `stop` only
    when it is marked `stoppable` and the attempt has a token."""

    accept: Callable
    poses: ClassVar[tuple[str, ...]] = ("accept",)

    def pose(self, result: CutResult, name: str, stop: Callable[[], bool] | None = None) -> Verdict:
        if stop is not None and getattr(self.accept, "stoppable", False):
            verdict = self.accept(result, stop=stop)
        else:
            verdict = self.accept(result)
        why, kept = verdict if isinstance(verdict, tuple) else (verdict, None)
        return Verdict(why, kept)

    def judge(self, result: CutResult, done: dict[str, object]) -> tuple[str | None, object]:
        return done["accept"].why, done["accept"].kept
