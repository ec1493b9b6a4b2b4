"""Packing: spectra shared between orderings change no placement; outlines are the union of the polygons."""

from __future__ import annotations

import numpy as np
import shapely

from nestcraft.tasks.print.packing import orientation, outline, pack


def test_shared_spectra_give_the_same_placements():
    rng = np.random.default_rng(2)
    shapes = [shapely.Polygon(rng.uniform(0.0, s, (3, 2))).convex_hull.buffer(2.0) for s in rng.uniform(20, 90, 14)]
    options = [[orientation(sh, a, 3.0) for a in (0.0, 0.7, np.pi / 2)] for sh in shapes]
    usables = [(10.0, 22.0, 200.0, 275.0), (10.0, 22.0, 287.0, 188.0)]
    orders = [list(range(14)), list(range(13, -1, -1)), [int(i) for i in rng.permutation(14)]]
    masks: dict = {}
    for prefer in (0, 1):
        for order in orders:
            assert pack(options, usables, 3.0, order, prefer, masks) == pack(options, usables, 3.0, order, prefer)
    assert masks  # the spectra were kept


def test_outline_is_the_union_of_mixed_polygons():
    tris = [np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]]), np.array([[10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])]
    tab = np.array([[10.0, 2.0], [14.0, 3.0], [14.0, 7.0], [10.0, 8.0]])
    shape = outline(tris + [tab, np.zeros((2, 2))] + tris[:1])  # a degenerate polygon is left out
    assert shape.equals(shapely.union_all([shapely.Polygon(p) for p in tris + [tab]]))
    assert abs(shape.area - (100.0 + 4.0 * 5.0)) < 1e-9
