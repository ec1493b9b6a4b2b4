"""Option overrides for one build (`build_model(..., overrides=)`) and whole-build reuse from the manifest
(`nestcraft.flows.reuse`): what the cache re-runs, and when a build may be served without Prefect."""

from __future__ import annotations

import json

import pytest

from nestcraft.catalog import load_entry
from nestcraft.errors import CatalogError
from nestcraft.flows import reuse
from nestcraft.flows.build import build_model
from nestcraft.flows.reuse import reuse_build, with_overrides
from nestcraft.store import Store

from .tiny_catalog import write_pebble

pytestmark = pytest.mark.slow  # flow builds on a Prefect server (~1 min together)


@pytest.fixture(scope="module")
def built(tmp_path_factory, prefect_harness):
    root = tmp_path_factory.mktemp("overrides")
    entry = write_pebble(root / "catalog")
    store = str(root / "store.zarr")
    first = build_model(str(entry), str(root / "out"), store, workers=1)
    return root, entry, store, first


def _ran(result) -> set[str]:
    return {r.step for r in result.records if not r.cached}


def test_a_paper_override_reruns_only_the_layout_and_the_pdf(built):
    root, entry, store, first = built
    assert {"load", "approximate", "unfold", "layout", "pdf"} <= _ran(first)
    a3 = build_model(str(entry), str(root / "a3"), store, workers=1, overrides={"paper": "A3"})
    assert _ran(a3) == {"layout", "plan", "pdf"}
    assert (root / "a3" / "pebble.pdf").read_bytes() != (root / "out" / "pebble.pdf").read_bytes()
    doc = Store(store).manifests()["pebble"]
    assert doc["out_dir"] == str(root / "a3") and doc["fingerprint"].count("+") == 1  # not the catalog's build


def test_a_size_override_reruns_what_the_scale_reaches(built):
    root, entry, store, first = built
    big = build_model(str(entry), str(root / "big"), store, workers=1, overrides={"size_mm": 90})
    assert {"approximate", "unfold", "layout", "pdf"} <= _ran(big) and "load" not in _ran(big)
    assert big.size_mm > first.size_mm
    for result in (first, big):  # the pieces table counts the patches printed, page splits included
        assert sum(pc["patches"] for pc in result.pieces.values()) == result.patches >= len(result.pieces)


def test_bad_overrides_name_the_field(tmp_path):
    entry = load_entry(write_pebble(tmp_path))
    with pytest.raises(CatalogError, match="unknown option 'colour'"):
        with_overrides(entry, {"colour": "red"}, "pebble.yaml")
    with pytest.raises(CatalogError, match="size_mm"):
        with_overrides(entry, {"size_mm": -3}, "pebble.yaml")
    assert with_overrides(entry, {"paper": "A3"}).options.paper == "A3" and entry.options.paper != "A3"


def test_an_unchanged_build_is_reused_whole_and_any_change_refuses_it(built, monkeypatch):
    root, entry, store, _ = built
    again = build_model(str(entry), str(root / "out"), store, workers=1)  # the manifest is this folder's again
    reused = reuse_build(entry, root / "out", store)
    assert reused is not None and reused.reused and all(r.cached for r in reused.records)
    assert [(r.step, r.label) for r in reused.records] == [(r.step, r.label) for r in again.records]
    assert reused.files == again.files and reused.pieces == again.pieces and reused.pages == again.pages
    assert reuse_build(entry, root / "elsewhere", store) is None  # another folder
    assert reuse_build(entry, root / "out", store, overrides={"paper": "A3"}) is None
    monkeypatch.setattr(reuse, "code_fingerprint", lambda: "edited")
    assert reuse_build(entry, root / "out", store) is None  # any code change
    monkeypatch.undo()
    pdf = root / "out" / "pebble.pdf"
    original = pdf.read_bytes()
    pdf.write_bytes(original + b"%")  # an output edited by hand
    assert reuse_build(entry, root / "out", store) is None
    pdf.write_bytes(original)
    assert reuse_build(entry, root / "out", store) is not None
    doc = json.loads((root / "store.zarr" / "_builds" / "pebble.json").read_text())
    Store(store).delete(doc["refs"][0])  # an artifact gone from the store
    assert reuse_build(entry, root / "out", store) is None
    write_pebble(root / "catalog", rx=21.0)  # the entry itself changed
    assert reuse_build(entry, root / "out", store) is None
