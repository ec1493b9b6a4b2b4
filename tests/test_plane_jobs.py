"""The plane search as jobs: a plane's cut and each pose of its test run on their own, in worker processes,
most urgent first, and cuts offered ahead (`PREFETCH`) are taken by the search that needs them.

Whatever runs when, the answer must be the one-by-one search's: the same chosen cut, the same attempts with
the same reasons, the same kept verdicts, and the same error when no plane works. A pose that a one-by-one
search would not have run (after an earlier pose failed) must not change the answer even when it raises.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from nestcraft.errors import MeshError, NestingError
from nestcraft.tasks.cut.attempts import candidates, try_plane
from nestcraft.tasks.cut.plane_search import (
    CUT,
    PREFETCH,
    SPECULATIVE,
    _Plan,
    plane_call,
    plane_key,
    search_planes,
)
from nestcraft.workers import step_workers, submit
from tests.test_cut import MM, centroid_of
from tests.test_plane_search import BUDGET, DIRECTIONS, _same, _search, two_children_level


@pytest.fixture(scope="module")
def level():
    return two_children_level()


@dataclass(frozen=True)
class Said:
    """One pose's result: whether it stood, and which pose said so."""

    stable: bool
    pose: str


def _hit(normal, normals) -> bool:
    return any(np.allclose(normal, m, atol=1e-9) for m in normals)


@dataclass(frozen=True)
class TwoPoses:
    """A picklable two-pose test: `first` fails on the planes in `fail_first`, `second` on those in
    `fail_second`, and `second` raises on those in `raise_second`."""

    fail_first: tuple = ()
    fail_second: tuple = ()
    raise_second: tuple = ()
    second_s: float = 0.0  # seconds the second pose takes (a slow pose leaves the other worker spare meanwhile)
    poses: ClassVar[tuple[str, ...]] = ("first", "second")

    def pose(self, result, name, stop=None) -> Said:
        n = result.plane.normal
        if name == "second" and self.second_s:
            time.sleep(self.second_s)
        if name == "second" and _hit(n, self.raise_second):
            raise MeshError("second pose cannot be built (test)", "plane")
        bad = self.fail_first if name == "first" else self.fail_second
        return Said(not _hit(n, bad), name)

    def judge(self, result, done) -> tuple[str | None, tuple]:
        failed = [n for n, r in done.items() if not r.stable]
        return (f"unstable (test): {failed}" if failed else None), tuple(done)


def offered_calls(level, which: slice) -> list[dict]:
    """`plane_call`s of the level's planes to cut, `which` of them: cuts to offer as another level's."""
    outer, kids = level
    return [plane_call(outer, kids, c.rank, c.direction, centroid_of(kids), MM, BUDGET)
            for c in candidates(DIRECTIONS, kids, centroid_of(kids)) if c.skip is None][which]


def counting_submit(sent: list):
    """`workers.submit` that notes each job sent as (function, plane rank, pose)."""
    def counted(fn, kwargs):
        sent.append((fn.__name__, kwargs.get("rank"), kwargs.get("pose")))
        return submit(fn, kwargs)

    return counted


def _order(level):
    return [tuple(c.direction) for c in candidates(DIRECTIONS, level[1], centroid_of(level[1])) if c.skip is None]


def test_poses_in_parallel_choose_the_serial_cut(level):
    """Plane 0 fails its first pose, plane 1 its second, plane 2 stands: the same answer and reasons."""
    order = _order(level)
    test = TwoPoses(fail_first=(order[0],), fail_second=(order[1],))
    serial = _search(level, test, parallel=False)
    reasons = [a.reason for a in serial.attempts if a.rank >= 0 and not a.reason.startswith("skipped")]
    assert reasons == ["unstable (test): ['first']", "unstable (test): ['second']", "ok"]
    assert serial.kept == ("first", "second")
    _same(serial, _search(level, test, parallel=True))


def test_a_pose_not_counted_may_raise(level):
    """Plane 0 fails its first pose and its second would raise: one pose at a time, the second is never run,
    so in parallel (where it may run beside the first) its error must not end the search."""
    order = _order(level)
    test = TwoPoses(fail_first=(order[0],), raise_second=(order[0],))
    serial = _search(level, test, parallel=False)
    assert serial.attempts[-1].ok and serial.attempts[-1].rank != serial.attempts[0].rank
    _same(serial, _search(level, test, parallel=True))


def test_a_counted_pose_that_raises_ends_the_search(level):
    order = _order(level)
    test = TwoPoses(raise_second=(order[0],))
    for parallel in (False, True):
        with pytest.raises(MeshError, match="second pose cannot be built"):
            _search(level, test, parallel=parallel)


def test_no_plane_stands_in_parallel_as_in_serial(level):
    order = _order(level)
    test = TwoPoses(fail_first=tuple(order[::2]), fail_second=tuple(order[1::2]))
    errors = []
    for parallel in (False, True):
        with pytest.raises(NestingError, match="no valid cut in 3 attempts") as info:
            _search(level, test, parallel=parallel, max_attempts=3)
        errors.append(str(info.value))
    assert errors[0] == errors[1]


