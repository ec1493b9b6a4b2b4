"""The plane search tried in worker processes chooses what the one-by-one search chooses.

`search_planes` with a 2-process pool (`nestcraft.workers.submit`) runs up to two planes at once; the
chosen cut, the attempts listed before it and the error when none works must equal the serial search's.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import pytest

from nestcraft.errors import NestingError
from nestcraft.tasks.cut.attempts import DROPPED, candidates, try_plane
from nestcraft.tasks.cut.envelope import CutResult
from nestcraft.tasks.cut.plane_search import search_planes
from nestcraft.tasks.papermesh.approximate import approximate
from nestcraft.workers import step_workers, submit, width
from tests.test_cut import MM, bumpy, centroid_of, ellipsoid

BUDGET = 80  # a coarse outer: every plane cuts in a second or two
DIRECTIONS = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.1, 0.3, 1.0], [0.3, -0.2, 1.0], [-0.3, 0.1, 1.0],
                       [0.2, 0.2, 1.0], [-0.2, -0.25, 1.0]])


@dataclass(frozen=True)
class Reject:
    """Reject the planes of the given normals, accept the others (picklable: it runs in a worker), keeping
    the piece count so the test sees that what `accept` returns comes back from the worker."""

    normals: tuple[tuple[float, float, float], ...] = ()
    everything: bool = False

    def __call__(self, result: CutResult) -> tuple[str | None, int]:
        n = result.plane.normal
        hit = self.everything or any(np.allclose(n, m, atol=1e-9) for m in self.normals)
        return (f"rejected (test): {np.round(n, 3).tolist()}" if hit else None), len(result.pieces)


@cache
def _coarse_outer() -> tuple[np.ndarray, np.ndarray]:
    """The 80-face papermesh of the bumpy outer, computed once per process (2.8 CPU s): test_plane_jobs,
    test_plane_reserve and test_cut_fast_stop cut the same one, and conftest keeps them on one xdist worker."""
    a = approximate(*bumpy((1.0, 0.9, 1.1)), BUDGET, MM)
    return a.vertices, a.faces


def coarse_outer() -> tuple[np.ndarray, np.ndarray]:
    """(V, F) of `_coarse_outer`, fresh copies (no test sees another's changes)."""
    V, F = _coarse_outer()
    return V.copy(), F.copy()


def two_children_level():
    """A coarse outer around two children: every plane cuts in a second or two."""
    V, F = coarse_outer()
    kids = [ellipsoid((0.32, 0.36, 0.42), (-0.42, 0.0, 0.0)), ellipsoid((0.3, 0.34, 0.4), (0.42, 0.05, 0.0))]
    return (V, F), kids


@pytest.fixture(scope="module")
def level():
    return two_children_level()


def _search(level, accept, max_attempts=8, parallel=False):
    outer, kids = level
    args = (outer, kids, DIRECTIONS, centroid_of(kids), MM, BUDGET, max_attempts)
    if not parallel:
        return search_planes(*args, accept=accept)
    with step_workers(2):
        assert width() == 2
        return search_planes(*args, accept=accept, submit=submit, window=width())


def _same(a, b):
    assert [(x.rank, x.reason) for x in a.attempts] == [(x.rank, x.reason) for x in b.attempts]
    assert a.kept == b.kept
    for p, q in zip(a.result.pieces, b.result.pieces, strict=True):
        assert p.name == q.name
        assert np.array_equal(p.vertices, q.vertices) and np.array_equal(p.faces, q.faces)


def test_parallel_search_chooses_the_serial_cut(level):
    """Two rejected planes before the accepted one: the pool computes them side by side (and one plane past
    the chosen one, dropped), the answer and the listed attempts are the serial ones."""
    order = [c for c in candidates(DIRECTIONS, level[1], centroid_of(level[1])) if c.skip is None]
    reject = Reject(tuple(tuple(c.direction) for c in order[:2]))
    serial = _search(level, reject)
    rejected = [a for a in serial.attempts if a.reason.startswith("rejected")]
    assert len(rejected) == 2 and serial.attempts[-1].ok and serial.kept == len(serial.result.pieces)
    assert serial.attempts[-1].rank == order[2].rank
    _same(serial, _search(level, reject, parallel=True))


def test_parallel_search_fails_as_the_serial_one(level):
    """No plane accepted within max_attempts: the same error, listing the same attempts."""
    errors = []
    for parallel in (False, True):
        with pytest.raises(NestingError, match="no valid cut in 3 attempts") as info:
            _search(level, Reject(everything=True), max_attempts=3, parallel=parallel)
        errors.append(str(info.value))
    assert errors[0] == errors[1] and errors[0].count("rejected (test)") == 3


def test_first_plane_accepted_in_parallel(level):
    serial = _search(level, None)
    assert serial.attempts[-1].ok and serial.kept is None
    _same(serial, _search(level, None, parallel=True))


def test_an_attempt_runs_only_while_its_token_exists(level, tmp_path):
    """The search drops the attempts it no longer needs by removing their token files: an attempt whose
    token is gone does no work; one whose token exists cuts and is tested."""
    outer, kids = level
    c = next(c for c in candidates(DIRECTIONS, kids, centroid_of(kids)) if c.skip is None)
    args = dict(outer=outer, children=kids, rank=c.rank, normal=c.direction, point=centroid_of(kids),
                mm_per_unit=MM, face_budget=BUDGET, accept=Reject())
    gone = try_plane(**args, token=str(tmp_path / "removed"))
    assert gone.result is None and gone.attempt.reason == DROPPED and gone.attempt.cut_s == 0
    (tmp_path / "kept").touch()
    kept = try_plane(**args, token=str(tmp_path / "kept"))
    assert kept.attempt.ok and kept.kept == len(kept.result.pieces) and kept.attempt.cut_s > 0


def test_a_failed_search_tells_each_reason_once_with_its_ranks():
    """Many planes failing for a few reasons: one clause per reason with its ranks (a few shown, then the
    count), so the message stays readable; a plane skipped as the same as another is grouped whatever it
    repeats, and planes skipped to reach the asked view are left out."""
    from nestcraft.tasks.cut.attempts import CutAttempt
    from nestcraft.tasks.cut.plane_search import attempts_told

    miss = "skipped: the plane misses child 'a', which would be sealed in one piece"
    attempts = ([CutAttempt(0, "skipped: start at distinct plane 2")]
                + [CutAttempt(r, miss) for r in range(1, 31)]
                + [CutAttempt(31, "skipped: same plane as direction 4"), CutAttempt(32, "cut: too thin"),
                   CutAttempt(33, "skipped: same plane as direction 9"), CutAttempt(34, "cut: too thin")])
    told = attempts_told(attempts, shown=5)
    assert told == (f"[1, 2, 3, 4, 5, ... (30 in all)] {miss}; "
                    "[31, 33] skipped: same plane as an earlier direction; [32, 34] cut: too thin")
