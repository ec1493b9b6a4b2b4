"""Every shipped catalog entry builds end to end from its offline sources, and every piece of every level
passes the unfolding checks (one patch, no overlaps, a tab on every cut edge, congruent faces); every textured
group's pieces get a texture, printed on the PDF's fronts only; every label of the PDF is legible and clear
of the others and of the lines (read back from the PDF)."""

from __future__ import annotations

from pathlib import Path

import pytest
import trimesh

from nestcraft.catalog import load_entry
from nestcraft.flows.build import build_model
from nestcraft.meshcheck import mesh_report
from nestcraft.net import Net
from nestcraft.netcheck import check_net
from nestcraft.tasks.nesting.fit import inside, min_distance
from nestcraft.tasks.projection.step import group_of
from tests.label_checks import assert_labels_legible
from tests.pdf_pages import first_sheet_page, on_fronts, sheet_images

pytestmark = pytest.mark.slow  # catalog builds: minutes each (infra/test.sh --fast skips them)

CATALOG = Path(__file__).resolve().parents[1] / "catalog"
ENTRIES = sorted(CATALOG.glob("*.yaml"))


@pytest.mark.parametrize("path", ENTRIES, ids=lambda p: p.stem)
def test_shipped_entry_builds_and_every_piece_unfolds(path, tmp_path, prefect_harness):
    entry = load_entry(path)
    result = build_model(str(path), str(tmp_path / "out"), str(tmp_path / "store.zarr"))
    out = tmp_path / "out"
    net = Net.load(out / f"{entry.name}.net.json")
    assert check_net(net) == []
    levels = set(result.levels)
    expected = {f"{g}/{p}" for g in levels for p in result.levels[g]["faces"]}
    expected |= {g for g in result.groups if g not in levels}
    # every piece of every level, named by level; a piece in several patches only if it was split to fit the
    # page (check_net above refused any page split whose patches re-join into one that fits), never by the
    # unfolder's fallback
    assert {p.split_from if p.split == "page" else p.name for p in net.pieces} == expected
    assert all(p.split in (None, "page") for p in net.pieces)
    assert sum(pc["patches"] for pc in result.pieces.values()) == result.patches == len(net.pieces)
    assert levels == set(result.parents.values()) - {None}  # every level with children is cut
    for g, lv in result.levels.items():  # cut pieces: closed, genus 0, clear of the level's children
        kids = [c for c, parent in result.parents.items() if parent == g]
        for p in lv["faces"]:
            m = trimesh.load(out / "pieces" / f"{g}-{p}.ply", process=False)
            r = mesh_report(m.vertices, m.faces)
            assert r.closed_manifold and r.genus == 0 and r.volume > 0 and r.self_intersections == 0, (g, p)
            for c in kids:
                k = trimesh.load(out / "papermeshes" / f"{c}.ply", process=False)
                assert min_distance(m.vertices, m.faces, k.vertices, k.faces) > 0.0, (g, p, c)
        assert lv["stability"]["checked"] or not entry.options.stability
        parent = result.parents[g]
        if lv["stability"]["checked"] and parent is not None:  # an inner level stands in its opened parent
            for pose, bodies in lv["stability"]["poses"].items():
                assert f"{parent}/bottom" in {b["name"] for b in bodies}, (g, pose)
    for c, parent in result.parents.items():  # every papermesh inside its parent with the clearance
        if parent is None:
            continue
        a = trimesh.load(out / "papermeshes" / f"{c}.ply", process=False)
        b = trimesh.load(out / "papermeshes" / f"{parent}.ply", process=False)
        assert inside(a.vertices, a.faces, b.vertices, b.faces)
        assert min_distance(a.vertices, a.faces, b.vertices, b.faces) >= entry.options.clearance_mm - 1e-6
    assert (out / f"{entry.name}.pdf").read_bytes().startswith(b"%PDF")
    for name in ["preview.png", "preview-cutaway.png"] + [f"open-{g}.png" for g in levels]:
        assert (out / name).stat().st_size > 5_000, name
    textured = {g for g in result.groups if entry.textures(g)}
    assert set(result.textures) == textured
    if entry.name not in ("synthetic-wide", "synthetic-deep"):
        assert textured, "every shipped real model prints at least one textured level"
    colour_refs = {p: ref for r in result.records if r.step == "colour" for p, ref in r.result["refs"].items()}
    assert set(colour_refs) == {p.name for p in net.pieces if group_of(p.name) in textured}
    for g in textured:
        info = result.textures[g]
        assert set(info["textures"]) == {s.name for s in entry.textures(g)}
        assert info["pixels"] > 0 and info["dpi"] == entry.options.dpi >= 300
    pdf = out / f"{entry.name}.pdf"
    step = next(r.result for r in result.records if r.step == "pdf")
    assert step["guide_pages"] >= 2 and step["instruction_pages"] in (2, 4)  # the assembly guide, on by default
    pages = sheet_images(pdf, step)  # the guide's renders on its own pages, none on the instructions
    assert len(pages) == len(colour_refs)  # one image per textured piece on the sheets
    assert on_fronts(pages, first_sheet_page(pdf, step))  # on fronts only
    assert pdf.stat().st_size < 25_000_000
    assert_labels_legible(pdf, net)  # every number and name legible, none over another label or a line
