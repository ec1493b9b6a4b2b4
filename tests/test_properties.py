"""Property tests (hypothesis): random small catalog entries, meshes and nets never crash nestcraft.

The catalog parser, the mesh loader's checks and the net checker either accept their input or say what is wrong
(nestcraft's own errors, or the checker's list of problems); nothing else may escape, whatever the input.
Deterministic: `derandomize=True` and fixed example counts, no deadline (a slow machine does not fail them).
"""

from __future__ import annotations

import copy
import math
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nestcraft.catalog import Entry, load_entry
from nestcraft.errors import NestcraftError
from nestcraft.net import Net, Piece, Tab
from nestcraft.netcheck import check_net
from nestcraft.tasks.input.load import LoadedSurface, prepare_surface, read_mesh

from .test_netcheck import box_net, tetra_net

SETTINGS = dict(derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# -- catalog entries -------------------------------------------------------------------------------------------

NAMES = st.text("abcxyz019_-", min_size=1, max_size=8)
ODD_NUMBERS = st.sampled_from([0, -1, 1e-9, 1e12, math.nan, math.inf, -math.inf, True, "7", None])
NUMBERS = st.one_of(st.floats(-1e3, 1e3), st.integers(-10, 10_000), ODD_NUMBERS)
ANY = st.recursive(st.one_of(st.none(), st.booleans(), NUMBERS, st.text(max_size=6)),
                   lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(NAMES, inner, max_size=3)),
                   max_leaves=8)
SOURCES = st.one_of(
    st.fixed_dictionaries({"procedural": st.sampled_from(["ellipsoid", "bean", "lens", "superellipsoid", "cube"]),
                           "radii_mm": st.lists(NUMBERS, min_size=2, max_size=4)},
                          optional={"power": NUMBERS, "bend_deg": NUMBERS, "subdivisions": NUMBERS,
                                    "bumps": st.fixed_dictionaries({}, optional={"amplitude": NUMBERS,
                                                                                 "count": NUMBERS})}),
    st.fixed_dictionaries({"mesh": st.text(max_size=12)},
                          optional={"scale": NUMBERS, "grow_mm": NUMBERS, "voxel_mm": NUMBERS,
                                    "closing_mm": NUMBERS, "flat_base_mm": NUMBERS}),
    st.fixed_dictionaries({"volume": st.text(max_size=12)},
                          optional={"labels": st.lists(NUMBERS, max_size=3), "above": NUMBERS, "below": NUMBERS,
                                    "fill": st.sampled_from(["none", "3d", "slices", "all"]),
                                    "grow_mm": NUMBERS, "inside": st.fixed_dictionaries({"labels": st.just([1])})}),
    ANY,
)
STRUCTURES = st.fixed_dictionaries(
    {"name": NAMES, "source": SOURCES},
    optional={"group": NAMES, "role": st.sampled_from(["shell", "texture", "paint"]),
              "colour": st.sampled_from(["#aabbcc", "blue", "#12345", "#A1B2C3"]),
              "ink": st.sampled_from(["C", "m", "Y", "K"]), "detail": st.booleans(),
              "mode": st.sampled_from(["inflation", "clipping", "cube", "flat"]), "near_mm": NUMBERS,
              "far_mm": NUMBERS})
OPTIONS = st.fixed_dictionaries({}, optional={
    "faces": NUMBERS, "size_mm": NUMBERS, "paper": st.sampled_from(["A4", "a3", "Letter", "250x350", "B5", "0x0",
                                                                   "9999x10", "nanxnan", ""]),
    "margin_mm": NUMBERS, "paper_mm": NUMBERS, "clearance_mm": NUMBERS, "views": NUMBERS, "dpi": NUMBERS,
    "grammage_gsm": NUMBERS, "bleed_mm": NUMBERS, "stability": st.booleans()})
ENTRIES = st.fixed_dictionaries(
    {"name": st.just("entry"), "title": st.text(max_size=20), "provenance": st.just("synthetic"),
     "licence": st.just("CC0"), "structures": st.lists(STRUCTURES, max_size=4)},
    optional={"procedural": st.booleans(), "options": OPTIONS,
              "groups": st.dictionaries(NAMES, st.fixed_dictionaries({}, optional={"faces": NUMBERS,
                                                                                    "view": NUMBERS,
                                                                                    "min_edge_mm": NUMBERS}),
                                        max_size=2),
              "extra": ANY})


