"""Catalog validation: every mistake names the entry file and the field."""

from __future__ import annotations

from pathlib import Path

import pytest

from nestcraft.catalog import load_entry
from nestcraft.errors import CatalogError
from nestcraft.sources import resolve_source
from nestcraft.tolerances import TOL

CATALOG = Path(__file__).parents[1] / "catalog"

GOOD = """
name: demo
title: Demo
provenance: synthetic
licence: CC0
options: {faces: 120, size_mm: 150}
structures:
  - {name: outer, source: {mesh: outer.stl}, colour: "#aabbcc"}
  - {name: inner, source: {volume: labels.nii.gz, labels: [3]}, group: core}
  - {name: vessel, source: {mesh: v.stl}, group: core, role: texture, ink: C}
groups:
  core: {faces: 60}
"""


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "demo.yaml"
    p.write_text(text)
    return p


def test_good_entry(tmp_path):
    e = load_entry(_write(tmp_path, GOOD))
    assert e.group_names() == ["outer", "core"]
    assert e.face_budget("core") == 60 and e.face_budget("outer") == 120
    assert e.min_edge_mm("core") == TOL.min_edge_mm
    e = load_entry(_write(tmp_path, GOOD.replace("core: {faces: 60}", "core: {faces: 60, min_edge_mm: 3}")))
    assert e.min_edge_mm("core") == 3.0 and e.min_edge_mm("outer") == TOL.min_edge_mm


@pytest.mark.parametrize("bad, expected", [
    (GOOD.replace("title: Demo\n", ""), "title: required field missing"),
    (GOOD.replace("licence: CC0", "licence: CC0\ncolor: red"), "color: unknown field"),
    (GOOD.replace("faces: 120", "faces: many"), "options.faces"),
    (GOOD.replace('"#aabbcc"', "blue"), "structures[0].colour"),
    (GOOD.replace("{mesh: outer.stl}", "{file: outer.stl}"), "structures[0].source"),
    (GOOD.replace("labels: [3]", "above: 2, labels: [3]"), "not both"),
    (GOOD.replace("labels: [3]", "labels: []"), "`labels` is empty"),
    (GOOD.replace("role: texture", "role: paint"), "structures[2].role"),
    (GOOD.replace("{mesh: outer.stl}", "{mesh: outer.stl, flat_base_mm: 0}"),
     "structures[0].source.flat_base_mm: Input should be greater than 0"),
    (GOOD.replace("labels: [3]}", "labels: [3], flat_base_mm: -4}"),
     "structures[1].source.flat_base_mm: Input should be greater than 0 (got -4)"),
    (GOOD.replace("{mesh: outer.stl}", "{mesh: outer.stl, grow_mm: -2, voxel_mm: 0}"),
     "structures[0].source.voxel_mm: Input should be greater than 0"),
    (GOOD.replace("{mesh: outer.stl}", "{mesh: outer.stl, closing_mm: -1}"),
     "structures[0].source.closing_mm: Input should be greater than or equal to 0"),
    (GOOD.replace("core: {faces: 60}", "core: {faces: 60, min_edge_mm: 1.5}"),
     "groups.core.min_edge_mm: Input should be greater than or equal to 2"),
    (GOOD.replace("core: {faces: 60}", "core: {faces: 60, min_edge_mm: 6}"),
     "groups.core.min_edge_mm: Input should be less than or equal to 5"),
    (GOOD.replace("group: core, role", "group: nowhere, role"), "which has no shell structure"),
    (GOOD + "  empty: {faces: 10}\n", "groups.empty: no shell structure"),
    (GOOD.replace("name: inner", "name: outer"), "repeated: outer"),
    ("- just\n- a list\n", "expected a mapping"),
    ("name: [unclosed\n", "not valid YAML"),
])
def test_bad_entries_name_file_and_field(tmp_path, bad, expected):
    path = _write(tmp_path, bad)
    with pytest.raises(CatalogError) as info:
        load_entry(path)
    assert str(path) in str(info.value)
    assert expected in str(info.value)


def test_paths_may_not_escape_the_catalog(tmp_path):
    (tmp_path / "inside.stl").write_text("solid x\nendsolid x\n")
    assert resolve_source("inside.stl", tmp_path, "e") == (tmp_path / "inside.stl").resolve()
    for spec in ("../outside.stl", "/etc/passwd", "sub/../../x.stl", "http://example.org/x.stl"):
        with pytest.raises(CatalogError, match="catalog folder"):
            resolve_source(spec, tmp_path, "e")


def test_unknown_data_package(tmp_path):
    with pytest.raises(CatalogError, match="unknown Debian data package"):
        resolve_source("deb:no-such-data/x.nii.gz", tmp_path, "e")


@pytest.mark.parametrize("path", sorted(CATALOG.glob("*.yaml")), ids=lambda p: p.stem)
def test_shipped_entries_validate(path):
    entry = load_entry(path)
    assert entry.name == path.stem


# -- paper, margin and thickness (issue 12) ---------------------------------------------------------------------


@pytest.mark.parametrize("paper", ["A4", "a3", "Letter", "US Legal", "tabloid", "250x350", "200 x 300 mm"])
def test_every_paper_spec_is_accepted(tmp_path, paper):
    e = load_entry(_write(tmp_path, GOOD.replace("size_mm: 150}", f"size_mm: 150, paper: {paper!r}}}")))
    assert e.options.paper == paper and e.options.margin_mm == 10.0


