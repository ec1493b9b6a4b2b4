"""Layout: real size, any paper, portrait or landscape sheets, page splits, packing share, too-big faces."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import numpy as np
import pytest
import shapely
from scipy.spatial import ConvexHull

from nestcraft.errors import UnfoldError
from nestcraft.net import Net, net_from_dataset, net_to_dataset
from nestcraft.netcheck import check_net
from nestcraft.store import Store
from nestcraft.tasks.print.layout import area_used, layout, layout_pieces, max_fitting_size, units
from nestcraft.tasks.print.paper import FOOTER_MM, HEADER_MM, parse_paper
from nestcraft.tasks.unfold.pagefit import split_to_fit
from nestcraft.tasks.unfold.unfolder import unfold
from tests.test_netcheck import box_net, tetra_net

EXTENT = 100.0  # reference model size of the hand-made pieces (their largest is 80 mm long)
TAKAHASHI = Path(__file__).parent / "data" / "takahashi"
PAPERS = ["A4", "A3", "Letter", "Legal", "Tabloid", "250x350", "420 x 200"]


def pieces():
    return [box_net(name="head/top"), tetra_net(), box_net((30.0, 50.0, 20.0), (2, 3, 2), "box"),
            box_net((12.0, 80.0, 25.0), (1, 4, 1), "slab"), tetra_net(30.0, "small")]


def blob_mesh(n_vertices: int = 77) -> tuple[np.ndarray, np.ndarray]:
    """A closed, star-shaped, bumpy ellipsoid with 2 n - 4 faces (150 for 77 vertices), about 200 mm long."""
    k = np.arange(n_vertices) + 0.5
    z = 1 - 2 * k / n_vertices
    r, phi = np.sqrt(1 - z**2), np.pi * (1 + 5**0.5) * k
    u = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    f = ConvexHull(u).simplices
    inward = np.einsum("ij,ij->i", np.cross(u[f[:, 1]] - u[f[:, 0]], u[f[:, 2]] - u[f[:, 0]]), u[f].mean(1)) < 0
    f[inward] = f[inward][:, ::-1]
    radius = 1 + 0.12 * np.sin(3 * u[:, 0]) * np.cos(2 * u[:, 1]) + 0.08 * u[:, 2] ** 2
    return u * radius[:, None] * (90.0, 70.0, 60.0), f.astype(np.int64)


def read_off(path: Path) -> tuple[np.ndarray, np.ndarray]:
    tok = path.read_text().split()
    nv, nf = int(tok[1]), int(tok[2])
    v = np.array(tok[4:4 + 3 * nv], float).reshape(nv, 3)
    return v, np.array(tok[4 + 3 * nv:4 + 3 * nv + 4 * nf], np.int64).reshape(nf, 4)[:, 1:]


@pytest.fixture(scope="module")
def unfolded() -> dict:
    """name -> (pieces, model extent): a 150-face piece and a Takahashi mesh, each one patch."""
    out = {}
    for name, (v, f) in {"head/top": blob_mesh(), "bunny": read_off(TAKAHASHI / "bunny-128.off")}.items():
        v = (v - v.min(axis=0)) * (175.0 / np.ptp(v, axis=0).max())
        result = unfold(v, f, name, seed=0, workers=1)
        assert len(result.pieces) == 1 and len(f) in (150, 128)
        out[name] = (result.pieces, 175.0)
    return out


def _outline_points(piece) -> np.ndarray:
    return np.vstack([piece.faces_2d.reshape(-1, 2)] + [t.polygon for t in piece.tabs])


def _usable_sizes(paper: str, margin: float = 10.0) -> list[tuple[float, float]]:
    p = parse_paper(paper)
    bands = HEADER_MM + FOOTER_MM
    return [(p.width_mm - 2 * margin, p.height_mm - 2 * margin - bands),
            (p.height_mm - 2 * margin, p.width_mm - 2 * margin - bands)]


def _fits_somewhere(points: np.ndarray, scale: float, usable: list[tuple[float, float]], step_deg=0.05) -> bool:
    """Brute force, independent of the layout code: does any rotation fit one of the usable rectangles?"""
    a = np.radians(np.arange(0.0, 180.0, step_deg))
    x = points[:, 0, None] * np.cos(a) - points[:, 1, None] * np.sin(a)
    y = points[:, 0, None] * np.sin(a) + points[:, 1, None] * np.cos(a)
    w, h = (x.max(0) - x.min(0)) * scale, (y.max(0) - y.min(0)) * scale
    return any(bool(((w <= uw) & (h <= uh)).any()) for uw, uh in usable)


def _assert_placed(net: Net, paper: str = "A4", margin: float = 10.0) -> None:
    """Valid net; sheets of `paper` portrait or landscape; every polygon inside its sheet's usable area
    (recomputed here from the paper, margin and bands); patches on a sheet pairwise disjoint."""
    assert check_net(net) == []
    p = parse_paper(paper)
    assert net.paper == p.name and net.margin_mm == margin
    for w, h in net.pages:
        assert (w, h) in ((p.width_mm, p.height_mm), (p.height_mm, p.width_mm))
    for piece in net.pieces:
        w, h = net.pages[piece.page]
        pts = _outline_points(piece)
        assert (pts.min(axis=0) >= np.array([margin, margin + HEADER_MM]) - 1e-9).all()
        assert (pts.max(axis=0) <= np.array([w - margin, h - margin - FOOTER_MM]) + 1e-9).all()
    for page in range(len(net.pages)):
        shapes = [shapely.union_all([shapely.Polygon(t) for t in q.faces_2d]
                                    + [shapely.Polygon(t.polygon) for t in q.tabs])
                  for q in net.pieces if q.page == page]
        assert shapes, f"page {page} is empty"
        for i in range(len(shapes)):
            for j in range(i + 1, len(shapes)):
                assert shapes[i].intersection(shapes[j]).area == 0.0


def _share(net: Net) -> float:
    """Area of the patches (faces and tabs) over the sheets' usable areas, recomputed here."""
    covered = sum(shapely.union_all([shapely.Polygon(t) for t in p.faces_2d]
                                    + [shapely.Polygon(t.polygon) for t in p.tabs]).area for p in net.pieces)
    m = net.margin_mm
    return covered / sum((w - 2 * m) * (h - 2 * m - HEADER_MM - FOOTER_MM) for w, h in net.pages)


