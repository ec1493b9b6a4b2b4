"""Which plane opens a level: the ranked views are tried in order until one cuts validly and is accepted.

`cut_with_fallback` walks the viewpoint ranking: planes that cut every child evenly first (`even_first`),
duplicates (d and -d give one plane) and the first `start` distinct planes passed over, a `precheck` that
rejects a plane before cutting, the cut itself with its fallbacks (convex cavities, then shared cavities),
and an `accept` test after (the stability check).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from nestcraft.errors import BudgetError, MeshError, NestingError
from nestcraft.tasks.cut.envelope import CutResult, cut_level
from nestcraft.tasks.cut.even_planes import even_first
from nestcraft.tolerances import TOL

DUPLICATE_PLANE_DEG = 5.0  # directions closer than this (up to sign) give the same plane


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


def cut_with_fallback(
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
    accept: Callable[[CutResult], str | None] | None = None,
    time_budget_s: float | None = None,
    min_gap_mm: float | None = None,
) -> tuple[CutResult, list[CutAttempt]]:
    """Cut along the best-ranked view whose plane gives a valid (and accepted) cut.

    Directions are tried in rank order, those that cut every child evenly first (`even_first`, unless `start`
    asks for a given view); one whose plane matches an already seen one (d and -d give the same
    plane, within DUPLICATE_PLANE_DEG) is skipped, and the first `start` distinct planes are passed over
    (`start=1` forces the second-best view). `point` is the planes' point, or a function of the normal
    giving it (see `plane_point`). `precheck(normal)` may reject a plane before cutting, and
    `accept(result)` after (e.g. the stability test); each returns None or the reason. At most
    `max_attempts` cuts are attempted, and none is started once `time_budget_s` has passed. `min_gap_mm` is
    the cavities' smallest gap (see `cut_level`).

    Returns
    -------
    result : CutResult of the first valid, accepted cut
    attempts : every passed-over, skipped, failed and finally the successful ("ok") direction

    Raises
    ------
    NestingError
        no attempted direction gives a valid cut (the message lists every reason).
    """
    D = np.asarray(ranking_directions, float).reshape(-1, 3)
    order = even_first(D, children, point) if start == 0 and len(children) > 1 else range(len(D))
    cos_dup = np.cos(np.radians(DUPLICATE_PLANE_DEG))
    attempts: list[CutAttempt] = []
    seen: list[tuple[int, np.ndarray]] = []
    n_cuts = 0
    t_start = time.perf_counter()
    for i in order:
        d = D[i]
        if n_cuts >= max_attempts:
            break
        if time_budget_s is not None and n_cuts and time.perf_counter() - t_start > time_budget_s:
            attempts.append(CutAttempt(i, f"stopped: the time budget of {time_budget_s:g} s is spent"))
            break
        if not np.linalg.norm(d) > 0:
            attempts.append(CutAttempt(i, "skipped: zero direction"))
            continue
        d = d / np.linalg.norm(d)
        dup = next((j for j, e in seen if abs(float(d @ e)) >= cos_dup), None)
        if dup is not None:
            attempts.append(CutAttempt(i, f"skipped: same plane as direction {dup}"))
            continue
        seen.append((i, d))
        if len(seen) <= start:
            attempts.append(CutAttempt(i, f"skipped: start at distinct plane {start}"))
            continue
        why = precheck(d) if precheck is not None else None
        if why:
            attempts.append(CutAttempt(i, f"skipped: {why}"))
            continue
        n_cuts += 1
        t0 = time.perf_counter()
        p0 = point(d) if callable(point) else point
        try:
            result = cut_level(*outer, children, d, p0, mm_per_unit, face_budget, tol, min_gap_mm=min_gap_mm)
        except (NestingError, BudgetError, MeshError) as exc:
            if getattr(exc, "outer_cut", False):  # convex cavities would not change the outer's own cut
                attempts.append(CutAttempt(i, str(exc), time.perf_counter() - t0))
                continue
            try:  # the same plane with convex cavities, which part cleanly
                result = cut_level(*outer, children, d, p0, mm_per_unit, face_budget, tol, hull_cavities=True,
                                   min_gap_mm=min_gap_mm)
            except (NestingError, BudgetError, MeshError) as hull_exc:
                why = f"{exc}; with convex cavities: {hull_exc}"
                result = None
                if min_gap_mm is not None and len(children) > 1:  # cavities at the paper's gap, close ones shared
                    try:
                        result = cut_level(*outer, children, d, p0, mm_per_unit, face_budget, tol, hull_cavities=True,
                                           min_gap_mm=min_gap_mm, shared_cavities=True)
                    except (NestingError, BudgetError, MeshError) as shared_exc:
                        why += f"; with shared cavities: {shared_exc}"
                if result is None:
                    attempts.append(CutAttempt(i, why, time.perf_counter() - t0))
                    continue
        t1 = time.perf_counter()
        why = accept(result) if accept is not None else None
        attempts.append(CutAttempt(i, why or "ok", t1 - t0, time.perf_counter() - t1))
        if not why:
            return result, attempts
    told = "; ".join(f"[{a.rank}] {a.reason}" for a in attempts if not a.reason.startswith("skipped: start"))
    raise NestingError(f"no valid cut in {n_cuts} attempts: {told}", "cut")
