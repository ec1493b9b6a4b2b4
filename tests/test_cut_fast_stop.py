"""A plane search stops the stability test of a plane it no longer needs, without moving any result.

`check_stability(stop=...)` asks `stop` at every motion sample: while it says False the check is the one
without it (equal figures); once it says True the check ends with `Stopped`. `try_plane` hands a stoppable
`accept` (the cut step's `Stands`) a `stop` that says whether its token file is gone, and reports a stopped
test as DROPPED.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import ClassVar

import pytest

from nestcraft.tasks.cut.attempts import DROPPED, candidates, try_plane
from nestcraft.tasks.stability.assembly import Stopped, check_assembly, check_stability
from tests.test_cut import MM, centroid_of, ellipsoid
from tests.test_plane_search import BUDGET, coarse_outer
from tests.test_stability import hollow_box, inner_box


class Asks:
    """A `stop` that says True from its `after`-th call on (never, with None), counting its calls."""

    def __init__(self, after: int | None = None):
        self.after, self.calls = after, 0

    def __call__(self) -> bool:
        self.calls += 1
        return self.after is not None and self.calls >= self.after


def test_a_stop_that_never_fires_changes_nothing():
    bodies = hollow_box() + [inner_box()]
    plain = check_stability(bodies)
    asks = Asks()
    assert check_stability(bodies, stop=asks) == plain  # equal figures (wall time excluded)
    assert asks.calls == plain.steps // 4 + 1  # asked at every motion sample (every 4 steps) of the run


def test_a_stop_that_fires_ends_the_check():
    bodies = hollow_box() + [inner_box()]
    asks = Asks(after=10)
    with pytest.raises(Stopped):
        check_stability(bodies, stop=asks)
    assert asks.calls == 10  # no sample after it said stop
    with pytest.raises(Stopped):  # through both poses of a level
        check_assembly(bodies[:2], [bodies[2]], removed=["box/top"], stop=Asks(after=1))


@dataclass(frozen=True)
class RemovesToken:
    """A stoppable `accept` that removes its attempt's token (as the search does once it chose a plane) and
    then runs a stability check, which sees the token gone at its first sample."""

    token: str
    stoppable: ClassVar[bool] = True

    def __call__(self, result, stop=None):
        os.remove(self.token)
        res = check_stability(hollow_box() + [inner_box()], stop=stop)
        return None, res


@dataclass(frozen=True)
class Plain:
    """An `accept` that is not marked stoppable: it is called with the result only."""

    def __call__(self, result):
        return None, "kept"


@pytest.fixture(scope="module")
def plane():
    V, F = coarse_outer()  # approximate(*bumpy((1.0, 0.9, 1.1)), 80, MM), shared with the plane-search tests
    kids = [ellipsoid((0.32, 0.36, 0.42), (-0.42, 0.0, 0.0))]
    c = next(c for c in candidates([[0.0, 0.0, 1.0]], kids, centroid_of(kids)) if c.skip is None)
    return dict(outer=(V, F), children=kids, rank=c.rank, normal=c.direction,
                point=centroid_of(kids), mm_per_unit=MM, face_budget=BUDGET)


def test_a_dropped_planes_stability_test_stops(plane, tmp_path):
    token = tmp_path / "0"
    token.touch()
    out = try_plane(**plane, accept=RemovesToken(str(token)), token=str(token))
    assert out.result is None and out.kept is None and out.attempt.reason == DROPPED and out.attempt.cut_s > 0
    token.touch()  # not stoppable: called as before, with the result only
    kept = try_plane(**plane, accept=Plain(), token=str(token))
    assert kept.attempt.ok and kept.kept == "kept"
    serial = try_plane(**plane, accept=SeesStop())  # no token (a serial search): no stop either
    assert serial.attempt.ok and serial.kept is None


@dataclass(frozen=True)
class SeesStop:
    """A stoppable `accept` that keeps what `stop` says when it is called (None without a stop)."""

    stoppable: ClassVar[bool] = True

    def __call__(self, result, stop=None):
        return None, None if stop is None else stop()


def test_the_stop_says_whether_the_token_is_gone(plane, tmp_path):
    token = tmp_path / "1"
    token.touch()
    assert try_plane(**plane, accept=SeesStop(), token=str(token)).kept is False