# -- hand-made pieces ----------------------------------------------------------------------------------------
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
    assert all(p.split is None and p.base == p.name for p in net.pieces)
    assert np.array_equal(src[0].faces_2d, pieces()[0].faces_2d)  # inputs untouched


def test_several_pages_when_needed():
    net = layout(pieces(), "A4", size_mm=135.0, model_extent=EXTENT)
    _assert_placed(net)
    assert len(net.pages) >= 3 and len(net.pieces) == 5
    area = sum(shapely.MultiPoint(_outline_points(p)).convex_hull.area for p in net.pieces)
    uw, uh = _usable_sizes("A4")[0]
    assert len(net.pages) <= len(net.pieces) and area <= len(net.pages) * uw * uh


def test_deterministic_and_seeded():
    a = layout(pieces(), "A4", size_mm=120.0, model_extent=EXTENT)
    b = layout(pieces(), "A4", size_mm=120.0, model_extent=EXTENT)
    assert [p.page for p in a.pieces] == [p.page for p in b.pieces] and a.pages == b.pages
    assert all(np.array_equal(p.faces_2d, q.faces_2d) for p, q in zip(a.pieces, b.pieces, strict=True))
    _assert_placed(layout(pieces(), "A4", size_mm=120.0, model_extent=EXTENT, seed=7))


