"""Textured builds (step g in the model flow) against Prefect's real cache: an ink re-runs only the colouring
and the PDF, a mode or depth window the projection too, a new texture only its own group's projection; a
texture outside its group's papermesh is a one-line error (exit 2) that leaves the store as it was."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from nestcraft.cli import app
from nestcraft.flows.build import build_model
from nestcraft.store import Store
from tests.pdf_pages import first_sheet_page, on_fronts, sheet_images

pytestmark = pytest.mark.slow  # the first build cuts, tests and unfolds a level (about a minute on 2 cores)

# skin > core, both procedural; `spot` is printed onto the skin, `seed` onto the core.
ENTRY = {
    "name": "textured", "title": "A shell and a core, each with a texture", "provenance": "synthetic test data",
    "licence": "CC0", "procedural": True,
    "options": {"faces": 60, "size_mm": 70, "paper": "A4", "dpi": 150, "cut_attempts": 12},
    "structures": [
        {"name": "skin", "source": {"procedural": "superellipsoid", "radii_mm": [40, 34, 30], "power": [2, 4]}},
        {"name": "core", "source": {"procedural": "ellipsoid", "radii_mm": [14, 13, 12]}, "colour": "#a04040"},
        {"name": "spot", "source": {"procedural": "ellipsoid", "radii_mm": [12, 10, 8], "centre_mm": [10, 5, 12]},
         "group": "skin", "role": "texture", "ink": "C"},
        {"name": "seed", "source": {"procedural": "ellipsoid", "radii_mm": [5, 4, 4], "centre_mm": [3, 0, 2]},
         "group": "core", "role": "texture", "ink": "M"},
    ],
    "groups": {"core": {"faces": 30}},
}


def write_entry(folder: Path, edit=None) -> Path:
    doc = copy.deepcopy(ENTRY)
    if edit:
        edit(doc)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "textured.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def structure(doc: dict, name: str) -> dict:
    return next(s for s in doc["structures"] if s["name"] == name)


def _ran(result) -> list[tuple[str, str]]:
    return sorted((r.step, r.label) for r in result.records if not r.cached)


@pytest.fixture(scope="module")
def model(tmp_path_factory, prefect_harness):
    root = tmp_path_factory.mktemp("textured")
    entry = write_entry(root / "catalog")
    store_url = str(root / "store.zarr")
    first = build_model(str(entry), str(root / "out"), store_url)
    return root, entry, store_url, first


def test_first_build_projects_and_colours_each_textured_group(model):
    root, entry, store_url, first = model
    ran = _ran(first)
    assert {("project", "skin/top"), ("project", "skin/bottom"), ("project", "core"), ("colour", "skin"),
            ("colour", "core")} <= set(ran)  # one projection per piece, so a cut group's pieces run side by side
    order = [(r.step, r.label) for r in first.records]
    assert (order.index(("layout", "textured")) < order.index(("project", "skin/top"))
            < order.index(("colour", "skin")) < order.index(("pdf", "textured")))
    assert set(first.textures) == {"skin", "core"}
    skin, core = first.textures["skin"], first.textures["core"]
    assert skin["textures"] == {"spot": {"ink": "C", "mode": "inflation"}}
    assert skin["pieces"] == 2 and core["pieces"] == 1  # skin/top and skin/bottom; the core is not cut
    assert skin["pixels"] > core["pixels"] > 0
    assert skin["dpi"] == 150 and skin["project_s"] >= 0
    store = Store(store_url)
    colour = next(r.result for r in first.records if r.step == "colour" and r.label == "skin")
    rgb = store.get(colour["refs"]["skin/top"])["rgb"].values
    assert (rgb[..., 0] < 255).any() and (rgb[..., 1:] == 255).all()  # cyan only: it absorbs red
    pdf = root / "out" / "textured.pdf"
    step = next(r.result for r in first.records if r.step == "pdf")
    assert step["guide_pages"] >= 2  # the assembly guide is on by default
    pages = sheet_images(pdf, step)  # the guide's renders on its own pages, none on the instructions
    assert len(pages) == 3 and on_fronts(pages, first_sheet_page(pdf, step))  # a texture per piece, fronts only
    svgs = sorted((root / "out" / "svg").glob("sheet-*.svg"))
    layers = [svg.read_text().count('inkscape:label="textures"') for svg in svgs]
    images = sum(svg.read_text().count("<image") for svg in svgs)
    assert svgs and all(n <= 1 for n in layers) and sum(layers) >= 1 and images == 3  # an image per textured piece


def test_an_ink_re_runs_only_the_colouring_and_the_pdf(model, tmp_path):
    root, entry, store_url, first = model
    result = build_model(str(write_entry(tmp_path / "catalog", lambda d: structure(d, "spot").update(ink="Y"))),
                         str(tmp_path / "out"), store_url)
    assert _ran(result) == [("colour", "skin"), ("pdf", "textured")]
    store = Store(store_url)
    colour = next(r.result for r in result.records if r.step == "colour" and r.label == "skin")
    rgb = store.get(colour["refs"]["skin/top"])["rgb"].values
    assert (rgb[..., 2] < 255).any() and (rgb[..., :2] == 255).all()  # yellow absorbs blue only


def test_turning_the_guide_off_re_runs_only_the_pdf(model, tmp_path):
    root, entry, store_url, first = model
    result = build_model(str(write_entry(tmp_path / "catalog", lambda d: d["options"].update(guide=False))),
                         str(tmp_path / "out"), store_url)
    assert _ran(result) == [("pdf", "textured")]
    step = next(r.result for r in result.records if r.step == "pdf")
    on = next(r.result for r in first.records if r.step == "pdf")
    assert step["guide_pages"] == 0 and step["pages"] == on["pages"] - on["guide_pages"]
    pdf = tmp_path / "out" / "textured.pdf"
    first_sheet = step["instruction_pages"] + 1  # the sheets right after the instruction pages (2, or 4 with a
    assert step["instruction_pages"] in (2, 4) and first_sheet_page(pdf, step) == first_sheet  # continued legend)
    pages = sheet_images(pdf, step)
    assert len(pages) == 3 and on_fronts(pages, first_sheet)


@pytest.mark.parametrize("change", [
    {"mode": "clipping", "far_mm": 6.0},
    {"mode": "cube"},
])
def test_a_mode_or_depth_window_re_runs_the_projection_not_the_unfold(model, tmp_path, change):
    root, entry, store_url, first = model
    result = build_model(str(write_entry(tmp_path / "catalog", lambda d: structure(d, "spot").update(change))),
                         str(tmp_path / "out"), store_url)
    assert _ran(result) == [("colour", "skin"), ("pdf", "textured"), ("project", "skin/bottom"),
                            ("project", "skin/top")]


def test_a_deeper_window_re_runs_the_projection_and_shows_more(model, tmp_path):
    root, entry, store_url, first = model
    hits = []
    for far in (4.0, 12.0):
        result = build_model(str(write_entry(tmp_path / f"c{far:g}", lambda d, far=far: structure(d, "spot").update(
            mode="clipping", far_mm=far))), str(tmp_path / f"out{far:g}"), store_url)
        raws = [r.result for r in result.records if r.step == "project" and r.label.startswith("skin/")]
        store = Store(store_url)
        hits.append(sum(int(store.get(ref)["hit"].values.sum()) for raw in raws for ref in raw["refs"].values()))
    assert ("project", "skin/top") in _ran(result) and not any(s == "unfold" for s, _ in _ran(result))
    assert 0 < hits[0] < hits[1]


def test_a_new_texture_re_runs_only_its_groups_projection(model, tmp_path):
    """project_textures is one call per piece of a textured group: a texture added to the core re-runs the
    core's projection and colouring, not the skin's."""
    root, entry, store_url, first = model

    def add(doc):
        doc["structures"].append({"name": "pit", "source": {"procedural": "ellipsoid", "radii_mm": [3, 3, 3],
                                                            "centre_mm": [-5, 2, -3]},
                                  "group": "core", "role": "texture", "ink": "Y"})

    result = build_model(str(write_entry(tmp_path / "catalog", add)), str(tmp_path / "out"), store_url)
    assert _ran(result) == [("colour", "core"), ("load", "pit"), ("pdf", "textured"), ("project", "core")]
    assert set(result.textures["core"]["textures"]) == {"seed", "pit"}


def test_a_texture_outside_its_groups_papermesh_exits_2_and_stores_nothing(model, tmp_path):
    root, entry, store_url, first = model
    bad = write_entry(tmp_path / "catalog", lambda d: structure(d, "seed")["source"].update(centre_mm=[28, 0, 0]))
    before = Store(store_url).refs()
    res = CliRunner().invoke(app, ["build", str(bad), "--store", store_url, "--out", str(tmp_path / "out")])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.strip().splitlines() if ln.strip()]
    assert lines[-1].startswith("error:") and "textured" in lines[-1] and "structure seed" in lines[-1]
    assert "texture 'seed' lies outside the papermesh of its group 'core'" in res.output
    assert Store(store_url).refs() == before
