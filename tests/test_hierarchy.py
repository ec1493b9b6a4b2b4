"""Hierarchy detection: exact containment gives the right tree; intersecting structures are refused."""

from __future__ import annotations

import numpy as np
import pytest

from nestcraft.errors import NestingError
from nestcraft.tasks.nesting.hierarchy import build_tree, depth_order, depths, relate, to_manifold

from .conftest import icosphere


def _ball(r, c):
    return to_manifold(*icosphere(3, r, c))


def test_three_levels_several_children():
    solids = {
        "b1": _ball(10, (-30, 25, 0)), "root": _ball(100, (0, 0, 0)), "a": _ball(50, (-40, 0, 0)),
        "b": _ball(30, (50, 0, 0)), "a1": _ball(12, (-55, 10, 0)), "a2": _ball(12, (-25, -10, 0)),
        "b2": _ball(10, (50, 5, 5)), "other": _ball(10, (0, 80, 0)),
    }
    # b1 sits inside a, beside a1 and a2, not inside b.
    parent = build_tree(solids)
    assert parent == {"root": None, "a": "root", "b": "root", "a1": "a", "a2": "a", "b1": "a", "b2": "b",
                      "other": "root"}
    order = depth_order(parent)
    assert order.index("root") < order.index("a") < order.index("a1")
    assert depths(parent)["b2"] == 2


def test_disjoint_roots():
    parent = build_tree({"l": _ball(10, (-30, 0, 0)), "r": _ball(10, (30, 0, 0))})
    assert parent == {"l": None, "r": None}


def test_intersecting_structures_name_both():
    with pytest.raises(NestingError, match="'left' and 'right' intersect"):
        build_tree({"left": _ball(20, (-10, 0, 0)), "right": _ball(20, (10, 0, 0))})


def test_relation_residuals():
    inner, outer = _ball(10, (0, 0, 0)), _ball(20, (0, 0, 0))
    assert relate(inner, outer).inside and not relate(outer, inner).inside
    half = relate(_ball(10, (15, 0, 0)), outer)
    assert not half.inside and not half.disjoint and 0.05 < half.residual < 0.95
    assert relate(_ball(5, (50, 0, 0)), outer).disjoint
    assert np.isclose(relate(inner, outer).residual, 0.0, atol=1e-6)