def _load_text(data: bytes) -> Entry | None:
    """load_entry on these bytes as `entry.yaml`: an Entry, or None after one of nestcraft's errors."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "entry.yaml"
        path.write_bytes(data)
        try:
            return load_entry(path)
        except NestcraftError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc)
            return None


@settings(max_examples=300, **SETTINGS)
@given(ENTRIES)
def test_random_entries_validate_or_give_one_catalog_error(doc):
    entry = _load_text(yaml.safe_dump(doc, allow_unicode=True).encode())
    if entry is not None:  # accepted: then it is what was written, with finite numbers only
        assert entry.name == "entry" and len(entry.structures) == len(doc["structures"]) >= 1
        assert all(math.isfinite(v) for v in entry.options.model_dump().values() if isinstance(v, float))
        assert entry.options.paper_thickness_mm > 0


VALID = """name: entry
title: Demo
provenance: synthetic
licence: CC0
procedural: true
options: {faces: 120, size_mm: 150, paper: Letter, margin_mm: 8}
structures:
  - {name: outer, source: {procedural: ellipsoid, radii_mm: [40, 30, 30]}, colour: "#aabbcc"}
  - {name: inner, source: {procedural: ellipsoid, radii_mm: [10, 10, 10]}, group: core}
  - {name: vessel, source: {procedural: lens, radii_mm: [5, 5, 2]}, group: core, role: texture, ink: C}
groups:
  core: {faces: 60}
