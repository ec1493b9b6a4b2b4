"""The batched obstacle tests (tasks/print/obstacles.py) against the placer's own one-by-one test, and the free
sheet space's cheapest-first search against the plain search it replaces: the same answers, to the bit."""

from __future__ import annotations

import numpy as np
import pytest

import nestcraft.tasks.print.free_space as free_space
from nestcraft.tasks.print.free_space import SheetSpace, leader_lines
from nestcraft.tasks.print.labels import Label, Placer, Request, _segment_box, frame, ink_box


def _crowded(seed: int, n: int = 120, leaders: bool = True, removed: int = 20) -> Placer:
    """A placer with n labels (sizes 4-10 pt, any angle) in a 60 mm square, some with leaders, some removed."""
    rng = np.random.default_rng(seed)
    placer, rows = Placer(), []
    for k in range(n):
        x, y = rng.uniform(0.0, 60.0, 2)
        leader = None
        if leaders and k % 3 == 0:
            end = rng.uniform(-10.0, 70.0, 2)
            leader = ((float(x) + 1.0, float(y)), (float(end[0]), float(end[1])))
        lab = Label(str(rng.integers(1, 9999)), float(x), float(y), float(rng.choice([0.0, rng.uniform(-90, 90)])),
                    float(rng.uniform(4.0, 10.0)), leader=leader)
        rows.append(placer.add(lab))
    for k in rng.choice(n, removed, replace=False):
        placer.remove(rows[int(k)])
    return placer


def _scalar_box_free(placer: Placer, c, a: float, b: float, angle: float) -> bool:
    u, v = frame(angle)
    return not placer._hits(c, u, v, a, b, leader=False)


def _scalar_leader_free(placer: Placer, line: np.ndarray) -> bool:
    lc, lu, la = _segment_box(line)
    return not placer._hits(lc, lu, np.array([-lu[1], lu[0]]), la, 0.0, leader=True)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_boxes_free_equals_the_placer_one_by_one(seed):
    rng = np.random.default_rng(100 + seed)
    placer = _crowded(seed)
    x0, y0, x1, y1 = ink_box("123", 6.0)
    a, b = 0.5 * (x1 - x0), 0.5 * (y1 - y0)
    centres = rng.uniform(-5.0, 65.0, (3000, 2))
    angles = rng.choice([0.0, 37.5, -61.25], 3000)
    got = placer.boxes_free(centres, a, b, angles)
    want = np.array([_scalar_box_free(placer, c, a, b, t) for c, t in zip(centres, angles.tolist(), strict=True)])
    assert np.array_equal(got, want)
    assert 0.1 < want.mean() < 0.9  # both answers are exercised


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_leaders_free_equals_the_placer_one_by_one(seed):
    rng = np.random.default_rng(200 + seed)
    placer = _crowded(seed)
    starts = rng.uniform(-5.0, 65.0, (2000, 2))
    ends = starts + rng.normal(0.0, 12.0, (2000, 2)) * rng.choice([0.0, 1.0], (2000, 1), p=[0.05, 0.95])
    lines = np.stack([starts, ends], axis=1)  # some of no length
    got = placer.leaders_free(lines)
    want = np.array([_scalar_leader_free(placer, line) for line in lines])
    assert np.array_equal(got, want)
    assert 0.1 < want.mean() < 0.9


def test_boxes_touching_at_the_gap_are_decided_as_the_placer_does():
    """Boxes set exactly GAP_MM (and one unit in the last place either side) from a placed box, along its axes
    and corner to corner: the batch answers as the one-by-one test at each."""
    placer = Placer()
    placer.add(Label("88", 10.0, 10.0, 0.0, 8.0))
    x0, y0, x1, y1 = ink_box("88", 8.0)
    a, b = 0.5 * (x1 - x0), 0.5 * (y1 - y0)
    centres = []
    for dx, dy in ((2 * a + 0.35, 0.0), (0.0, 2 * b + 0.35), (2 * a + 0.35, 2 * b + 0.35)):
        for k in (-1, 0, 1):
            centres.append((np.nextafter(10.0 + dx, np.inf * k) if k else 10.0 + dx,
                            np.nextafter(10.0 + dy, np.inf * k) if k else 10.0 + dy))
    centres = np.array(centres)
    got = placer.boxes_free(centres, a, b, np.zeros(len(centres)))
    want = np.array([_scalar_box_free(placer, c, a, b, 0.0) for c in centres])
    assert np.array_equal(got, want) and want.any() and not want.all()


