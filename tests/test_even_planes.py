"""Planes that cut every child evenly are tried first (issue 12): a child cut near its tip rests in a shallow
bowl of the bottom piece when the lid is lifted, and tilts or rolls out of it."""

from __future__ import annotations

import numpy as np

from nestcraft.tasks.cut.envelope import plane_point
from nestcraft.tasks.cut.even_planes import EVEN_SHARE, cut_shares, even_first

from .conftest import icosphere


def staircase() -> list[tuple[np.ndarray, np.ndarray]]:
    """Three balls (radius 2) stepping up along x: a horizontal plane cuts the outer two near their poles, a plane
    tilted along the step cuts all three through their middles."""
    return [icosphere(1, 2.0, (x, 0.0, 0.3 * x)) for x in (-5.0, 0.0, 5.0)]


def test_uneven_planes_come_after_even_ones_in_rank_order():
    kids = staircase()
    centre = np.zeros(3)

    def point(n):
        return plane_point(kids, n, centre)

    flat, tilted, tilted_too = np.array([0.0, 0.0, 1.0]), np.array([-0.3, 0.0, 1.0]), np.array([-0.25, 0.1, 1.0])
    miss = np.array([1.0, 0.0, 0.0])  # x = 0 leaves the outer balls whole on either side
    assert 0.0 < cut_shares(kids, flat, point(flat)) < EVEN_SHARE  # the premise: flat cuts some ball near a pole
    assert cut_shares(kids, tilted, point(tilted)) > 0.45 and cut_shares(kids, tilted_too, point(tilted_too)) > 0.4
    assert cut_shares(kids, miss, point(miss)) < 0.0
    D = np.array([flat, miss, tilted, tilted_too, [0.0, 0.0, 0.0]])
    assert even_first(D, kids, point) == [1, 2, 3, 4, 0]  # flat goes last; the rest keep their ranks


def test_one_child_keeps_the_ranking():
    kids = [icosphere(1, 2.0)]
    D = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.3, 0.2, 1.0]])
    assert even_first(D, kids, np.zeros(3)) == [0, 1, 2]
