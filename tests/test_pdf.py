"""The duplex PDF (pages, sizes, determinism, registration, mirrored backs, labels) and the SVG export."""

from __future__ import annotations

import re
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import shapely
from PIL import Image

from nestcraft.errors import InputError, UnfoldError
from nestcraft.net import Net
from nestcraft.tasks.print.codes import piece_codes
from nestcraft.tasks.print.layout import PageFrame, layout
from nestcraft.tasks.print.pdf import TAB_BACK, TAB_FRONT, write_pdf
from nestcraft.tasks.print.sheet import mark_number, mirrored, readable_angle, sheet_plan
from nestcraft.tasks.print.svg import sheet_svg, write_svgs
from tests.pdf_pages import page_texts
from tests.test_layout import EXTENT, pieces

DPI = 50
PX = DPI / 25.4  # pixels per mm


@pytest.fixture(scope="module")
def net() -> Net:
    n = layout(pieces(), "A4", size_mm=100.0, model_extent=EXTENT)
    assert len(n.pages) == 2
    return n


@pytest.fixture(scope="module")
def pdf(net, tmp_path_factory):
    path = tmp_path_factory.mktemp("pdf") / "model.pdf"
    info = write_pdf(net, path, "Test model ü")
    return path, info


@pytest.fixture(scope="module")
def pngs(pdf):
    path, info = pdf
    subprocess.run(["pdftoppm", "-r", str(DPI), "-png", str(path), str(path.with_suffix(""))], check=True)
    files = sorted(path.parent.glob("model-*.png"), key=lambda p: int(p.stem.rsplit("-", 1)[1]))
    assert len(files) == info.pages
    return [np.asarray(Image.open(f).convert("RGB")).astype(int) for f in files]


def _pdfinfo_sizes(path, pages: int) -> list[str]:
    out = subprocess.run(["pdfinfo", "-f", "1", "-l", str(pages), str(path)], check=True, capture_output=True,
                         text=True).stdout
    return re.findall(r"Page\s+\d+ size:\s+(.*)", out)


def test_pages_and_sizes(pdf, net):
    path, info = pdf
    assert info.sheets == 2 and info.instruction_pages == 2
    assert info.pages == 2 + 2 * len(net.pages) == 6
    sizes = _pdfinfo_sizes(path, info.pages)
    want = [net.pages[0]] * 2 + [pg for pg in net.pages for _ in range(2)]  # portrait or landscape A4
    assert all(sorted(pg) == [210.0, 297.0] for pg in want)
    assert sizes == [f"{w / 25.4 * 72:.2f} x {h / 25.4 * 72:.2f} pts (A4)" for w, h in want], sizes
    assert info.page_sizes == tuple(tuple(map(float, pg)) for pg in want)


def test_without_legend_and_on_a3(tmp_path):
    n = layout(pieces(), "A3", size_mm=100.0, model_extent=EXTENT)
    info = write_pdf(n, tmp_path / "a3.pdf", "A3 model", legend=False)
    assert info.pages == 2 * len(n.pages) and info.instruction_pages == 0
    assert all(s.startswith(("841.89 x 1190.55 pts", "1190.55 x 841.89 pts"))
               for s in _pdfinfo_sizes(tmp_path / "a3.pdf", info.pages))


def test_same_net_same_bytes(pdf, net, tmp_path):
    path, _ = pdf
    again = tmp_path / "again.pdf"
    write_pdf(layout(pieces(), "A4", size_mm=100.0, model_extent=EXTENT), again, "Test model ü")
    assert again.read_bytes() == path.read_bytes()
    write_pdf(net, tmp_path / "other.pdf", "Another title")
    assert (tmp_path / "other.pdf").read_bytes() != path.read_bytes()


def test_text_of_the_pages(pdf):
    path, info = pdf
    text = page_texts(path)
    assert "long edge" in text[0].lower() and "100 %" in text[0] and "160–220 g/m²" in text[0]
    assert "valley" in text[1] and "mountain" in text[1] and "Sheets" in text[1]
    for sheet in range(info.sheets):
        assert f"sheet {sheet + 1} front" in text[2 + 2 * sheet]
        assert f"sheet {sheet + 1} back" in text[3 + 2 * sheet]


