"""Procedural sources: every shape is a clean closed surface; bad parameters name the file and the field;
the procedural catalog entries nest as intended."""

from __future__ import annotations

from math import gamma
from pathlib import Path

import manifold3d as m3d
import numpy as np
import pytest

from nestcraft.catalog import load_entry
from nestcraft.errors import CatalogError
from nestcraft.meshcheck import is_closed_genus0, mesh_report
from nestcraft.sources import entry_fingerprint, resolve_sources
from nestcraft.tasks.input.load import prepare_surface, read_structure
from nestcraft.tasks.input.procedural import max_bend_deg, procedural_surface
from nestcraft.tasks.nesting.hierarchy import build_tree, to_manifold

CATALOG = Path(__file__).parents[1] / "catalog"
BUMPS = {"amplitude": 0.08, "count": 12, "frequency": 6.0, "seed": 3}

SHAPES = {
    "ellipsoid": dict(shape="ellipsoid", radii_mm=(30, 20, 12)),
    "bumpy-ellipsoid": dict(shape="ellipsoid", radii_mm=(30, 20, 12), bumps=BUMPS),
    "rounded-box": dict(shape="superellipsoid", radii_mm=(30, 20, 20), power=(4, 4)),
    "pill": dict(shape="superellipsoid", radii_mm=(20, 20, 8), power=(2, 6)),
    "pointy": dict(shape="superellipsoid", radii_mm=(20, 15, 10), power=(1.5, 1.5)),
    "bean": dict(shape="bean", radii_mm=(30, 12, 10), bend_deg=90),
    "bumpy-bean": dict(shape="bean", radii_mm=(30, 12, 10), bumps=BUMPS),
    "lens": dict(shape="lens", radii_mm=(8, 8, 3)),
}


@pytest.mark.parametrize("name", SHAPES)
@pytest.mark.parametrize("placed", [False, True], ids=["centred", "rotated-moved"])
def test_every_shape_is_closed_genus0_outward_and_clean(name, placed):
    kw = dict(SHAPES[name], subdivisions=3)
    if placed:
        kw.update(centre_mm=(4.0, -3.0, 2.0), rotate_deg=(20.0, -35.0, 70.0))
    V, F = procedural_surface(**kw)
    assert V.dtype == np.float64 and F.dtype == np.int64 and V.shape[1] == 3 and F.shape == (20 * 4**3, 3)
    r = mesh_report(V, F)
    assert is_closed_genus0(r) and r.components == 1
    assert r.volume > 0  # outward
    assert r.self_intersections == 0 and r.degenerate_faces == 0


def _volume(**kw) -> float:
    return mesh_report(*procedural_surface(**kw)).volume


def test_ellipsoid_volume_matches_the_analytic_one():
    a, b, c = 30.0, 20.0, 12.0
    exact = 4 / 3 * np.pi * a * b * c
    assert _volume(shape="ellipsoid", radii_mm=(a, b, c), subdivisions=4) == pytest.approx(exact, rel=0.005)
    assert _volume(shape="ellipsoid", radii_mm=(a, b, c), subdivisions=5) == pytest.approx(exact, rel=0.002)
    # a superellipsoid of exponent 2 is the ellipsoid; bending a bean keeps its volume (the bend compresses
    # the inner side as much as it stretches the outer one)
    assert _volume(shape="superellipsoid", radii_mm=(a, b, c), power=(2, 2)) == pytest.approx(exact, rel=0.005)
    assert _volume(shape="bean", radii_mm=(a, b, c), bend_deg=120) == pytest.approx(exact, rel=0.005)


def test_superellipsoid_and_lens_volumes():
    a, b, c, p = 30.0, 20.0, 15.0, 4.0
    exact = 8 * a * b * c * gamma(1 + 1 / p) ** 3 / gamma(1 + 3 / p)  # |x/a|^p + |y/b|^p + |z/c|^p <= 1
    assert _volume(shape="superellipsoid", radii_mm=(a, b, c), power=(p, p), subdivisions=5) == pytest.approx(
        exact, rel=0.01
    )
    # two paraboloid caps z = +-c (1 - r^2 / a^2): pi a^2 c / 2 each
    assert _volume(shape="lens", radii_mm=(a, a, c), subdivisions=5) == pytest.approx(np.pi * a * a * c, rel=0.01)


