"""Layout: real size, pieces inside the usable page area, no overlaps, default size, too-big errors."""

from __future__ import annotations

import copy
import re

import numpy as np
import pytest
import shapely

from nestcraft.errors import UnfoldError
from nestcraft.net import Net
from nestcraft.netcheck import check_net
from nestcraft.tasks.print.layout import PAPER_MM, layout, max_fitting_size, page_frame
from tests.test_netcheck import box_net, tetra_net

EXTENT = 100.0  # reference model size of the hand-made pieces (their largest is 80 mm long)


def pieces():
    return [box_net(name="head/top"), tetra_net(), box_net((30.0, 50.0, 20.0), (2, 3, 2), "box"),
            box_net((12.0, 80.0, 25.0), (1, 4, 1), "slab"), tetra_net(30.0, "small")]


def _outline_points(piece) -> np.ndarray:
    return np.vstack([piece.faces_2d.reshape(-1, 2)] + [t.polygon for t in piece.tabs])


def _fits_somewhere(points: np.ndarray, scale: float, usable: tuple[float, float], step_deg=0.05) -> bool:
    """Brute force, independent of the layout code: does any rotation fit the usable rectangle?"""
    a = np.radians(np.arange(0.0, 180.0, step_deg))
    x = points[:, 0, None] * np.cos(a) - points[:, 1, None] * np.sin(a)
    y = points[:, 0, None] * np.sin(a) + points[:, 1, None] * np.cos(a)
    w, h = (x.max(0) - x.min(0)) * scale, (y.max(0) - y.min(0)) * scale
    return bool(((w <= usable[0]) & (h <= usable[1])).any())


def _assert_placed(net, paper="A4"):
    """Valid net, every polygon inside the usable area, pieces on a page pairwise disjoint."""
    assert check_net(net) == []
    x0, y0, x1, y1 = page_frame(paper).usable
    assert all(pg == PAPER_MM[paper] for pg in net.pages)
    for p in net.pieces:
        pts = _outline_points(p)
        assert (pts.min(axis=0) >= np.array([x0, y0]) - 1e-9).all()
        assert (pts.max(axis=0) <= np.array([x1, y1]) + 1e-9).all()
    for page in range(len(net.pages)):
        shapes = [shapely.union_all([shapely.Polygon(t) for t in p.faces_2d]
                                    + [shapely.Polygon(t.polygon) for t in p.tabs])
                  for p in net.pieces if p.page == page]
        assert shapes, f"page {page} is empty"
        for i in range(len(shapes)):
            for j in range(i + 1, len(shapes)):
                assert shapes[i].intersection(shapes[j]).area == 0.0


def test_layout_real_size_and_valid():
    src = pieces()
    net = layout(src, "A4", size_mm=50.0, model_extent=EXTENT)
    _assert_placed(net)
    cube = net.pieces[0]
    edge = np.linalg.norm(cube.faces_2d[:, [1, 2, 0]] - cube.faces_2d, axis=2)
    assert np.isclose(np.ptp(cube.vertices_3d, axis=0).max(), 20.0)  # 40 mm cube at half size
    assert np.isclose(edge.min(), 20.0) and np.isclose(edge.max(), 20.0 * np.sqrt(2))  # sides, diagonals
    assert len(net.pages) == 1
    assert [p.name for p in net.pieces] == [p.name for p in src]
    assert np.array_equal(src[0].faces_2d, pieces()[0].faces_2d)  # inputs untouched


def test_several_pages_when_needed():
    net = layout(pieces(), "A4", size_mm=135.0, model_extent=EXTENT)
    _assert_placed(net)
    assert len(net.pages) >= 3
    area = sum(shapely.MultiPoint(_outline_points(p)).convex_hull.area for p in net.pieces)
    uw, uh = page_frame("A4").usable_size
    assert len(net.pages) <= len(net.pieces) and area <= len(net.pages) * uw * uh


def test_deterministic_and_seeded():
    a = layout(pieces(), "A4", size_mm=120.0, model_extent=EXTENT)
    b = layout(pieces(), "A4", size_mm=120.0, model_extent=EXTENT)
    assert [p.page for p in a.pieces] == [p.page for p in b.pieces]
    assert all(np.array_equal(p.faces_2d, q.faces_2d) for p, q in zip(a.pieces, b.pieces, strict=True))
    _assert_placed(layout(pieces(), "A4", size_mm=120.0, model_extent=EXTENT, seed=7))


def test_default_size_is_the_largest_that_fits():
    src = pieces()
    size = max_fitting_size(src, "A4", EXTENT)
    net = layout(src, "A4", size_mm=None, model_extent=EXTENT)
    _assert_placed(net)
    assert np.isclose(np.ptp(net.pieces[0].vertices_3d, axis=0).max(), 40.0 * size / EXTENT)
    usable = page_frame("A4").usable_size
    assert all(_fits_somewhere(_outline_points(p), size / EXTENT, usable) for p in src)
    assert not all(_fits_somewhere(_outline_points(p), 1.05 * size / EXTENT, usable) for p in src)
    assert not all(_fits_somewhere(_outline_points(p), 1.005 * size / EXTENT, usable) for p in src)
    with pytest.raises(UnfoldError):
        layout(src, "A4", size_mm=1.05 * size, model_extent=EXTENT)
    assert max_fitting_size(src, "A3", EXTENT) > 1.3 * size


def test_too_big_names_the_piece_and_the_largest_size():
    src = pieces()
    with pytest.raises(UnfoldError) as err:
        layout(src, "A4", size_mm=300.0, model_extent=EXTENT)
    m = re.search(r"piece '([^']+)' is ([\d.]+) x ([\d.]+) mm at size 300 mm; it fits A4 up to ([\d.]+) mm",
                  str(err.value))
    assert m, str(err.value)
    piece = next(p for p in src if p.name == m.group(1))
    fits = float(m.group(4))
    assert fits == max_fitting_size([piece], "A4", EXTENT)
    usable = page_frame("A4").usable_size
    assert not _fits_somewhere(_outline_points(piece), 300.0 / EXTENT, usable)
    assert float(m.group(2)) > min(usable) and float(m.group(2)) >= float(m.group(3))
    _assert_placed(layout([piece], "A4", size_mm=fits, model_extent=EXTENT))
    assert not _fits_somewhere(_outline_points(piece), 1.05 * fits / EXTENT, usable)


def test_y_up_local_frame_is_reflected_onto_the_page():
    src = pieces()[:2]
    for p in src:  # the same patches in a mathematical y-up frame: counter-clockwise = positive area
        p.faces_2d = p.faces_2d * (1.0, -1.0)
        for t in p.tabs:
            t.polygon = t.polygon * (1.0, -1.0)
    assert check_net(Net(pages=[], pieces=src), y_down=False) == []
    _assert_placed(layout(src, "A4", size_mm=50.0, model_extent=EXTENT))


def test_bad_inputs_raise_unfold_errors():
    p = copy.deepcopy(tetra_net())
    p.faces_2d[1] = p.faces_2d[1][::-1]
    with pytest.raises(UnfoldError, match="wound the other way"):
        layout([p], "A4", 50.0, EXTENT)
    with pytest.raises(UnfoldError, match="paper 'B5'"):
        layout(pieces(), "B5", 50.0, EXTENT)
    with pytest.raises(UnfoldError, match="model_extent"):
        layout(pieces(), "A4", 50.0, 0.0)
    with pytest.raises(UnfoldError, match="no pieces"):
        layout([], "A4", 50.0, EXTENT)