def _held_to_light(back: np.ndarray) -> np.ndarray:
    """The back page's pixels as seen through the sheet from the front: long-edge duplex mirrors a portrait
    sheet left to right and a landscape one (turned onto portrait paper by the printer) top to bottom."""
    return back[:, ::-1] if back.shape[0] >= back.shape[1] else back[::-1, :]


def _mark_centres(img: np.ndarray, frame) -> np.ndarray:
    """Centroid (x, y) px of the dark pixels in a 12 mm window around each expected crosshair."""
    dark = img.min(axis=2) < 128
    out = []
    for x, y in frame.registration_marks():
        x0, x1, y0, y1 = (int(round((v) * PX)) for v in (x - 6, x + 6, y - 6, y + 6))
        ys, xs = np.nonzero(dark[y0:y1, x0:x1])
        assert len(xs) > 10, "no registration mark found"
        out.append((x0 + xs.mean(), y0 + ys.mean()))
    return np.array(out)


def test_registration_marks_line_up_through_the_sheet(pngs, net):
    for (w, h), front, back in zip(net.pages, pngs[2::2], pngs[3::2], strict=True):
        frame = PageFrame("A4", w, h, net.margin_mm)
        expected = frame.registration_marks() * PX - 0.5
        f = _mark_centres(front, frame)
        b = _mark_centres(_held_to_light(back), frame)
        assert np.abs(f - b).max() < 1.0, (f, b)
        assert np.abs(f - expected).max() < 1.5, (f, expected)


def _grey(img: np.ndarray, level: float) -> np.ndarray:
    v = round(255 * level)
    return (np.abs(img - v) <= 4).all(axis=2)


def _grow(mask: np.ndarray, r: int = 2) -> np.ndarray:
    out = mask.copy()
    for axis in (0, 1):
        for shift in range(-r, r + 1):
            out |= np.roll(mask, shift, axis=axis)
    return out


def _within(a: np.ndarray, b: np.ndarray) -> float:
    """Share of the pixels of mask a within 2 px of mask b."""
    return float((a & _grow(b)).sum() / a.sum())


def test_back_is_the_front_mirrored(pngs):
    for front, back in zip(pngs[2::2], pngs[3::2], strict=True):
        tabs_front, tabs_back = _grey(front, TAB_FRONT), _grey(back, TAB_BACK)
        assert tabs_front.sum() > 1000 and tabs_back.sum() > 1000
        seen = _held_to_light(tabs_back)
        assert _within(seen, tabs_front) > 0.9 and _within(tabs_front, seen) > 0.9
        assert _within(tabs_back, tabs_front) < 0.5  # the layout is not symmetric: mirroring matters
        paper = front.min(axis=2) < 245  # faces and tabs of the front
        blue = _held_to_light(back[:, :, 2] - back[:, :, 0] > 60)  # valley folds on the back, mirrored
        assert blue.sum() > 100 and _within(blue, paper) > 0.97
        red = back[:, :, 0] - back[:, :, 2] > 60
        assert red.sum() == 0  # all folds of these convex pieces are valleys seen from the inside


def test_labels_are_readable_and_inside_their_piece(net):
    codes = piece_codes(net.pieces)
    for page in range(len(net.pages)):
        plan = sheet_plan(net, page)
        cut_edges = sum(len(p.cuts) for p in net.pieces if p.page == page)
        assert len(plan.numbers) == 2 * cut_edges  # one on the tab, one along the matching edge
        assert plan.small == plan.unfit == 0
        paper = shapely.union_all([shapely.Polygon(t) for _, tris in plan.faces for t in tris]
                                  + [shapely.Polygon(t) for t in plan.tabs]).buffer(0.05)
        for lab in plan.numbers + plan.names:
            assert -90 < lab.angle_deg <= 90 and -90 < mirrored(lab, plan.width).angle_deg <= 90
            assert paper.contains(shapely.Polygon(lab.corners())), lab
        on_page = {codes[p.name].code for p in net.pieces if p.page == page}
        assert all(lab.text.split(" ")[0] in on_page for lab in plan.numbers if " " in lab.text)
        assert {lab.text.split(" ")[0] for lab in plan.names} == {codes[n].tag for n in plan.piece_names}


