"""Paper specs: named sizes in any case, custom WxH in mm, one-line errors, margins that leave room."""

from __future__ import annotations

import pytest

from nestcraft.errors import UnfoldError
from nestcraft.tasks.print.paper import HEADER_MM, PAPERS, page_frame, paper_name, parse_paper


@pytest.mark.parametrize(("spec", "name", "size"), [
    ("A4", "A4", (210.0, 297.0)), ("a3", "A3", (297.0, 420.0)), ("US Letter", "Letter", (215.9, 279.4)),
    ("letter", "Letter", (215.9, 279.4)), ("us-legal", "Legal", (215.9, 355.6)),
    ("TABLOID", "Tabloid", (279.4, 431.8)), ("250x350", "250x350", (250.0, 350.0)),
    ("250 x 350", "250x350", (250.0, 350.0)), ("400 X 300 mm", "400x300", (400.0, 300.0)),
    ("210.5×297", "210.5x297", (210.5, 297.0)),
])
def test_parse_paper_accepts_names_and_custom_sizes(spec, name, size):
    paper = parse_paper(spec)
    assert (paper.name, paper.width_mm, paper.height_mm) == (name, *size)
    assert parse_paper(paper) == paper  # a Paper or its name parses to itself
    assert parse_paper(paper.name) == paper


@pytest.mark.parametrize("spec", ["A5", "", "x100", "abc", "0x100", "-1x100", "infx100", "nanxnan",
                                  "3000x100", "100x2000.5", "1x2x3", None, 4])
def test_parse_paper_rejects_with_one_line_listing_the_forms(spec):
    with pytest.raises(ValueError) as err:
        parse_paper(spec)
    msg = str(err.value)
    assert "\n" not in msg and "A4, A3, Letter" in msg and "WxH in mm" in msg and repr(spec) in msg


def test_page_frame_portrait_and_turned():
    for paper in PAPERS.values():
        frame = page_frame(paper.name.lower())
        assert (frame.width, frame.height, frame.margin) == (paper.width_mm, paper.height_mm, 10.0)
        x0, y0, x1, y1 = frame.usable
        assert (x0, y0) == (10.0, 10.0 + HEADER_MM) and x1 == paper.width_mm - 10.0
        turned = frame.turned()
        assert (turned.width, turned.height) == (frame.height, frame.width)
        assert paper_name(turned.width, turned.height) == f"{paper.name} landscape"
        assert paper_name(frame.width, frame.height) == paper.name
    assert paper_name(250, 350) == "250 x 350 mm"


@pytest.mark.parametrize("margin", [-1.0, float("nan"), float("inf"), 105.0, 500.0, "wide"])
def test_page_frame_rejects_margins_leaving_no_room(margin):
    with pytest.raises(UnfoldError, match="margin_mm"):
        page_frame("A4", margin)


def test_page_frame_bad_paper_is_an_unfold_error():
    with pytest.raises(UnfoldError, match="paper 'B5' is not known"):
        page_frame("B5")
    assert page_frame("A4", 0.0).usable_size == (210.0, 297.0 - 2 * HEADER_MM)