"""


def test_the_valid_entry_is_valid():
    entry = _load_text(VALID.encode())
    assert entry is not None and entry.group_names() == ["outer", "core"] and entry.options.paper == "Letter"


@settings(max_examples=300, **SETTINGS)
@given(st.lists(st.tuples(st.integers(0, len(VALID)), st.integers(0, 4), st.binary(max_size=4)), min_size=1,
                max_size=4))
def test_mutated_entries_validate_or_give_one_catalog_error(edits):
    """Byte-level edits of a valid entry (deletions, insertions, replacements: broken UTF-8, YAML, fields)."""
    data = bytearray(VALID.encode())
    for at, cut, insert in edits:
        data[at:at + cut] = insert
    _load_text(bytes(data))


# -- meshes ----------------------------------------------------------------------------------------------------

COORDS = st.one_of(st.floats(-100, 100), st.sampled_from([0.0, 1e-12, 1e9, math.nan, math.inf]))


@st.composite
def small_meshes(draw) -> tuple[np.ndarray, np.ndarray]:
    """Random vertex arrays and faces: a tetrahedron or an octahedron perturbed, or triangles at random."""
    if draw(st.booleans()):
        v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float) * 10
        f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
        if draw(st.booleans()):
            v, f = v[:4] + [0, 0, 3], np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
        moves = draw(st.lists(st.tuples(st.integers(0, len(v) - 1), st.integers(0, 2), COORDS), max_size=3))
        for i, axis, x in moves:
            v[i, axis] = x
        drop = draw(st.lists(st.integers(0, len(f) - 1), max_size=3, unique=True))
        f = np.delete(f, drop, axis=0)
        extra = draw(st.lists(st.tuples(*[st.integers(-1, len(v)) for _ in range(3)]), max_size=3))
        f = np.vstack([f, np.array(extra, np.int64).reshape(-1, 3)])
        return v, f
    n = draw(st.integers(0, 8))
    v = np.array(draw(st.lists(st.tuples(COORDS, COORDS, COORDS), min_size=n, max_size=n)), float).reshape(-1, 3)
    f = np.array(draw(st.lists(st.tuples(*[st.integers(0, max(n - 1, 0))] * 3), max_size=10)),
                 np.int64).reshape(-1, 3)
    return v, f


@settings(max_examples=250, **SETTINGS)
@given(small_meshes(), st.booleans())
def test_random_meshes_pass_the_checks_or_give_one_nestcraft_error(mesh, allow_open):
    v, f = mesh
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy RuntimeWarning would be noise printed before the error line
        try:
            surface = prepare_surface(v, f, "random.ply", allow_open=allow_open)
        except NestcraftError as exc:
            assert "random.ply" in str(exc)
            return
    assert isinstance(surface, LoadedSurface)
    assert np.isfinite(surface.vertices).all() and surface.report.non_manifold_edges == 0
    assert allow_open or surface.report.boundary_edges == 0


@settings(max_examples=150, **SETTINGS)
@given(st.sampled_from([".stl", ".obj", ".ply", ".off"]), st.binary(max_size=300), st.booleans())
def test_random_bytes_read_as_a_mesh_or_give_one_input_error(suffix, data, ascii_start):
    if ascii_start:
        data = {".stl": b"solid x\n", ".obj": b"v 0 0 0\n", ".ply": b"ply\nformat ascii 1.0\n",
                ".off": b"OFF\n3 1 0\n"}[suffix] + data
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"random{suffix}"
        path.write_bytes(data)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            try:
                v, f = read_mesh(path)
            except NestcraftError as exc:
                assert str(path) in str(exc)
                return
    assert np.isfinite(v).all() and f.min() >= 0 and f.max() < len(v)


# -- nets ------------------------------------------------------------------------------------------------------

BASE_NETS = [tetra_net(), box_net()]


@st.composite
def mutated_nets(draw) -> Net:
    """An honest net with a few random defects: moved or NaN 2D corners, dropped or added cuts, tabs and
    labels, faces out of range, a wrong page, a split name."""
    piece: Piece = copy.deepcopy(draw(st.sampled_from(BASE_NETS)))
    n_faces, n_vertices = len(piece.faces_3d), len(piece.vertices_3d)
    for _ in range(draw(st.integers(0, 3))):
        kind = draw(st.sampled_from(["move", "nan", "cut", "uncut", "tab", "untab", "label", "face", "page",
                                     "drop_face", "name", "vertex"]))
        if kind == "move":
            piece.faces_2d[draw(st.integers(0, n_faces - 1)), draw(st.integers(0, 2))] += draw(
                st.tuples(st.floats(-50, 50), st.floats(-50, 50)))
        elif kind == "nan":
            piece.faces_2d[draw(st.integers(0, n_faces - 1)), 0, 0] = draw(st.sampled_from([math.nan, math.inf]))
        elif kind == "cut":
            e = sorted(draw(st.tuples(st.integers(0, n_vertices), st.integers(0, n_vertices))))
            piece.cuts = np.vstack([piece.cuts, [e]]).astype(np.int64)
        elif kind == "uncut" and len(piece.cuts):
            piece.cuts = np.delete(piece.cuts, draw(st.integers(0, len(piece.cuts) - 1)), axis=0)
        elif kind == "tab":
            e = tuple(sorted(draw(st.tuples(st.integers(0, n_vertices), st.integers(0, n_vertices)))))
            pts = np.array(draw(st.lists(st.tuples(st.floats(-80, 80), st.floats(-80, 80)), min_size=0,
                                         max_size=5)), float).reshape(-1, 2)
            piece.tabs.append(Tab(edge=e, polygon=pts, label=draw(st.text("0123x", max_size=3))))
        elif kind == "untab" and piece.tabs:
            piece.tabs.pop(draw(st.integers(0, len(piece.tabs) - 1)))
        elif kind == "label" and piece.tabs:
            piece.tabs[draw(st.integers(0, len(piece.tabs) - 1))].label = draw(st.text("0123", max_size=2))
        elif kind == "face":
            piece.faces_3d[draw(st.integers(0, n_faces - 1)), 0] = draw(st.integers(0, n_vertices + 2))
        elif kind == "page":
            piece.page = draw(st.integers(-1, 2))
        elif kind == "drop_face" and n_faces > 1:
            k = draw(st.integers(0, n_faces - 1))
            piece.faces_3d, piece.faces_2d = np.delete(piece.faces_3d, k, 0), np.delete(piece.faces_2d, k, 0)
            n_faces -= 1
        elif kind == "name":
            piece.name, piece.split = draw(st.sampled_from([("cube.1", "unfold"), ("cube.2", "page"), ("", None)]))
        elif kind == "vertex":
            piece.vertices_3d[draw(st.integers(0, n_vertices - 1))] = draw(st.sampled_from([0.0, math.nan, 1e9]))
    pages = draw(st.sampled_from([[], [(210.0, 297.0)], [(20.0, 20.0)]]))
    return Net(pages=pages, pieces=[piece])


@settings(max_examples=200, **SETTINGS)
@given(mutated_nets())
def test_random_nets_give_a_list_of_problems_or_one_nestcraft_error(net):
    try:
        problems = check_net(net)
    except NestcraftError:
        return
    assert isinstance(problems, list) and all(isinstance(p, str) for p in problems)


def test_an_honest_net_has_no_problems_and_a_defect_is_found():
    assert check_net(Net(pages=[], pieces=[tetra_net()])) == []
    broken = copy.deepcopy(tetra_net())
    broken.tabs.pop()
    assert check_net(Net(pages=[], pieces=[broken]))


@pytest.mark.parametrize("where", ["face", "tab"])
def test_a_nan_corner_is_a_problem_not_a_crash(where):
    """The minimal net hypothesis found crashing check_net in shapely (fixed in d971b2d): the honest tetrahedron
    net with one NaN 2D coordinate."""
    piece = tetra_net()
    if where == "face":
        piece.faces_2d[0, 0, 0] = math.nan
    else:
        piece.tabs[0].polygon[0, 0] = math.nan
    problems = check_net(Net(pages=[], pieces=[piece]))
    assert any("not finite (NaN or infinite)" in p for p in problems), problems