def test_readable_angles_and_six_nine():
    assert [readable_angle(a) for a in (0, 90, -90, 180, 270, 135, -135, 89.5)] == [0, 90, 90, 0, 90, -45, 45, 89.5]
    assert [mark_number(s) for s in ("6", "9", "8", "69", "12", "18", "10", "66", "A6")] == \
        ["6.", "9.", "8", "69", "12", "18.", "10", "66.", "A6"]


def test_textures_colour_the_faces(net, tmp_path):
    cube = next(p for p in net.pieces if p.name == "head/top")
    red = np.tile(np.array([230, 20, 20], np.uint8), (len(cube.faces_3d), 1))
    write_pdf(net, tmp_path / "tex.pdf", "tex", textures={"head/top": red}, legend=False)
    subprocess.run(["pdftoppm", "-r", str(DPI), "-f", str(1 + 2 * cube.page), "-l", str(1 + 2 * cube.page),
                    "-png", str(tmp_path / "tex.pdf"), str(tmp_path / "tex")], check=True)
    img = np.asarray(Image.open(next(tmp_path.glob("tex-*.png"))).convert("RGB")).astype(int)
    is_red = (img[:, :, 0] > 200) & (img[:, :, 1] < 60) & (img[:, :, 2] < 60)
    area_px = sum(0.5 * abs(np.cross(t[1] - t[0], t[2] - t[0])) for t in cube.faces_2d) * PX**2
    assert 0.8 < is_red.sum() / area_px < 1.1
    with pytest.raises(InputError, match="shape"):
        write_pdf(net, tmp_path / "bad.pdf", "bad", textures={"head/top": red[:3]})
    with pytest.raises(InputError, match="unknown pieces"):
        write_pdf(net, tmp_path / "bad.pdf", "bad", textures={"nope": red})
    with pytest.raises(UnfoldError, match="no pages"):
        write_pdf(Net(pages=[], pieces=net.pieces), tmp_path / "bad.pdf", "bad")


def _svg_segments(path_d: str) -> set:
    segs = set()
    for run in path_d.split("M")[1:]:
        pts = [tuple(float(v) for v in xy.split()) for xy in run.strip().split("L")]
        segs |= {tuple(sorted((a, b))) for a, b in zip(pts[:-1], pts[1:], strict=True)}
    return segs


def test_svg_layers(net, tmp_path):
    ns = {"s": "http://www.w3.org/2000/svg"}
    paths = write_svgs(net, tmp_path)
    assert [p.name for p in paths] == ["sheet-1.svg", "sheet-2.svg"]
    for page, path in enumerate(paths):
        text = path.read_text()
        assert text == sheet_svg(net, page)
        root = ET.fromstring(text)
        w, h = (f"{v:g}" for v in net.pages[page])
        assert root.get("width") == f"{w}mm" and root.get("viewBox") == f"0 0 {w} {h}"
        layers = {g.get("id"): g for g in root.findall("s:g", ns)}
        assert {"cut", "mountain", "valley", "labels"} <= set(layers)
        plan = sheet_plan(net, page)
        want = {tuple(sorted(tuple(round(float(v), 3) for v in p) for p in s)) for s in plan.cut}
        assert _svg_segments(layers["cut"].find("s:path", ns).get("d")) == want
        assert len(_svg_segments(layers["mountain"].find("s:path", ns).get("d"))) == len(plan.mountain)
        assert layers["valley"].find("s:path", ns) is None  # convex pieces: no valleys seen from outside
        assert len(layers["labels"].findall("s:text", ns)) == len(plan.numbers) + len(plan.names)