def test_placement_and_extent():
    V, _ = procedural_surface("ellipsoid", (30, 20, 12), centre_mm=(5, 6, 7), rotate_deg=(0, 0, 90))
    assert np.allclose(V.min(axis=0), [5 - 20, 6 - 30, 7 - 12], atol=1e-9)
    assert np.allclose(V.max(axis=0), [5 + 20, 6 + 30, 7 + 12], atol=1e-9)


def test_deterministic_from_the_parameters():
    kw = dict(shape="bean", radii_mm=(30, 12, 10), bumps=BUMPS, rotate_deg=(10, 20, 30))
    V1, F1 = procedural_surface(**kw)
    V2, F2 = procedural_surface(**kw)
    assert np.array_equal(V1, V2) and np.array_equal(F1, F2)
    V3, _ = procedural_surface(**{**kw, "bumps": {**BUMPS, "seed": 4}})
    assert not np.allclose(V1, V3)


def test_bumps_keep_to_their_amplitude():
    V, _ = procedural_surface("ellipsoid", (10, 10, 10), bumps={**BUMPS, "amplitude": 0.1})
    r = np.linalg.norm(V, axis=1)
    assert r.max() == pytest.approx(11.0) or r.min() == pytest.approx(9.0)
    assert 9.0 - 1e-9 <= r.min() and r.max() <= 11.0 + 1e-9


def test_generator_refuses_bad_parameters():
    with pytest.raises(CatalogError, match="unknown procedural shape 'cube'"):
        procedural_surface("cube", (1, 1, 1))
    with pytest.raises(CatalogError, match="radii_mm must be three positive numbers"):
        procedural_surface("ellipsoid", (1, 0, 1))
    with pytest.raises(CatalogError, match="bend_deg 170 is outside"):
        procedural_surface("bean", (10, 8, 8), bend_deg=170)
    with pytest.raises(CatalogError, match="power applies only to a superellipsoid"):
        procedural_surface("lens", (1, 1, 1), power=(3, 3))


ENTRY = """
name: demo
title: Demo
provenance: procedural
licence: CC0
procedural: true
structures:
  - name: outer
    source: {procedural: ellipsoid, radii_mm: [30, 20, 20]}
  - name: inner
    source: SOURCE
"""


def _entry(tmp_path: Path, source: str) -> Path:
    path = tmp_path / "demo.yaml"
    path.write_text(ENTRY.replace("SOURCE", source))
    return path


def test_good_procedural_entry(tmp_path):
    entry = load_entry(_entry(tmp_path, "{procedural: superellipsoid, radii_mm: [5, 5, 5], power: 3}"))
    assert entry.structures[1].source.power == (3.0, 3.0)  # one exponent stands for both
    assert resolve_sources(entry, tmp_path) == {"outer": None, "inner": None}  # no file to find


@pytest.mark.parametrize(
    "source, expected",
    [
        ("{procedural: cube, radii_mm: [5, 5, 5]}", "structures[1].source.procedural: Input should be 'ellipsoid'"),
        ("{procedural: ellipsoid}", "structures[1].source.radii_mm: required field missing"),
        ("{procedural: ellipsoid, radii_mm: [5, 5]}", "structures[1].source.radii_mm[2]: required field missing"),
        ("{procedural: ellipsoid, radii_mm: [5, -1, 5]}", "structures[1].source.radii_mm[1]: Input should be greater"),
        ("{procedural: ellipsoid, radii_mm: [5, 5, 5], centre_mm: [0, 0, .nan]}", "structures[1].source.centre_mm[2]"),
        ("{procedural: ellipsoid, radii_mm: [5, 5, 5], radius: 3}", "structures[1].source.radius: unknown field"),
        (
            "{procedural: ellipsoid, radii_mm: [5, 5, 5], power: 3}",
            "`power` applies only to `procedural: superellipsoid`",
        ),
        ("{procedural: superellipsoid, radii_mm: [5, 5, 5], power: 0.5}", "structures[1].source.power[0]"),
        ("{procedural: lens, radii_mm: [5, 5, 2], bend_deg: 30}", "`bend_deg` applies only to `procedural: bean`"),
        ("{procedural: bean, radii_mm: [10, 8, 8], bend_deg: 170}", "`bend_deg` 170 is too strong"),
        (
            "{procedural: bean, radii_mm: [10, 8, 8], bend_deg: 200}",
            "structures[1].source.bend_deg: Input should be less",
        ),
        (
            "{procedural: ellipsoid, radii_mm: [5, 5, 5], bumps: {amplitude: 0.9}}",
            "structures[1].source.bumps.amplitude",
        ),
        (
            "{procedural: ellipsoid, radii_mm: [5, 5, 5], bumps: {height: 1}}",
            "structures[1].source.bumps.height: unknown",
        ),
        ("{procedural: ellipsoid, radii_mm: [5, 5, 5], subdivisions: 9}", "structures[1].source.subdivisions"),
        ("{shape: ellipsoid, radii_mm: [5, 5, 5]}", "`procedural: SHAPE`"),
    ],
)
def test_bad_procedural_sources_name_file_and_field(tmp_path, source, expected):
    path = _entry(tmp_path, source)
    with pytest.raises(CatalogError) as info:
        load_entry(path)
    assert str(path) in str(info.value)
    assert expected in str(info.value)


