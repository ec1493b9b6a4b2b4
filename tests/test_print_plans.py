"""Sheet plans stored once (`tasks/print/plans.py`) draw exactly what plans made on the spot draw.

The stored plans must come back field for field (arrays bit for bit, labels with the same Python floats), and
the PDF, the SVG sheets and the filter previews drawn from them must be byte-identical to those that plan each
page themselves: the build plans once and hands the plans to all three.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nestcraft.net import net_to_dataset
from nestcraft.store import Store
from nestcraft.tasks.print.filter_previews import filter_preview_pngs
from nestcraft.tasks.print.layout import layout
from nestcraft.tasks.print.pdf import write_pdf
from nestcraft.tasks.print.plans import load_plans, plan_sheets, plans_dataset, plans_from_dataset
from nestcraft.tasks.print.sheet import sheet_plans
from nestcraft.tasks.print.svg import sheet_svgs
from tests.test_layout import EXTENT, pieces


@pytest.fixture(scope="module")
def net():
    n = layout(pieces(), "A4", size_mm=100.0, model_extent=EXTENT)
    assert len(n.pages) == 2
    return n


def _same(a, b) -> None:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y), f.name
        elif f.name == "faces":
            assert [k for k, _ in x] == [k for k, _ in y], f.name
            assert all(u.dtype == v.dtype and np.array_equal(u, v) for (_, u), (_, v) in zip(x, y, strict=True))
        elif f.name == "tabs":
            assert len(x) == len(y) and all(u.shape == v.shape and np.array_equal(u, v)
                                            for u, v in zip(x, y, strict=True))
        else:
            assert x == y and type(x) is type(y), f.name
            if isinstance(x, tuple):  # labels: the same types, so the same text when formatted
                assert [repr(u) for u in x] == [repr(v) for v in y], f.name


def test_stored_plans_come_back_field_for_field(net, tmp_path):
    plans = sheet_plans(net)
    assert sum(len(p.numbers) for p in plans) > 20 and all(p.names for p in plans)
    store = Store(str(tmp_path / "store.zarr"))
    ref, created = store.put("plan", plans_dataset(plans))
    assert created
    back = plans_from_dataset(store.get(ref))
    assert len(back) == len(plans)
    for a, b in zip(plans, back, strict=True):
        _same(a, b)
    assert all(p.codes is back[0].codes for p in back)  # one code table, as sheet_plans shares it
    assert store.put("plan", plans_dataset(back)) == (ref, False)  # same plans, same artifact


def test_drawn_from_stored_plans_equals_drawn_fresh(net, tmp_path):
    store = Store(str(tmp_path / "store.zarr"))
    net_ref, _ = store.put("net", net_to_dataset(net))
    result = plan_sheets.fn(net_ref=net_ref, store_url=store.url)
    assert result["sheets"] == len(net.pages)
    plans = load_plans(store, result["ref"])
    fresh, stored = tmp_path / "fresh.pdf", tmp_path / "stored.pdf"
    write_pdf(net, fresh, "Plans")
    write_pdf(net, stored, "Plans", plans=plans)
    assert fresh.read_bytes() == stored.read_bytes()
    assert sheet_svgs(net) == sheet_svgs(net, plans=plans)
    assert filter_preview_pngs(net, {}, ["red"], part="sheets", dpi=40) == \
        filter_preview_pngs(net, {}, ["red"], part="sheets", dpi=40, plans=plans)
    assert load_plans(store, None) is None