def test_ink_legend_rows_and_bad_inks(net, tmp_path):
    legend = {"head": [("skin detail", "C")], "brain": [["thalamus", "m"], ("hippocampus", "Y")]}  # JSON: lists
    write_pdf(net, tmp_path / "inks.pdf", "inks", ink_legend=legend)
    text = page_texts(tmp_path / "inks.pdf")
    page = next(t for t in text if "Coloured filters" in t)  # the legend page, or its continuation
    rows = [re.split(r"\s{2,}", line.strip()) for line in page.splitlines()
            if line.strip().startswith(("cyan", "magenta", "yellow"))]
    assert rows == [["cyan", "skin detail", "head", "red filter"], ["magenta", "thalamus", "brain", "green filter"],
                    ["yellow", "hippocampus", "brain", "blue filter"]]
    assert "Seeing inside" in text[0] and "Sheets" in page
    with pytest.raises(InputError, match=r"ink_legend\['head'\]"):
        write_pdf(net, tmp_path / "bad.pdf", "bad", ink_legend={"head": [("skin", "K")]})


def test_svg_textures_layer_from_an_image(net):
    from nestcraft.tasks.print.textures import PieceImage

    piece = next(p for p in net.pieces if p.name == "head/top")
    lo = piece.faces_2d.reshape(-1, 2).min(axis=0) - 2.0
    rgb = np.full((40, 60, 3), 255, np.uint8)
    rgb[:, :30] = (0, 255, 255)
    image = PieceImage(rgb, float(lo[0]), float(lo[1]), 1.0)
    plain = sheet_svg(net, piece.page)
    other = sheet_svg(net, 1 - piece.page, images={"head/top": image})
    assert other == sheet_svg(net, 1 - piece.page)  # no textured piece on that page: unchanged
    text = sheet_svg(net, piece.page, images={"head/top": image})
    assert text.replace(text[text.index("<defs>"):text.index('<g id="cut"')], "").replace(
        ' xmlns:inkscape="http://www.inkscape.org/namespaces/inkscape" xmlns:xlink="http://www.w3.org/1999/xlink"',
        "") == plain  # the layer added, nothing else changed
    root = ET.fromstring(text)
    ns = {"s": "http://www.w3.org/2000/svg"}
    img = root.find("s:g[@id='textures']/s:image", ns)
    assert (float(img.get("width")), float(img.get("height"))) == (60.0, 40.0)
    assert float(img.get("x")) == pytest.approx(lo[0], abs=1e-3)


def test_a_full_legend_continues_on_a_page_of_its_own(net, tmp_path):
    """Twenty inks leave no room for the ink table and the piece codes at full size below the line styles: both
    go on a page of their own, a blank page follows, and the sheets still start on a front (page 5). With no
    inks both tables stay on the legend page."""
    inks = {"body": [[f"structure-{k:02d}", "CMY"[k % 3]] for k in range(20)]}
    info = write_pdf(net, tmp_path / "full.pdf", "Full legend", ink_legend=inks)
    texts = page_texts(tmp_path / "full.pdf")
    assert info.instruction_pages == 4 and info.pages == 4 + 2 * len(net.pages) == len(texts)
    assert len(info.page_sizes) == info.pages
    assert "Legend" in texts[1] and "Sheets and pieces" not in texts[1] and "Coloured filters" not in texts[1]
    assert "Legend (continued)" in texts[2] and "Coloured filters" in texts[2] and "Sheets and pieces" in texts[2]
    assert all(f"structure-{k:02d}" in texts[2] for k in range(20))
    assert "left blank" in texts[3] and "Sheet 1" not in " ".join(texts[:4])
    codes = {pc.code for pc in piece_codes(net.pieces).values()}
    assert all(code in texts[2] for code in codes)
    plain = write_pdf(net, tmp_path / "plain.pdf", "Plain legend")
    assert plain.instruction_pages == 2 and "Sheets and pieces" in page_texts(tmp_path / "plain.pdf")[1]
