"""The net's two serial forms (nestcraft-net/1 JSON and the store Dataset) lose nothing."""

from __future__ import annotations

import numpy as np

from nestcraft.net import Net, net_from_dataset, net_to_dataset
from nestcraft.netcheck import check_net
from nestcraft.store import Store
from nestcraft.tasks.print.layout import layout

from .test_netcheck import box_net, tetra_net


def _same(a: Net, b: Net) -> None:
    assert a.pages == b.pages and len(a.pieces) == len(b.pieces)
    for p, q in zip(a.pieces, b.pieces, strict=True):
        assert (p.name, p.page) == (q.name, q.page)
        for field in ("vertices_3d", "faces_3d", "faces_2d", "cuts"):
            np.testing.assert_array_equal(getattr(p, field), getattr(q, field))
        assert [(t.edge, t.label) for t in p.tabs] == [(t.edge, t.label) for t in q.tabs]
        for t, u in zip(p.tabs, q.tabs, strict=True):
            np.testing.assert_array_equal(t.polygon, u.polygon)
        assert [(f.edge, f.kind, f.angle_deg) for f in p.folds] == [(f.edge, f.kind, f.angle_deg) for f in q.folds]


def test_dataset_round_trip_through_the_store(tmp_path):
    net = layout([box_net(), tetra_net()], paper="A4", model_extent=60.0, size_mm=60.0)
    assert check_net(net) == []
    store = Store(tmp_path / "s.zarr")
    ref, _ = store.put("net", net_to_dataset(net))
    back = net_from_dataset(store.get(ref))
    _same(net, back)
    assert back.margin_mm == net.margin_mm and back.size_mm == 60.0
    assert check_net(back) == []


def test_json_round_trip(tmp_path):
    net = layout([box_net()], paper="A3", model_extent=40.0)
    net.save(tmp_path / "n.json")
    back = Net.load(tmp_path / "n.json")
    assert check_net(back) == []
    assert back.pages == net.pages and back.size_mm == round(net.size_mm, 6)
