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