@pytest.mark.parametrize("options, expected", [
    ("paper: B5", "options.paper: paper 'B5' is not known"),
    ("paper: 0x300", "options.paper"),
    ("margin_mm: 0", "options.margin_mm: Input should be greater than 0"),
    ("margin_mm: .inf", "options.margin_mm: expected a finite number"),
    ("margin_mm: 105", "margin_mm=105 leaves no room on A4 (210 x 297 mm"),
    ("paper: 300x100, margin_mm: 40", "leaves no room on 300x100"),  # 80 mm of margins + 24 mm of bands > 100
    ("paper: 100x100, margin_mm: 50", "leaves no room on 100x100"),
    ("paper_mm: -0.1", "options.paper_mm: Input should be greater than 0"),
    ("paper_mm: .nan", "options.paper_mm: expected a finite number"),
])
def test_bad_paper_options_name_the_field(tmp_path, options, expected):
    with pytest.raises(CatalogError) as info:
        load_entry(_write(tmp_path, GOOD.replace("size_mm: 150}", f"size_mm: 150, {options}}}")))
    assert expected in str(info.value)


def test_paper_thickness_derives_from_the_grammage_unless_given(tmp_path):
    e = load_entry(_write(tmp_path, GOOD))
    assert e.options.paper_mm is None and e.options.paper_thickness_mm == pytest.approx(0.2)  # 160 g/m2 card
    e = load_entry(_write(tmp_path, GOOD.replace("size_mm: 150}", "size_mm: 150, grammage_gsm: 80}")))
    assert e.options.paper_thickness_mm == pytest.approx(0.1)
    e = load_entry(_write(tmp_path, GOOD.replace("size_mm: 150}", "size_mm: 150, paper_mm: 0.35}")))
    assert e.options.paper_thickness_mm == 0.35


# -- parsing limits --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("text, expected", [
    (GOOD + "title: Twice\n", "duplicate key 'title' on line 13 (first on line 3)"),
    (GOOD.replace("core: {faces: 60}", "core: {faces: 60, faces: 70}"), "duplicate key 'faces'"),
    (GOOD.replace("name: demo", "name: other"), "name: 'other' differs from the file name 'demo.yaml'"),
    (GOOD + "x: " + "[" * 40 + "]" * 40 + "\n", "nested deeper than 32 levels"),
    (GOOD.replace("title: Demo", "title: " + "t" * 5000), "title: String should have at most 2000 characters"),
])
def test_parsing_limits(tmp_path, text, expected):
    with pytest.raises(CatalogError) as info:
        load_entry(_write(tmp_path, text))
    assert expected in str(info.value) and "\n" not in str(info.value)


def test_an_entry_is_size_checked_before_it_is_read(tmp_path, monkeypatch):
    path = _write(tmp_path, GOOD + "#" * 1_000_001 + "\n")
    monkeypatch.setattr(Path, "read_bytes", lambda self: pytest.fail("read before the size check"))
    with pytest.raises(CatalogError, match="at most 1,000,000"):
        load_entry(path)


def test_a_long_value_is_quoted_short_in_the_error(tmp_path):
    with pytest.raises(CatalogError) as info:
        load_entry(_write(tmp_path, GOOD.replace("faces: 120", "faces: " + "9x" * 50_000)))
    assert "options.faces" in str(info.value) and "(100002 chars)" in str(info.value) and len(str(info.value)) < 400


def test_4000_structures_validate(tmp_path):
    rows = "".join(f"  - {{name: s{k}, source: {{mesh: s.stl}}, group: core}}\n" for k in range(4000))
    e = load_entry(_write(tmp_path, GOOD.replace("structures:\n", "structures:\n" + rows)))
    assert len(e.structures) == 4003 and e.group_names() == ["core", "outer"]


def test_a_mistyped_distribution_is_matched_not_offered_for_install(tmp_path):
    """`pypi:nilearnn/...` names the installed nilearn instead of suggesting `pip install nilearnn` (a typo'd
    name may be another party's package); an unknown name is to be checked before installing."""
    from nestcraft.errors import InputError

    with pytest.raises(InputError, match=r"did you mean 'nilearn'") as typo:
        resolve_source("pypi:nilearnn/datasets/x.nii.gz", tmp_path, "e")
    assert "pip install" not in str(typo.value)
    with pytest.raises(InputError, match=r"pip install qwzxv-no-such-dist, once you have checked"):
        resolve_source("pypi:qwzxv-no-such-dist/x.nii.gz", tmp_path, "e")


def test_a_mesh_format_the_loader_cannot_read_is_refused_with_the_entry(tmp_path):
    """A `.vtp` source is refused by the checks `catalog validate` and a build run before Prefect starts,
    naming the entry's field, the file and the format."""
    from nestcraft.sources import check_sources

    entry = tmp_path / "v.yaml"
    entry.write_text("name: v\ntitle: t\nprovenance: p\nlicence: l\n"
                     "structures:\n  - {name: heart, source: {mesh: heart.vtp}}\n")
    (tmp_path / "heart.vtp").write_text('<VTKFile type="PolyData"></VTKFile>\n')
    with pytest.raises(CatalogError, match=r"v: structures\.heart\.source\.mesh .*heart\.vtp: unsupported mesh "
                                           r"format '\.vtp'"):
        check_sources(load_entry(entry), tmp_path)
