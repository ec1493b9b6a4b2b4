"""The net's two serial forms (nestcraft-net/1 JSON and the store Dataset) lose nothing."""

from __future__ import annotations

import json

import numpy as np
import pytest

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


def _split_net() -> Net:
    """The tetrahedron split to fit a small custom sheet (patches "page"), beside a whole small one."""
    return layout([tetra_net(), tetra_net(30.0, "small")], paper="100x130", model_extent=60.0, size_mm=60.0)


def _same_v2(a: Net, b: Net) -> None:
    _same(a, b)
    assert (a.paper, a.paper_size_mm, a.margin_mm, a.header_mm, a.footer_mm) \
        == (b.paper, b.paper_size_mm, b.margin_mm, b.header_mm, b.footer_mm)
    for p, q in zip(a.pieces, b.pieces, strict=True):
        assert (p.base, p.patch, p.split, p.split_from, p.edge_labels) \
            == (q.base, q.patch, q.split, q.split_from, q.edge_labels)


def test_v2_round_trips_patches_paper_and_labels(tmp_path):
    net = _split_net()
    assert check_net(net) == [] and {p.split for p in net.pieces} == {"page", None}
    doc = net.to_json()
    assert doc["format"] == "nestcraft-net/2" and doc["paper"]["name"] == "100x130"
    assert [(piece["name"], len(piece["patches"])) for piece in doc["pieces"]] \
        == [("tetra", sum(p.base == "tetra" for p in net.pieces)), ("small", 1)]
    tetra = doc["pieces"][0]["patches"]
    assert [(p["patch"], p["split"], p["split_from"]) for p in tetra] == [(k, "page", "tetra")
                                                                        for k in range(1, len(tetra) + 1)]
    assert doc["pages"][0]["usable_mm"] == list(net.usable(0))
    net.save(tmp_path / "n.json")
    back = Net.load(tmp_path / "n.json")
    assert back.to_json() == json.loads((tmp_path / "n.json").read_text())  # rounded once, stable after
    _same_v2(Net.from_json(doc), net)
    assert check_net(back) == []
    store = Store(tmp_path / "s.zarr")
    ref, _ = store.put("net", net_to_dataset(net))
    again = net_from_dataset(store.get(ref))
    _same_v2(again, net)
    assert check_net(again) == []


def _as_v1(net: Net) -> dict:
    """The document nestcraft-net/1 wrote: a flat list of patches, no paper, no split fields."""
    doc = net.to_json()
    flat = [{k: v for k, v in p.items() if k not in ("patch", "split", "split_from", "edge_labels")}
            for piece in doc["pieces"] for p in piece["patches"]]
    return {"format": "nestcraft-net/1", "units": "mm", "pages": [{"size_mm": pg["size_mm"]} for pg in doc["pages"]],
            "margin_mm": doc["margin_mm"], "model_size_mm": doc["model_size_mm"], "pieces": flat}


def test_reads_a_v1_document():
    net = layout([tetra_net(), box_net(name="cube")], paper="A4", model_extent=60.0, size_mm=60.0)
    old = _as_v1(net)
    back = Net.from_json(json.loads(json.dumps(old)))
    _same(back, net)
    assert back.paper is None and back.usable(0) is None and check_net(back) == []
    assert all(p.split is None and p.base == p.name and p.patch == 1 for p in back.pieces)
    assert all(p.edge_labels == {tuple(sorted(t.edge)): t.label for t in p.tabs} for p in back.pieces)
    # a /1 net of the unfolder's split: `<name>.k` patches sharing their vertices become an "unfold" split
    split = _split_net()
    v1 = Net.from_json(_as_v1(split))
    assert [(p.base, p.patch, p.split) for p in v1.pieces if p.base == "tetra"] \
        == [("tetra", k, "unfold") for k in range(1, len(v1.pieces))]
    assert check_net(v1) == []  # an unfold split is taken as given; pages are checked whole
    with pytest.raises(ValueError, match="not a nestcraft-net/2"):
        Net.from_json({**old, "format": "nestcraft-net/9"})


def _edge_lengths_2d_3d(piece) -> tuple[np.ndarray, np.ndarray]:
    tri3 = np.asarray(piece.vertices_3d, float)[np.asarray(piece.faces_3d)]
    tri2 = np.asarray(piece.faces_2d, float)
    return (np.linalg.norm(tri2 - np.roll(tri2, -1, axis=1), axis=2),
            np.linalg.norm(tri3 - np.roll(tri3, -1, axis=1), axis=2))


def test_a_saved_net_keeps_short_edges_congruent_to_1e_8_relative(tmp_path):
    """A net's JSON is read by other checkers: a 0.3 mm edge, placed at awkward page coordinates, still
    matches its 3D length to 1e-8 relative after the save (at 1e-6 mm rounding it was off by ~1e-6)."""
    piece = tetra_net(edge=0.3)
    c, s = np.cos(0.7), np.sin(0.7)
    piece.faces_2d = np.asarray(piece.faces_2d, float) @ np.array([[c, s], [-s, c]]) + [123.456789123, 77.7777777]
    piece.vertices_3d = np.asarray(piece.vertices_3d, float) + [41.123456789, -3.33333333, 9.87654321]
    flat, solid = _edge_lengths_2d_3d(piece)
    assert np.abs(flat / solid - 1).max() < 1e-12  # congruent before the save
    Net(pages=[], pieces=[piece]).save(tmp_path / "n.json")
    flat, solid = _edge_lengths_2d_3d(Net.load(tmp_path / "n.json").pieces[0])
    assert solid.min() < 0.31 and np.abs(flat / solid - 1).max() < 1e-8
