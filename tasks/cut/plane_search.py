"""The plane search of a level: the first plane, in the order of `attempts.candidates`, that cuts and is accepted.

Each plane is a cut (`attempts.cut_plane`) and then the poses of its test (`attempts.check_pose`), each its own
job. With several worker processes (`nestcraft.workers.submit`) up to `window` jobs run at once, chosen most
urgent first (`_Plan.ready`): the plane the answer waits for, its two poses side by side, then cuts offered
for a later search, then the planes after it, in search order. The answer is still the first
accepted plane in search order, with the same attempts (and the same reasons) listed before it, so a
parallel search and a serial one choose the same cut. Jobs that can no longer change the answer are
dropped (their token file is removed; they stop at their next phase or motion sample).

`PREFETCH` holds plane cuts offered ahead of their search (a nested level's first planes, offered while its
parent is searched): a running search with a worker to spare starts them rather than cut planes past the one
it is testing, and the later search that needs one takes its job. It caches a pure function, so it changes
no result, only when the work is done.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import tempfile
import threading
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import dataclass, field

import numpy as np

from nestcraft.errors import NestingError
from nestcraft.tasks.cut.attempts import (
    DROPPED,
    Accept,
    CutAttempt,
    Outcome,
    Posed,
    PoseOutcome,
    Whole,
    candidates,
    check_pose,
    counted,
    cut_plane,
)
from nestcraft.tasks.cut.envelope import CutResult
from nestcraft.tolerances import TOL
from nestcraft.workers import Job


def plane_call(outer: tuple[np.ndarray, np.ndarray], children: list[tuple[np.ndarray, np.ndarray]], rank: int,
               normal: np.ndarray, point: np.ndarray, mm_per_unit: float, face_budget: int, tol=TOL,
               min_gap_mm: float | None = None) -> dict:
    """The keyword arguments of the `cut_plane` call that cuts one plane (its token aside)."""
    return dict(outer=outer, children=children, rank=int(rank), normal=np.asarray(normal, float),
                point=np.asarray(point, float), mm_per_unit=mm_per_unit, face_budget=face_budget, tol=tol,
                min_gap_mm=min_gap_mm)


def plane_key(kwargs: dict) -> str:
    """A digest of a `cut_plane` call's arguments (its token aside): equal keys, equal outcomes."""
    h = hashlib.sha256()

    def add(x) -> None:
        if isinstance(x, np.ndarray):
            h.update(f"{x.dtype}{x.shape}".encode())
            h.update(np.ascontiguousarray(x).tobytes())
        elif isinstance(x, (list, tuple)):
            h.update(f"[{len(x)}".encode())
            for y in x:
                add(y)
        else:
            h.update(repr(x).encode())

    for k in sorted(kwargs):
        if k != "token":
            h.update(k.encode())
            add(kwargs[k])
    return h.hexdigest()


