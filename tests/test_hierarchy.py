"""Hierarchy detection: exact containment gives the right tree; a touching nest (a shared wall, a little
overlap) still nests; intersecting structures are refused with who pokes out of whom and by how much."""

from __future__ import annotations

import numpy as np
import pytest

from nestcraft.errors import NestingError
from nestcraft.tasks.nesting.hierarchy import build_tree, depth_order, depths, relate, several_roots, to_manifold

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
    problem, source = several_roots(parent)  # which the build refuses: it opens one outermost shell
    assert source == "'l', 'r'" and problem.startswith("2 outermost groups: ")
    assert several_roots({"root": None, "a": "root", "b": "root"}) is None


def test_overlapping_structures_name_both_with_share_and_depth():
    with pytest.raises(NestingError, match=r"structures 'left' and 'right' overlap: 31\.\d% of 'left' lies inside "
                                           r"'right', up to 19\.\d mm deep.*move them apart"):
        build_tree({"left": _ball(20, (-10, 0, 0)), "right": _ball(20, (10, 0, 0))})


def test_a_structure_poking_out_of_a_larger_one_names_the_inner_first():
    """The smaller one pokes out (a quarter of it outside): the message says so, the right way round."""
    with pytest.raises(NestingError) as info:
        build_tree({"outer": _ball(30, (0, 0, 0)), "inner": _ball(10, (26, 0, 0))})
    problem = info.value.problem
    assert problem.startswith("structure 'inner' pokes out of 'outer': ")
    share = float(problem.split(": ")[1].split("%")[0])
    assert 20.0 < share < 50.0
    depth = float(problem.split("up to ")[1].split(" mm")[0])
    assert depth == pytest.approx(26 + 10 - 30, abs=0.3)  # the ball's far pole lies 6 mm outside
    assert "grow_mm: -7" in problem


def test_touching_nest_with_a_little_overlap_nests():
    """An inner ball whose side crosses its parent's wall by 1.5 mm: about 5 % outside, so it nests."""
    touching: dict[str, float] = {}
    parent = build_tree({"outer": _ball(30, (0, 0, 0)), "inner": _ball(12, (19.5, 0, 0))}, touching)
    assert parent == {"outer": None, "inner": "outer"}
    assert 0.005 < touching["inner"] < 0.2
    assert touching["inner"] == pytest.approx(relate(_ball(12, (19.5, 0, 0)), _ball(30, (0, 0, 0))).residual)


def test_relation_residuals():
    inner, outer = _ball(10, (0, 0, 0)), _ball(20, (0, 0, 0))
    assert relate(inner, outer).inside and not relate(outer, inner).inside
    half = relate(_ball(10, (15, 0, 0)), outer)
    assert not half.inside and not half.disjoint and 0.05 < half.residual < 0.95
    assert relate(_ball(5, (50, 0, 0)), outer).disjoint
    assert np.isclose(relate(inner, outer).residual, 0.0, atol=1e-6)