def test_default_size_is_the_largest_that_fits():
    src = pieces()
    size = max_fitting_size(src, "A4", EXTENT)
    net = layout(src, "A4", size_mm=None, model_extent=EXTENT)
    _assert_placed(net)
    assert len(net.pieces) == len(src)  # one patch per piece
    assert np.isclose(np.ptp(net.pieces[0].vertices_3d, axis=0).max(), 40.0 * size / EXTENT)
    usable = _usable_sizes("A4")
    assert all(_fits_somewhere(_outline_points(p), size / EXTENT, usable) for p in src)
    assert not all(_fits_somewhere(_outline_points(p), 1.005 * size / EXTENT, usable) for p in src)
    assert max_fitting_size(src, "A3", EXTENT) > 1.3 * size
    assert max_fitting_size(src, "A4", EXTENT, margin_mm=5.0) > size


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
    with pytest.raises(UnfoldError, match="paper 'B5' is not known; expected A4, A3, Letter"):
        layout(pieces(), "B5", 50.0, EXTENT)
    with pytest.raises(UnfoldError, match="margin_mm=120 leaves no room on A4"):
        layout(pieces(), "A4", 50.0, EXTENT, margin_mm=120.0)
    with pytest.raises(UnfoldError, match="model_extent"):
        layout(pieces(), "A4", 50.0, 0.0)
    with pytest.raises(UnfoldError, match="no pieces"):
        layout([], "A4", 50.0, EXTENT)


def test_a_face_bigger_than_the_page_is_the_only_size_error():
    """The tetrahedron's faces are equilateral: side s fits 80 x 86 mm up to s = 86 mm (height 74.5)."""
    src = [tetra_net()]  # edge 60 mm at model size 60
    with pytest.raises(UnfoldError) as err:
        layout(src, "100x130", size_mm=95.0, model_extent=60.0)
    m = re.search(r"face \d of piece 'tetra' does not fit the printable area of 100x130 \(80 x 86 mm, "
                  r"110 x 56 mm\) at size 95 mm; the largest size at which every face fits is ([\d.]+) mm",
                  str(err.value))
    assert m, str(err.value)
    limit = float(m.group(1))
    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, np.sqrt(0.75)]])
    assert _fits_somewhere(tri, limit, [(80.0, 86.0)]) and not _fits_somewhere(tri, limit + 0.2, [(80.0, 86.0)])
    net = layout(src, "100x130", size_mm=60.0, model_extent=60.0)  # fits only as several patches
    _assert_placed(net, "100x130")
    assert len(net.pieces) >= 2 and all(p.split == "page" for p in net.pieces)


# -- every paper, the 150-face piece and a Takahashi mesh ----------------------------------------------------
@pytest.mark.parametrize("paper", PAPERS)
def test_every_paper_lays_out_one_patch_per_piece(unfolded, paper):
    for name, (src, extent) in unfolded.items():
        net = layout(src, paper, None, extent)
        _assert_placed(net, paper)
        assert [p.name for p in net.pieces] == [name] and len(net.pages) == 1
        usable = _usable_sizes(paper)
        assert _fits_somewhere(_outline_points(src[0]), net.size_mm / extent, usable)
        sheet = parse_paper(paper)
        if not _fits_somewhere(_outline_points(src[0]), net.size_mm / extent, usable[:1]):
            assert net.pages[0] == (sheet.height_mm, sheet.width_mm), f"{name} fits {paper} only turned"
        assert 0 < area_used(net) < 1 and np.isclose(area_used(net), _share(net))
    net = layout(unfolded["bunny"][0], paper, None, 175.0, margin_mm=5.0)
    _assert_placed(net, paper, margin=5.0)


def test_landscape_sheets_are_used():
    """The bunny's patch is wide: at its largest size on A4 it needs a landscape sheet."""
    src = pieces()
    net = layout(src, "A4", size_mm=None, model_extent=EXTENT)
    shapes = {(w, h) for w, h in net.pages}
    bunny = read_off(TAKAHASHI / "bunny-128.off")
    v = (bunny[0] - bunny[0].min(axis=0)) * (175.0 / np.ptp(bunny[0], axis=0).max())
    wide = layout(unfold(v, bunny[1], "bunny", seed=0, workers=1).pieces, "A4", None, 175.0)
    assert shapes | set(wide.pages) >= {(297.0, 210.0)}
    _assert_placed(wide)


