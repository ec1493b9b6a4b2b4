"""While the cut of the plane the answer waits for runs, no guess takes the workers its poses will need.

With 2 workers and a 2-pose test, the search sends the first plane's cut, and then nothing speculative (no later
plane's cut, no offered cut) until that cut is back: its two poses start together. Without the reserve, the idle
worker takes a guess and the plane's second pose waits behind it.
"""

from __future__ import annotations

from nestcraft.tasks.cut.plane_search import CUT, PREFETCH, _Plan, search_planes
from nestcraft.workers import step_workers
from tests.test_cut import MM, centroid_of
from tests.test_plane_jobs import TwoPoses, counting_submit, offered_calls
from tests.test_plane_search import BUDGET, DIRECTIONS, _same, _search, two_children_level


def test_reserved_counts_the_poses_after_the_first_while_the_cut_runs():
    plan = _Plan(3, ("opened", "assembled"))
    assert plan.reserved() == 0  # nothing runs
    plan.launched.add((0, CUT))
    plan.running[(0, CUT)] = (None, None)
    assert plan.reserved() == 1  # one worker for the second pose
    assert _Plan(3, ()).reserved() == 0  # no test: no poses to wait for


def test_nothing_speculative_is_sent_while_the_awaited_cut_runs():
    level = two_children_level()
    outer, kids = level
    test = TwoPoses()  # the first plane stands: its cut, then its two poses decide
    serial = _search(level, test, parallel=False)
    offered = offered_calls(level, slice(4, 6))
    sent = []
    counted = counting_submit(sent)
    PREFETCH.offer("inner level", lambda: offered)
    try:
        with step_workers(2):
            found = search_planes(outer, kids, DIRECTIONS, centroid_of(kids), MM, BUDGET, 8, accept=test,
                                  submit=counted, window=2, idle=lambda: 1)
        _same(serial, found)
        first = next(a.rank for a in serial.attempts if not a.reason.startswith("skipped"))
        assert sent[0] == ("cut_plane", first, None)
        assert sorted(sent[1:3], key=str) == [("check_pose", None, "first"), ("check_pose", None, "second")]
    finally:
        PREFETCH.clear()