def _plain_place(space: SheetSpace, placer: Placer, centres, a, b, angles, anchors):
    """The search SheetSpace.place ran before: every place held, leaders and clearance computed up front,
    then one by one against the placer, clear leaders first (FREE_TRIES per pass)."""
    keep = space.holds(centres, a, b, angles)
    centres, angles, anchors = centres[keep], angles[keep], anchors[keep]
    if not len(centres):
        return None
    lines = leader_lines(centres, a, b, angles, anchors)
    clear = space.clear_lines(lines)
    for strict in (True, False):
        tries = 0
        for c, angle, line, ok in zip(centres, angles.tolist(), lines, clear, strict=True):
            if ok != strict:
                continue
            if tries == free_space.FREE_TRIES:
                break
            tries += 1
            if placer.free(c, a, b, angle, line):
                return float(c[0]), float(c[1]), angle, tuple(map(tuple, line.tolist()))
    return None


@pytest.mark.parametrize("tries", [1000, 40, 3])
def test_the_free_space_search_finds_what_the_plain_search_finds(monkeypatch, tries):
    """Random crowded pages: faces as obstacles, labels placed, candidate places in a fixed order; with few
    tries per pass too, so that answers past FREE_TRIES (the counting of the places before them) are hit."""
    monkeypatch.setattr(free_space, "FREE_TRIES", tries)
    rng = np.random.default_rng(7)
    found = 0
    for trial in range(12):
        faces = []
        for _ in range(60):
            p = rng.uniform(0.0, 60.0, 2)
            faces.append(p + rng.normal(0.0, 3.0, (3, 2)))
        space = SheetSpace(faces, (-10.0, -10.0, 70.0, 70.0))
        placer = _crowded(trial, n=120 + 20 * trial, removed=5)
        x0, y0, x1, y1 = ink_box("42", 5.5)
        a, b = 0.5 * (x1 - x0), 0.5 * (y1 - y0)
        for _ in range(6):
            anchor = rng.uniform(0.0, 60.0, 2)
            centres = anchor + rng.normal(0.0, 15.0, (1500, 2))
            order = np.argsort(np.hypot(*(centres - anchor).T), kind="stable")
            centres = centres[order]
            angles = rng.choice([0.0, float(rng.uniform(-90, 90))], len(centres))
            anchors = np.broadcast_to(anchor, centres.shape).copy()
            want = _plain_place(space, placer, centres, a, b, angles, anchors)
            got = space._first_free(placer, centres, a, b, angles, anchors)
            if got is not None:
                c, angle, line = got
                got = float(c[0]), float(c[1]), angle, tuple(map(tuple, line.tolist()))
            assert got == want
            found += want is not None
    assert 5 < found < 72  # found and not found both happen


def test_sheet_space_place_keeps_its_answers_on_a_crowded_edge():
    """A whole request through SheetSpace.place: the number beside its edge, clear of a face across it."""
    tiny = np.array([[0.0, 0.0], [4.0, 0.0], [2.0, 2.5]])
    across = np.array([[-3.0, -1.2], [7.0, -1.2], [7.0, -12.0], [-3.0, -12.0]])
    space = SheetSpace([tiny, across], (-40.0, -40.0, 40.0, 40.0))
    req = Request(("100",), (7.8,), (0.0,), [tiny], np.array([2.0, 0.0]), np.array([2.0, 0.0]),
                  outside=(tiny[[0, 1]],))
    placer = Placer()
    first = space.place(placer, req)
    assert first is not None and first.leader is not None
    placer.add(first)
    second = space.place(placer, req)  # the first place is taken now: the next one, also free
    assert second is not None and (second.x, second.y) != (first.x, first.y)
    x0, y0, x1, y1 = ink_box("100", 7.8)
    assert placer.free(np.array([second.x, second.y]), 0.5 * (x1 - x0), 0.5 * (y1 - y0), second.angle_deg,
                       np.array(second.leader))