def test_procedural_sources_need_the_procedural_label(tmp_path):
    path = tmp_path / "demo.yaml"
    path.write_text(ENTRY.replace("SOURCE", "{procedural: ellipsoid, radii_mm: [5, 5, 5]}")
                    .replace("procedural: true\n", ""))
    with pytest.raises(CatalogError, match="structures outer, inner are procedural: set `procedural: true`") as info:
        load_entry(path)
    assert str(path) in str(info.value)


def test_bend_limit_follows_the_proportions():
    assert max_bend_deg((30, 10, 10)) == 180.0  # long and thin: up to a half circle
    assert max_bend_deg((10, 8, 8)) == pytest.approx(np.degrees(2 * 0.8 * 10 / 8))
    assert max_bend_deg((10, 8, 8), amplitude=0.1) < max_bend_deg((10, 8, 8))


def test_fingerprint_covers_the_parameters(tmp_path):
    path = _entry(tmp_path, "{procedural: ellipsoid, radii_mm: [5, 5, 5]}")
    before = entry_fingerprint(path)
    assert entry_fingerprint(path) == before
    path.write_text(path.read_text().replace("[5, 5, 5]", "[5, 5, 6]"))
    assert entry_fingerprint(path) != before


def _tree(name: str) -> dict[str, str | None]:
    """The hierarchy of a shipped procedural entry, from its dense surfaces (each group a union of shells)."""
    entry = load_entry(CATALOG / f"{name}.yaml")
    assert entry.procedural
    parts: dict[str, list[m3d.Manifold]] = {}
    for s in entry.structures:
        src = s.source.model_dump()
        V, F, _ = read_structure(None, src)
        surface = prepare_surface(V, F, s.name)
        assert is_closed_genus0(surface.report) and surface.report.volume > 0 and not surface.repairs, s.name
        parts.setdefault(s.group_name, []).append(to_manifold(surface.vertices, surface.faces, s.name))
    solids = {g: m3d.Manifold.batch_boolean(p, m3d.OpType.Add) if len(p) > 1 else p[0] for g, p in parts.items()}
    return build_tree(solids)


def test_plant_cell_hierarchy():
    assert _tree("plant-cell") == {
        "cell-wall": None,
        "cytoplasm": "cell-wall",
        "vacuole": "cytoplasm",
        "nucleus": "cytoplasm",
        "nucleolus": "nucleus",
        "chloroplast-1": "cytoplasm",
        "chloroplast-2": "cytoplasm",
        "chloroplast-3": "cytoplasm",
    }


def test_synthetic_wide_hierarchy():
    assert _tree("synthetic-wide") == {
        "shell": None,
        "box": "shell",
        "box-left": "box",
        "box-right": "box",
        "bean": "shell",
        "lens": "shell",
    }


def test_synthetic_deep_hierarchy():
    assert _tree("synthetic-deep") == {
        "level-0": None,
        "level-1": "level-0",
        "level-1-side": "level-0",
        "level-2": "level-1",
        "level-2-side": "level-1",
        "level-3": "level-2",
    }
