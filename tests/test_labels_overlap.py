"""The label overlap test (Placer._hits) against a plain separating-axis test, and sheet plans made together."""

from __future__ import annotations

import numpy as np

from nestcraft.tasks.print.labels import GAP_MM, Label, Placer, frame, ink_box
from nestcraft.tasks.print.layout import layout
from nestcraft.tasks.print.sheet import sheet_plan, sheet_plans
from tests.test_netcheck import box_net, tetra_net


def _sat_hit(c, u, v, a, b, other) -> bool:
    """Whether two oriented boxes come within GAP_MM: no axis of either separates them by GAP_MM."""
    oc, ou, ov, oa, ob = other
    d = np.asarray(oc) - np.asarray(c)
    for n in (u, v, ou, ov):
        reach = (a * abs(n @ u) + b * abs(n @ v) + oa * abs(n @ ou) + ob * abs(n @ ov))
        if abs(d @ n) >= reach + GAP_MM:
            return False
    return True


def test_the_overlap_test_is_the_separating_axis_test():
    rng = np.random.default_rng(11)
    placer, boxes = Placer(), []
    for k in range(40):
        lab = Label(str(k), *rng.uniform(0.0, 60.0, 2), float(rng.uniform(-90.0, 90.0)), 8.0)
        placer.add(lab)
        x0, y0, x1, y1 = ink_box(lab.text, lab.size_pt)
        boxes.append(((lab.x, lab.y), *frame(lab.angle_deg), 0.5 * (x1 - x0), 0.5 * (y1 - y0)))
    hits = 0
    for _ in range(400):
        c, angle = rng.uniform(-5.0, 65.0, 2), float(rng.uniform(-90.0, 90.0))
        a, b = rng.uniform(0.2, 4.0, 2)
        u, v = frame(angle)
        want = any(_sat_hit(c, u, v, a, b, box) for box in boxes)
        assert placer.free(c, a, b, angle) is (not want)
        hits += want
    assert 50 < hits < 350  # both answers are exercised


def test_sheet_plans_together_equal_each_page_alone():
    pieces = [box_net((20.0 + 3 * k, 30.0, 15.0 + k), (1, 2, 1), f"box{k}") for k in range(6)]
    pieces += [tetra_net(25.0 + 4 * k, f"tet{k}") for k in range(6)]
    net = layout(pieces, "148x210", 60.0, 100.0)
    assert len(net.pages) >= 2
    together = sheet_plans(net)
    for k, plan in enumerate(together):
        alone = sheet_plan(net, k)
        assert plan.numbers == alone.numbers and plan.names == alone.names
        assert np.array_equal(plan.cut, alone.cut) and plan.piece_names == alone.piece_names
    assert [p.page for p in sheet_plans(net, [1])] == [1]
    for full, bare in zip(together, sheet_plans(net, labels=False), strict=True):  # the drawing without its text
        assert bare.numbers == () and bare.names == () and bare.piece_names == full.piece_names
        assert all(np.array_equal(getattr(bare, f), getattr(full, f)) for f in ("cut", "mountain", "valley", "flat"))
        assert all(np.array_equal(a[1], b[1]) for a, b in zip(bare.faces, full.faces, strict=True))
        assert all(np.array_equal(a, b) for a, b in zip(bare.tabs, full.tabs, strict=True))
