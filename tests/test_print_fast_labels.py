"""The faster label placement (tasks/print/labels.py) against the code it replaces: the placer's kept per-item
terms (`Placer._box_hits`), the feasible polygons and candidates on Python floats and the region rows answer as the
former functions did, to the bit."""

from __future__ import annotations

import numpy as np
import pytest

from nestcraft.tasks.print import labels
from nestcraft.tasks.print.labels import CLEAR_MM, Placer, _inward, _nearest_in, frame, ink_box
from tests.test_print_fast_snapshot import _label


def _former_feasible(region: np.ndarray, a: float, b: float, angle_deg: float, clear: float) -> np.ndarray:
    """The former `feasible_centres`: numpy scalars throughout."""
    u, up = frame(angle_deg)
    poly = [tuple(map(float, q)) for q in np.asarray(region, float)]
    pts, normals = _inward(np.asarray(region, float))
    for (px, py), (nx, ny) in zip(pts.tolist(), normals.tolist(), strict=True):
        poly = labels._clip(poly, px, py, nx, ny, clear + a * abs(nx * u[0] + ny * u[1]) + b * abs(nx * up[0]
                                                                                                   + ny * up[1]))
        if len(poly) < 3:
            return np.zeros((0, 2))
    return np.array(poly)


def _former_candidates(poly: np.ndarray, target: np.ndarray) -> list[tuple[float, float]]:
    """The former `_candidates`: one numpy hypot per candidate."""
    pts = [tuple(map(float, p)) for p in poly]
    n = len(pts)
    tx, ty = float(target[0]), float(target[1])
    mids = [(0.5 * (pts[i][0] + pts[(i + 1) % n][0]), 0.5 * (pts[i][1] + pts[(i + 1) % n][1])) for i in range(n)]
    centre = (sum(p[0] for p in pts) / n, sum(p[1] for p in pts) / n)
    cands = [_nearest_in(pts, tx, ty), centre, *mids, *pts]
    order = sorted(range(len(cands)), key=lambda i: (round(float(np.hypot(cands[i][0] - tx, cands[i][1] - ty)), 6),
                                                     i))
    return [cands[i] for i in order]


def _polygons(seed: int, n: int) -> list[np.ndarray]:
    """Convex polygons of 3 to 8 corners, both windings, 0.5 to 60 mm, some with a repeated corner."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        m = int(rng.integers(3, 9))
        phi = np.sort(rng.uniform(0.0, 2 * np.pi, m))
        poly = np.column_stack([np.cos(phi), np.sin(phi)]) * rng.uniform(0.5, 60.0) + rng.uniform(-200, 300, 2)
        if k % 2:
            poly = poly[::-1].copy()
        if k % 7 == 0:
            poly[1] = poly[0]
        out.append(poly)
    return out


def test_edge_rows_are_the_former_inward_rows():
    for poly in _polygons(0, 3000):
        pts, normals = _inward(poly)
        assert labels._edge_rows(poly) == [(*p, *q) for p, q in zip(pts.tolist(), normals.tolist(), strict=True)]


def test_feasible_polygons_and_candidates_are_the_former_ones():
    rng = np.random.default_rng(1)
    seen = {True: 0, False: 0}
    for poly in _polygons(2, 1500):
        a, b = float(rng.uniform(0.3, 12.0)), float(rng.uniform(0.3, 3.0))
        angle = float(rng.choice([0.0, rng.uniform(-90.0, 90.0)]))
        want = _former_feasible(poly, a, b, angle, CLEAR_MM)
        got = labels.feasible_centres(poly, a, b, angle, CLEAR_MM)
        assert np.array_equal(got, want) and got.shape == want.shape
        fixed = labels._feasible_of(poly.tobytes(), poly.shape, a, b, angle)
        seen[fixed is not None] += 1
        assert (fixed is None) == (len(want) == 0)
        if fixed is not None:
            for target in (poly.mean(axis=0), poly[0], poly.mean(axis=0) + rng.normal(0.0, 30.0, 2)):
                assert labels._ordered(fixed, target) == _former_candidates(want, target)
                assert labels._candidates(want, target) == _former_candidates(want, target)
    assert seen[True] > 100 and seen[False] > 100  # both answers are exercised


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_box_hits_answers_as_hits_while_the_placer_grows(seed):
    """The kept terms stay right as labels are added and removed between the tries (the terms of an item never
    change; a removed one no longer counts)."""
    rng = np.random.default_rng(seed)
    placer, rows = Placer(), []
    answers = []
    for _ in range(6):
        for k in range(30):
            rows.append(placer.add(_label(rng, k)))
        for k in rng.choice(len(rows), 4, replace=False):
            placer.remove(rows[int(k)])
        for text, size, angle in (("12", 6.0, 0.0), ("H1 7", 5.1, 33.0), ("8", 9.0, -71.5)):
            x0, y0, x1, y1 = ink_box(text, size)
            a, b = 0.5 * (x1 - x0), 0.5 * (y1 - y0)
            u, v = frame(angle)
            test = placer._box_hits(u, v, a, b)
            for c in rng.uniform(-5.0, 65.0, (150, 2)):
                cx, cy = float(c[0]), float(c[1])
                want = placer._hits(np.array([cx, cy]), u, v, a, b, leader=False)
                assert test(cx, cy) == want
                answers.append(want)
    assert 0.1 < np.mean(answers) < 0.9