def test_urgency_the_plane_waited_for_then_offers_then_later_planes():
    """With plane 0's first pose running and plane 1 cut: plane 0's second pose first (beside its first), then
    plane 1's first pose and plane 2's cut, both speculative (where an offered cut would go before them),
    then plane 1's second pose."""
    from nestcraft.tasks.cut.attempts import CutAttempt, Outcome

    plan = _Plan(3, ("first", "second"))
    plan.launched |= {(0, CUT), (1, CUT), (0, "first")}
    plan.cuts[0] = plan.cuts[1] = Outcome(object(), CutAttempt(0, "ok"))
    ready = plan.ready()
    assert [(j, n) for _, j, n in ready] == [(0, "second"), (1, "first"), (2, CUT), (1, "second")]
    assert [u for u, _, _ in ready] == [1, SPECULATIVE, SPECULATIVE, SPECULATIVE + 1]
    del plan.cuts[1]  # plane 1 still being cut
    assert [(j, n) for _, j, n in plan.ready()] == [(0, "second"), (2, CUT)]


def test_an_offered_cut_is_taken_by_the_search_that_needs_it(level):
    """A cut offered ahead and started by a search with a worker to spare is the very outcome the later
    search would have computed; the later search takes it instead of cutting again."""
    outer, kids = level
    c = next(c for c in candidates(DIRECTIONS, kids, centroid_of(kids)) if c.skip is None)
    call = plane_call(outer, kids, c.rank, c.direction, centroid_of(kids), MM, BUDGET)
    assert plane_key(call) == plane_key(dict(call, normal=np.array(c.direction)))
    assert plane_key(call) != plane_key(dict(call, rank=c.rank + 1))
    with step_workers(2):
        PREFETCH.offer("later", lambda: [call])
        job = PREFETCH.start(submit)
        assert job is not None and PREFETCH.start(submit) is None  # each offer starts once
        ahead = job.result()
        assert PREFETCH.claim(plane_key(call)) is job and PREFETCH.claim(plane_key(call)) is None
    here = try_plane(**call)
    assert ahead.attempt.reason == here.attempt.reason == "ok"
    for p, q in zip(ahead.result.pieces, here.result.pieces, strict=True):
        assert np.array_equal(p.vertices, q.vertices) and np.array_equal(p.faces, q.faces)
    PREFETCH.offer("later", lambda: [call])
    PREFETCH.withdraw("later")  # its own search began: nothing of it is started ahead any more
    with step_workers(2):
        assert PREFETCH.start(submit) is None
    PREFETCH.clear()


def test_a_search_with_offers_chooses_as_without(level):
    """A search that starts offered cuts for another level (here: its own planes, offered under another
    name) in its spare workers still chooses the serial answer, and the offers it started are the ones
    offered first."""
    outer, kids = level
    order = _order(level)
    test = TwoPoses(fail_first=(order[0], order[1]), second_s=1.0)  # the chosen plane's second pose holds one
    serial = _search(level, test, parallel=False)  # worker for a second: the other is spare, whatever the load
    calls = [plane_call(outer, kids, c.rank, c.direction, centroid_of(kids), MM, BUDGET)
             for c in candidates(DIRECTIONS, kids, centroid_of(kids)) if c.skip is None][4:6]
    PREFETCH.offer("other", lambda: calls)
    try:
        _same(serial, _search(level, test, parallel=True))
        started = [PREFETCH.claim(plane_key(kw)) for kw in calls]
        assert started[0] is not None  # a spare worker took the first offer
    finally:
        PREFETCH.clear()


def test_with_no_idle_worker_nothing_speculative_is_sent(level):
    """`idle` says no worker is free: only the jobs the answer waits for are sent (no later plane's cut, no
    offered cut), and the answer is the serial one."""
    outer, kids = level
    order = _order(level)
    test = TwoPoses(fail_first=(order[0],), fail_second=(order[1],))
    serial = _search(level, test, parallel=False)
    calls = offered_calls(level, slice(5, 6))
    sent = []
    counted = counting_submit(sent)
    PREFETCH.offer("other", lambda: calls)
    try:
        args = (outer, kids, DIRECTIONS, centroid_of(kids), MM, BUDGET, 8)
        with step_workers(2):
            found = search_planes(*args, accept=test, submit=counted, window=2, idle=lambda: 0)
        _same(serial, found)
        assert PREFETCH.claim(plane_key(calls[0])) is None  # never started
        tried = [a.rank for a in serial.attempts if not a.reason.startswith("skipped")]
        assert [r for name, r, _ in sent if name == "cut_plane"] == tried  # no plane past the chosen one
    finally:
        PREFETCH.clear()


def test_a_cut_stops_between_its_stages(level):
    """`cut_level(stop=...)` asks between its stages: a stop that never fires changes nothing, one that fires
    ends the cut with `Stopped` at the next stage (a dropped plane frees its worker within a stage)."""
    from nestcraft.errors import Stopped
    from nestcraft.tasks.cut.envelope import cut_level

    outer, kids = level
    c = next(c for c in candidates(DIRECTIONS, kids, centroid_of(kids)) if c.skip is None)
    args = (*outer, kids, c.direction, centroid_of(kids), MM, BUDGET)
    asked = []
    plain = cut_level(*args)
    quiet = cut_level(*args, stop=lambda: asked.append(1) and False)
    assert len(asked) >= 3  # the cavities, each section inserted, each repaired, the pieces
    for p, q in zip(plain.pieces, quiet.pieces, strict=True):
        assert np.array_equal(p.vertices, q.vertices) and np.array_equal(p.faces, q.faces)
    calls = []
    with pytest.raises(Stopped):
        cut_level(*args, stop=lambda: calls.append(1) or len(calls) >= 2)
    assert len(calls) == 2