@pytest.mark.parametrize(("name", "factor"), [("head/top", 2.0), ("bunny", 1.6)])
def test_a_size_forcing_splits_gives_checked_patches(unfolded, name, factor):
    src, extent = unfolded[name]
    size = factor * max_fitting_size(src, "A4", extent)
    net = layout(src, "A4", size, extent)
    _assert_placed(net)
    expected = split_to_fit(src[0], size / extent, max(_usable_sizes("A4"), key=lambda s: s[0] * s[1]))
    assert len(net.pieces) == len(expected) >= 2
    assert [p.name for p in net.pieces] == [f"{name}.{k}" for k in range(1, len(expected) + 1)]
    assert all((p.split, p.base, p.split_from) == ("page", name, name) for p in net.pieces)
    assert sorted(map(tuple, np.concatenate([p.faces_3d for p in net.pieces]).tolist())) \
        == sorted(map(tuple, np.asarray(src[0].faces_3d).tolist())), "every face in exactly one patch"
    assert 0 < area_used(net) < 1 and np.isclose(area_used(net), _share(net))
    back = Net.from_json(net.to_json())
    assert check_net(back) == [] and [p.split for p in back.pieces] == ["page"] * len(expected)


def test_unfold_split_patches_are_laid_out_and_split_again():
    """The unfolder's fallback split (patches `<name>.k`) keeps working: at the largest size each of its
    patches is one patch; at a larger size those that no longer fit are split for the page as well."""
    v, f = read_off(TAKAHASHI / "bunny-348.off")
    v = (v - v.min(axis=0)) * (175.0 / np.ptp(v, axis=0).max())
    src = unfold(v, f, "bunny", seed=0, workers=1, max_iterations=0).pieces
    assert len(src) >= 2 and all(p.split is None for p in src)
    net = layout(src, "A4", None, 175.0)
    _assert_placed(net)
    assert [(p.name, p.split) for p in net.pieces] == [(p.name, "unfold") for p in src]
    size = 1.8 * net.size_mm
    big = layout(src, "A4", size, 175.0)
    _assert_placed(big)
    reasons = [p.split for p in big.pieces]
    assert "page" in reasons and "unfold" in reasons
    assert [p.name for p in big.pieces] == [f"bunny.{k}" for k in range(1, len(big.pieces) + 1)]
    for unit in units(src):
        parts = [p for p in big.pieces if p.split_from == unit.name]
        fits = _fits_somewhere(_outline_points(unit), size / 175.0, _usable_sizes("A4"))
        assert len(parts) == (0 if fits else len(split_to_fit(unit, size / 175.0, (277.0, 166.0))))  # noqa: SIM108


def test_layout_pieces_reports_sheets_patches_and_area(tmp_path, unfolded):
    from prefect.logging import disable_run_logger

    src, extent = unfolded["head/top"]
    store = Store(tmp_path / "s.zarr")
    ref, _ = store.put("unfold", net_to_dataset(Net(pages=[], pieces=src)))
    size = 2.0 * max_fitting_size(src, "Letter", extent)
    with disable_run_logger():
        out = layout_pieces.fn([ref], "Letter", size, extent, 0, str(tmp_path / "s.zarr"), margin_mm=8.0)
    net = net_from_dataset(store.get(out["ref"]))
    _assert_placed(net, "Letter", margin=8.0)
    assert out["sheets"] == out["pages"] == len(net.pages) and out["patches"] == len(net.pieces) >= 2
    assert 0 < out["area_used"] < 1 and np.isclose(out["area_used"], _share(net))
    # every printed cut edge once: the unfolder's, plus each page split's (counted by its two tabs' labels)
    unfolded_cuts = {tuple(sorted(map(int, c))) for p in src for c in p.cuts}
    labels = [str(t.label) for p in net.pieces for t in p.tabs]
    assert out["cut_edges"] == len(set(labels)) > len(unfolded_cuts)
