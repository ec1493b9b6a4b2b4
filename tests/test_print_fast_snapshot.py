"""Snapshots of a growing placer (tasks/print/obstacles.py) extended by the new items instead of rebuilt: the
same arrays as a snapshot made afresh, and batch answers as the placer's one-by-one test at every step."""

from __future__ import annotations

import numpy as np
import pytest

from nestcraft.tasks.print import obstacles
from nestcraft.tasks.print.labels import Label, Placer, frame, ink_box


def _label(rng, k: int) -> Label:
    x, y = rng.uniform(0.0, 60.0, 2)
    leader = None
    if k % 3 == 0:
        end = rng.uniform(-10.0, 70.0, 2)
        leader = ((float(x) + 1.0, float(y)), (float(end[0]), float(end[1])))
    return Label(str(rng.integers(1, 9999)), float(x), float(y), float(rng.choice([0.0, rng.uniform(-90, 90)])),
                 float(rng.uniform(4.0, 10.0)), leader=leader)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_extended_snapshots_equal_fresh_ones_and_answer_as_the_placer(seed):
    rng = np.random.default_rng(seed)
    placer, rows = Placer(), []
    x0, y0, x1, y1 = ink_box("123", 6.0)
    a, b = 0.5 * (x1 - x0), 0.5 * (y1 - y0)
    extended = 0
    for _ in range(8):
        for k in range(int(rng.integers(1, 25))):
            rows.append(placer.add(_label(rng, k)))
        placer.remove(rows[int(rng.integers(len(rows)))])
        centres = rng.uniform(-5.0, 65.0, (400, 2))
        angles = rng.choice([0.0, 37.5, -61.25], 400)
        earlier = placer.snapshot
        got = placer.boxes_free(centres, a, b, angles)  # extends the snapshot of the step before
        extended += earlier is not None and placer.snapshot is not earlier
        want = []
        for c, t in zip(centres, angles.tolist(), strict=True):
            u, v = frame(t)
            want.append(not placer._hits(c, u, v, a, b, leader=False))
        assert np.array_equal(got, np.array(want))
        snap, fresh = placer.snapshot, obstacles.Snapshot(placer)
        for x, y in [*zip(snap.cols, fresh.cols, strict=True), (snap.leader, fresh.leader),
                     (snap.extent, fresh.extent), *zip(snap.grid, fresh.grid, strict=True),
                     *zip(snap.box_grid, fresh.box_grid, strict=True)]:
            assert x.dtype == y.dtype and np.array_equal(x, y)
        assert snap.reaches  # the batch's boxes' terms, on the extended columns
        for key, kept in snap.reaches.items():
            for x, y in zip(kept, obstacles._reaches(fresh.cols, *key), strict=True):
                assert np.array_equal(x, y)
    assert extended >= 6
