"""build_tree computes a boolean only for a solid minus one at least as large (the larger minus the smaller decides
nothing) and gives the tree, the touching shares and the errors of the all-pairs rule it replaces."""

from __future__ import annotations

import pytest

from nestcraft.errors import NestingError
from nestcraft.tasks.nesting import hierarchy
from nestcraft.tasks.nesting.hierarchy import MAX_OUTSIDE_SHARE, _bbox_overlap, build_tree, relate, to_manifold

from .conftest import icosphere


def _ball(r, c):
    return to_manifold(*icosphere(3, r, c))


def _all_pairs_tree(solids, touching):
    """The rule as it was: every bbox-overlapping ordered pair's boolean, then the same decisions."""
    names = list(solids)
    volume = {n: solids[n].volume() for n in names}
    boxes = {n: (solids[n].bounding_box()[:3], solids[n].bounding_box()[3:]) for n in names}
    parent = {}
    for a in names:
        enclosers, shares = [], {}
        for b in names:
            if a == b or not _bbox_overlap(*boxes[a], *boxes[b]):
                continue
            rel = relate(solids[a], solids[b])
            if rel.inside and volume[a] < volume[b]:
                enclosers.append(b)
            elif rel.disjoint or rel.inside or volume[a] > volume[b]:
                continue
            elif rel.residual <= MAX_OUTSIDE_SHARE:
                enclosers.append(b)
                shares[b] = rel.residual
            else:
                raise NestingError("intersect", a)
        parent[a] = min(enclosers, key=lambda n: volume[n]) if enclosers else None
        if parent[a] in shares:
            touching[a] = shares[parent[a]]
    return parent


SCENES = {
    "nested, siblings, touching": {
        "root": (100, (0, 0, 0)), "a": (50, (-40, 0, 0)), "b": (30, (50, 0, 0)), "a1": (12, (-55, 10, 0)),
        "a2": (12, (-25, -10, 0)), "b1": (10, (-30, 25, 0)), "t": (12, (69.5, 0, 0)), "other": (10, (0, 80, 0)),
    },
    "disjoint roots": {"l": (10, (-30, 0, 0)), "r": (10, (30, 0, 0)), "inner": (4, (30, 1, 0))},
    "equal volumes apart": {"p": (10, (-25, 0, 0)), "q": (10, (25, 0, 0)), "big": (60, (0, 0, 0))},
}


@pytest.mark.parametrize("scene", SCENES)
def test_same_tree_and_shares_as_all_pairs_with_fewer_booleans(scene, monkeypatch):
    solids = {n: _ball(r, c) for n, (r, c) in SCENES[scene].items()}
    want_touching: dict[str, float] = {}
    want = _all_pairs_tree(solids, want_touching)
    calls = []

    def counted(a, b):
        calls.append((a, b))
        return relate(a, b)

    monkeypatch.setattr(hierarchy, "relate", counted)
    touching: dict[str, float] = {}
    assert build_tree(solids, touching) == want
    assert touching == want_touching
    assert all(a.volume() <= b.volume() for a, b in calls)  # never a larger solid minus a smaller one
    if scene == "nested, siblings, touching":
        assert touching.keys() == {"t"} and want["t"] == "b"


def test_crossing_solids_still_refused_from_the_smaller_side():
    with pytest.raises(NestingError, match="'inner' pokes out of 'outer'"):
        build_tree({"outer": _ball(30, (0, 0, 0)), "inner": _ball(10, (26, 0, 0))})
    with pytest.raises(NestingError, match="'small' and 'large' overlap"):
        build_tree({"large": _ball(20, (10, 0, 0)), "small": _ball(19, (-10, 0, 0))})
