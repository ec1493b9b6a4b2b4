"""The plane search judges the ranked directions only as far as it needs: the `limit`-th plane to cut.

`candidates(..., limit=k)` must be the full walk cut just after its k-th plane to cut (or the whole walk when
fewer planes cut), and must not place a plane (`point(d)`) beyond it; `LevelPlanes.point_for` places each
direction's plane once.
"""

from __future__ import annotations

import numpy as np
import pytest

from nestcraft.tasks.cut.attempts import candidates
from nestcraft.tasks.cut.even_planes import EVEN_SHARE, cut_shares, even_first, even_order
from nestcraft.tasks.cut.level_cut import level_planes
from tests.test_cut import ellipsoid


def _kids():
    return [ellipsoid((0.3, 0.3, 0.4), (-0.4, 0.0, 0.0)), ellipsoid((0.3, 0.3, 0.4), (0.45, 0.1, 0.2))]


def _directions(n: int, seed: int) -> np.ndarray:
    D = np.random.default_rng(seed).normal(size=(n, 3))
    D[3] = -D[1]  # a duplicate plane (d and -d)
    D[5] = 0.0  # a zero direction
    return D


def _walk(visits):
    return [(c.rank, tuple(np.round(c.direction, 12)), c.skip) for c in visits]


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("start", [0, 2])
def test_limited_walk_is_the_full_walk_cut_after_the_last_allowed_plane(seed, start):
    kids = _kids()
    D = _directions(40, seed)
    centre = np.array([0.0, 0.05, 0.1])

    def precheck(n):  # some planes passed over before cutting
        return "odd" if n[0] > 0.6 else None

    full = candidates(D, kids, centre, start, precheck)
    cut_at = [k for k, c in enumerate(full) if c.skip is None]
    assert len(cut_at) > 6 and any(c.skip for c in full)  # the cases below cut the walk short
    for limit in (1, 2, 6, len(cut_at), len(cut_at) + 3):
        limited = candidates(D, kids, centre, start, precheck, limit=limit)
        expect = full[: cut_at[limit - 1] + 1] if limit <= len(cut_at) else full
        assert _walk(limited) == _walk(expect)
    assert candidates(D, kids, centre, start, precheck, limit=0) == []


def test_even_order_is_even_first_and_places_only_what_is_walked():
    kids = _kids()
    D = _directions(30, 3)
    placed = []

    def point(d):
        placed.append(d)
        return np.array([0.0, 0.0, 0.35])  # off-centre: some planes cut a child near its tip

    order = list(even_order(D, kids, point))
    assert order == even_first(D, kids, point) and sorted(order) == list(range(len(D)))
    tip = np.array([0.0, 0.0, 0.35])
    late = [i for i, d in enumerate(D) if np.linalg.norm(d) > 0 and 0.0 < cut_shares(kids, d, tip) < EVEN_SHARE]
    assert 0 < len(late) < len(D) - 1  # some planes go last, not all
    assert order == [i for i in range(len(D)) if i not in late] + late
    placed.clear()
    first = next(even_order(D, kids, point))
    assert first == order[0] and first not in late
    assert len(placed) == sum(1 for d in D[: first + 1] if np.linalg.norm(d) > 0)  # judged: those up to it only


def test_level_planes_place_each_direction_once():
    outer = ellipsoid((1.0, 0.9, 1.1), (0.0, 0.0, 0.0))
    kids = dict(zip(("a", "b"), _kids(), strict=True))
    planes = level_planes(outer, kids, _directions(20, 1), 200.0, ground=-5.0)
    n = planes.directions[0]
    first = planes.point_for(n)
    assert planes.point_for(n.copy()) is first  # the same direction: placed once
    assert len(planes._points) == 1
    assert len(planes.calls(0, 3, 200.0, 80)) == 3
    every = level_planes(outer, kids, planes.directions, 200.0, ground=-5.0)
    assert len(every.calls(0, 100, 200.0, 80)) > 3
    assert len(planes._points) < len(every._points)  # three planes to cut: the rest of the ranking is not placed
