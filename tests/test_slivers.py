"""Cut pieces that are slivers are refused, and a touching child's cavity keeps its full gap away from the contact.

The real touching pair (fsaverage inner skull around the left pial, tests/test_touching.py) cut into a 4-face
bottom.2 of 31 mm^3 (0.02 % of the level), and its cavity's gap was halved everywhere because growing by the
full gap poked into the outer where the child touches it (envelope.MIN_PIECE_SHARE, envelope.ROOM_SHARE).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nestcraft.errors import NestingError
from nestcraft.meshcheck import mesh_report
from nestcraft.tasks.cut.envelope import (
    MIN_PIECE_SHARE,
    ROOM_SHARE,
    CutPiece,
    _validate,
    cavity_gaps,
    grow,
    grow_cavities,
)
from nestcraft.tasks.nesting.fit import min_distance
from nestcraft.tasks.nesting.proximity import point_mesh_distance
from nestcraft.tolerances import TOL

from .conftest import icosphere


def _piece(name: str, radius: float, centre) -> CutPiece:
    V, F = icosphere(2, radius, centre)
    return CutPiece(name, V, F, np.zeros(len(F), np.int64), mesh_report(V, F))


def _pieces(small_radius: float) -> list[CutPiece]:
    """Two 10 mm balls either side of the plane z = 0 and a third ball below it, of `small_radius`."""
    return [_piece("top", 10.0, (0, 0, 20)), _piece("bottom", 10.0, (0, 0, -20)),
            _piece("bottom.2", small_radius, (40, 0, -20))]


def test_a_plane_that_leaves_a_sliver_piece_is_refused_naming_it():
    pieces = _pieces(1.0)  # 0.05 % of the level
    total = sum(p.report.volume for p in pieces)
    assert pieces[2].report.volume < MIN_PIECE_SHARE * total
    with pytest.raises(NestingError, match=r"piece bottom\.2 is a sliver: 4 mm\^3 in 320 faces, 0\.05 % of the level "
                                           r"\(under 0\.5 %\)"):
        _validate(pieces, [], np.array([0.0, 0.0, 1.0]), 0.0, 1.0, TOL)


def test_a_small_piece_above_the_share_is_no_sliver():
    pieces = _pieces(4.0)  # 3 % of the level
    total = sum(p.report.volume for p in pieces)
    assert pieces[2].report.volume > MIN_PIECE_SHARE * total
    tol = dataclasses.replace(TOL, min_edge_mm=TOL.cut_min_edge_mm)  # a piece's limit, as cut_level sets it
    _validate(pieces, [], np.array([0.0, 0.0, 1.0]), 0.0, 2.0, tol)  # at 2 mm a unit every edge is over 2 mm


def test_a_touching_childs_cavity_keeps_the_full_gap_away_from_the_contact():
    """A 4 mm ball 0.05 mm from the inside of a 10 mm ball: its cavity is grown by the full 0.5 mm gap (not
    halved) except near the contact, where it keeps (1 - ROOM_SHARE) of the child's room to the outer."""
    OV, OF = icosphere(3, 10.0)
    V, F = icosphere(2, 4.0, (5.95, 0.0, 0.0))
    room = point_mesh_distance(V, OV, OF)[0]
    assert room.min() < 0.1  # the child nearly touches the outer
    gap = 0.5
    assert min_distance(*(grow(V, F, gap), F), OV, OF) == 0.0  # the full gap everywhere would poke out
    gaps, cavities = grow_cavities(OV, OF, [(V, F)], [gap])
    assert gaps == [gap]  # not halved
    G, GF = cavities[0]
    assert min_distance(G, GF, OV, OF) > 0.0 and min_distance(G, GF, V, F) > 0.0
    to_child = point_mesh_distance(G, V, F)[0]
    to_outer = point_mesh_distance(G, OV, OF)[0]
    assert (to_outer >= (1 - ROOM_SHARE) * room * (1 - 1e-9)).all()  # never closer to the outer than its share
    far = room > 2 * gap / ROOM_SHARE
    assert far.sum() > len(V) // 3
    assert to_child[far].min() >= 0.99 * gap  # the full gap away from the contact
    face_gap = point_mesh_distance(G[GF].mean(axis=1), V, F)[0]
    assert np.median(face_gap) >= 0.95 * gap


def test_the_gap_a_touching_child_gets_is_still_at_least_the_floor():
    """cavity_gaps gives the touching child the clamp's lower bound: the local cap, not the gap, handles the
    contact."""
    OV, OF = icosphere(3, 10.0)
    V, F = icosphere(2, 4.0, (5.95, 0.0, 0.0))
    (g,) = cavity_gaps(OV, OF, [(V, F)], 1.0, TOL, 0.5)
    gaps, _ = grow_cavities(OV, OF, [(V, F)], [g])
    assert gaps == [g] and g >= 0.5