class Prefetch:
    """Plane cuts offered ahead of their search, started by a search with a worker to spare (see the module)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._sources: list[tuple[str, Callable[[], list[dict]]]] = []
        self._offered: list[tuple[str, str, dict]] = []
        self._jobs: dict[str, Job] = {}

    def offer(self, owner: str, source: Callable[[], list[dict]]) -> None:
        """Offer the `cut_plane` calls (keyword arguments, most wanted first) that `source()` gives for the
        search named `owner`; `source` is called only once a search has a worker to spare."""
        with self._lock:
            self._sources.append((owner, source))

    def withdraw(self, owner: str) -> None:
        """Withdraw what is offered for `owner` and not started: its own search has begun and cuts the rest."""
        with self._lock:
            self._sources = [(o, src) for o, src in self._sources if o != owner]
            self._offered = [(o, k, kw) for o, k, kw in self._offered if o != owner]

    def start(self, submit: Callable[[Callable, dict], Job]) -> Job | None:
        """Start the first offered call not started yet (None: nothing offered)."""
        with self._lock:
            while self._sources:
                owner, source = self._sources.pop(0)
                self._offered += [(owner, plane_key(kw), kw) for kw in source()]
            while self._offered:
                _, key, kwargs = self._offered.pop(0)
                if key not in self._jobs:
                    self._jobs[key] = job = submit(cut_plane, kwargs)
                    return job
        return None

    def claim(self, key: str) -> Job | None:
        """The started job of a call with this key, taken out (None: not started)."""
        with self._lock:
            return self._jobs.pop(key, None)

    def clear(self) -> None:
        """Forget every offer and started job (a build's end: what no search took is not needed)."""
        with self._lock:
            self._sources.clear()
            self._offered.clear()
            self._jobs.clear()


PREFETCH = Prefetch()


CUT = "cut"  # a plane's geometry phase, before its poses
IDLE_POLL_S = 0.05  # how often a search with speculative work waiting looks for an idle worker
RANKS_SHOWN = 12  # an error lists at most this many ranks per reason
SPECULATIVE = 3  # the urgency of what leads a later plane (`_Plan.ready`): an offered cut (`PREFETCH`) goes first


@dataclass
class _Plan:
    """The bookkeeping of a plane search: each plane's cut and poses as they come back, what was started and
    what runs. A plane *passes* once its cut worked and every pose stood; it is *known* once its record is
    complete (its cut failed, every pose stood, or one failed after all those before it stood)."""

    n: int
    poses: tuple[str, ...]
    cuts: dict[int, Outcome] = field(default_factory=dict)
    done: dict[int, dict[str, PoseOutcome]] = field(default_factory=dict)
    launched: set[tuple[int, str]] = field(default_factory=set)
    running: dict[tuple[int, str], tuple[Job, str | None]] = field(default_factory=dict)

    def _cut_ok(self, j: int) -> bool:
        return j in self.cuts and self.cuts[j].result is not None

    def passes(self, j: int) -> bool:
        got = self.done.get(j, {})
        return self._cut_ok(j) and all(n in got and got[n].stood for n in self.poses)

    def limit(self) -> int:
        """The first plane known to pass: nothing after it is needed."""
        return next((j for j in range(self.n) if self.passes(j)), self.n)

    def needed(self, j: int, phase: str) -> bool:
        """Whether a job can still change the answer: its plane is not past one that passes, and (a pose) no
        earlier pose of its plane failed. Once False, never True again."""
        if j > self.limit():
            return False
        got = self.done.get(j, {})
        earlier = self.poses[: self.poses.index(phase)] if phase != CUT else ()
        return not any(n in got and not got[n].stood for n in earlier)

    def known(self, j: int) -> bool:
        if j not in self.cuts:
            return False
        if self.cuts[j].result is None:
            return True
        got = self.done.get(j, {})
        for n in self.poses:
            if n not in got:
                return False
            if not got[n].stood:
                return True
        return True

    def decided(self) -> bool:
        """The answer is known: every plane up to the first that passes (or every plane) is known."""
        for j in range(self.n):
            if not self.known(j):
                return False
            if self.passes(j):
                return True
        return True

    def first_unknown(self) -> int:
        return next((j for j in range(self.n) if not self.known(j)), self.n)

    def reserved(self) -> int:
        """Workers kept free for the plane the answer waits for: while its cut runs, one for each of its poses
        after the first (the cut's own worker takes that one), so that all its poses start together the moment
        the cut ends, instead of one waiting behind a speculative job that started in the meantime (Colin27's
        head: its 3 s assembled pose waited 1 s behind an offered cut of the brain)."""
        first = self.first_unknown()
        if first >= self.n or (first, CUT) not in self.running:
            return 0
        return max(0, sum((first, n) not in self.launched for n in self.poses) - 1)

    def ready(self) -> list[tuple[int, int, str]]:
        """The jobs that may start as (urgency, plane, phase), most urgent first. A job *leads* its plane when
        it is the plane's cut or its first pose not yet known to stand; a later pose *trails* (it counts only
        if the one before it stands). Urgency, then plane order, then pose order:
        0. what leads the first plane not yet known (the one the answer waits for);
        1. what trails it (run beside the pose before it: each is its own world; dropped at once if that fails);
        2. (`PREFETCH`: cuts offered for a later search, which will need them; see `search_planes`)
        3. what leads a later plane (needed only if the planes before it fail);
        4. what trails a later plane."""
        first, jobs = self.first_unknown(), []
        for j in range(min(self.limit() + 1, self.n)):
            if (j, CUT) not in self.launched:
                jobs.append((0 if j == first else SPECULATIVE, j, -1, CUT))
                continue
            if not self._cut_ok(j):
                continue
            got = self.done.get(j, {})
            lead = next((k for k, n in enumerate(self.poses) if not (n in got and got[n].stood)), None)
            for k, n in enumerate(self.poses):
                if (j, n) in self.launched or not self.needed(j, n):
                    continue
                urgency = (0 if j == first else SPECULATIVE) + (k != lead)
                jobs.append((urgency, j, k, n))
        return [(u, j, n) for u, j, _, n in sorted(jobs)]

    def finished(self, j: int, phase: str, value: Outcome | PoseOutcome) -> None:
        if phase == CUT:
            if value.attempt.reason != DROPPED:
                self.cuts[j] = value
        elif value.value is not None or value.error is not None:
            self.done.setdefault(j, {})[phase] = value

    def outcome(self, j: int, test: Posed | None) -> Outcome:
        """A known plane's outcome, as `try_plane` would give it (check_s: the seconds of the poses judged)."""
        cut = self.cuts[j]
        if cut.result is None or test is None:
            return cut
        used = counted(self.poses, self.done[j])
        why, kept = test.judge(cut.result, {n: o.value for n, o in used.items()})
        seconds = sum(o.seconds for o in used.values())
        return Outcome(cut.result, CutAttempt(cut.attempt.rank, why or "ok", cut.attempt.cut_s, seconds), kept)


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
    idle: Callable[[], int] | None = None,
) -> PlaneSearch:
    """Cut along the first plane, in the order of `candidates`, that gives a valid and accepted cut; at most
    `max_attempts` planes are cut. `point` is the planes' point, or a function of the normal giving it (see
    `plane_point`); `min_gap_mm` is the cavities' smallest gap (see `cut_level`).

    `accept` is a `Posed` test (each pose a job) or a plain function (one job). `submit(fn, kwargs)` runs a
    job (`nestcraft.workers.submit`: in a worker process, so `accept` must then be picklable); up to `window`
    run at once, and offered cuts (`PREFETCH`) are taken and started. Without it, each runs here, one by one.
    `idle()` (`nestcraft.workers.idle`) says how many workers have nothing to do: speculative jobs (a later
    plane's, an offered cut) are sent only to an idle one, so that they never queue before a more urgent job
    of this search or of another step; None sends them whenever the window has room.

    Raises NestingError listing every reason when no attempted plane works.
    """
    visits = candidates(ranking_directions, children, point, start, precheck, limit=max(0, max_attempts))
    cut_at = [k for k, c in enumerate(visits) if c.skip is None]  # the walk ends at the last allowed cut

    test = accept if accept is None or isinstance(accept, Posed) else Whole(accept)
    width = max(1, int(window)) if submit is not None else 1
    tokens = tempfile.mkdtemp(prefix="nestcraft-planes-") if width > 1 else None
    plan = _Plan(len(cut_at), test.poses if test is not None else ())

    def launch(j: int, phase: str) -> None:
        plan.launched.add((j, phase))
        if phase == CUT:
            c = visits[cut_at[j]]
            fn, kwargs = cut_plane, plane_call(outer, children, c.rank, c.direction,
                                               point(c.direction) if callable(point) else point, mm_per_unit,
                                               face_budget, tol, min_gap_mm)
            ahead = PREFETCH.claim(plane_key(kwargs)) if tokens is not None else None
            if ahead is not None:  # cut already (or being cut) while an earlier search ran
                plan.running[(j, phase)] = (ahead, None)
                return
        else:
            fn, kwargs = check_pose, dict(accept=test, result=plan.cuts[j].result, pose=phase)
        if tokens is None:
            plan.running[(j, phase)] = (Job(value=fn(**kwargs)), None)
            return
        token = os.path.join(tokens, f"{j}-{phase}")
        open(token, "w").close()
        plan.running[(j, phase)] = (submit(fn, {**kwargs, "token": token}), token)

    spare: list[Job] = []  # offered cuts this search started for a later one (`PREFETCH`)
    try:
        while not plan.decided():
            for key, (_, token) in plan.running.items():  # what is no longer needed stops at its next check
                if token is not None and not plan.needed(*key) and os.path.exists(token):
                    os.remove(token)
            spare = [job for job in spare if not job.done()]
            blocked = False  # speculative work waits for an idle worker
            while (busy := sum(plan.needed(*key) for key in plan.running) + len(spare)) < width:
                nxt = next(iter(plan.ready()), None)
                if nxt is None or nxt[0] >= SPECULATIVE:  # an offered cut goes before this search's guesses
                    if busy + plan.reserved() >= width:  # kept for the poses of the cut that runs: no guess
                        break
                    if tokens is not None and idle is not None and idle() <= 0:
                        blocked = True
                        break
                    ahead = PREFETCH.start(submit) if tokens is not None else None
                    if ahead is not None:
                        spare.append(ahead)
                        continue
                if nxt is None:
                    break
                launch(*nxt[1:])
            if not plan.running:
                raise RuntimeError("plane search: nothing runs and the answer is not known")  # a bug, not input
            if not any(job.done() for job, _ in plan.running.values()):
                wait([job.future for job, _ in [*plan.running.values(), *((s, None) for s in spare)]],
                     timeout=IDLE_POLL_S if blocked else None, return_when=FIRST_COMPLETED)
            for key in [key for key, (job, _) in plan.running.items() if job.done()]:
                job, _ = plan.running.pop(key)
                plan.finished(*key, job.result())
    finally:  # the jobs still running are no longer needed: they stop at their next phase or motion sample
        for job, _ in plan.running.values():
            if job.future is not None:
                job.future.cancel()
        if tokens is not None:
            shutil.rmtree(tokens, ignore_errors=True)
    outcomes = {j: plan.outcome(j, test) for j in range(len(cut_at)) if plan.known(j)}
    chosen = next((j for j in range(len(cut_at)) if j in outcomes and outcomes[j].attempt.ok), None)
    attempts: list[CutAttempt] = []
    for k, c in enumerate(visits):
        if c.skip is not None:
            attempts.append(CutAttempt(c.rank, c.skip))
            continue
        j = cut_at.index(k)
        attempts.append(outcomes[j].attempt)
        if j == chosen:
            return PlaneSearch(outcomes[j].result, attempts, outcomes[j].kept)
    raise NestingError(f"no valid cut in {len(cut_at)} attempts: {attempts_told(attempts)}", "cut")


def attempts_told(attempts: list[CutAttempt], shown: int = RANKS_SHOWN) -> str:
    """Why each plane failed, one clause per distinct reason with the ranks it holds for, in the order the
    reasons first came (a heart's envelope had 240 directions skipped for six reasons: listed one by one, the
    message ran to 13,000 characters). Planes skipped to reach the asked view are left out."""
    by_reason: dict[str, list[int]] = {}
    for a in attempts:
        if a.reason.startswith("skipped: start"):
            continue
        reason = re.sub(r"^skipped: same plane as direction \d+$", "skipped: same plane as an earlier direction",
                        a.reason)
        by_reason.setdefault(reason, []).append(a.rank)
    clauses = []
    for reason, ranks in by_reason.items():
        listed = ", ".join(map(str, ranks[:shown])) + (f", ... ({len(ranks)} in all)" if len(ranks) > shown else "")
        clauses.append(f"[{listed}] {reason}")
    return "; ".join(clauses)

