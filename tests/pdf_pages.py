"""Where a build's PDF pages are: instructions, assembly guide, then each sheet's front and back, read from the
PDF (pdftotext headers, pdfimages) and checked against the PDF step's result."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

HEADER = re.compile(r"sheet (\d+) (front|back) ·")


def page_texts(pdf: Path) -> list[str]:
    """The text of every page, in order (poppler's pdftotext)."""
    text = subprocess.run(["pdftotext", "-layout", str(pdf), "-"], check=True, capture_output=True, text=True).stdout
    return text.split("\f")[:-1]  # a form feed ends every page


def image_pages(pdf: Path) -> list[int]:
    """1-based page number of every image the PDF draws (poppler's pdfimages)."""
    rows = subprocess.run(["pdfimages", "-list", str(pdf)], capture_output=True, text=True, check=True).stdout
    return [int(line.split()[0]) for line in rows.splitlines()[2:] if line.strip()]


def first_sheet_page(pdf: Path, step: dict) -> int:
    """1-based page of sheet 1's front, after checking the order the PDF step reports: its instruction pages,
    an even number of guide pages (so fronts stay on odd pages), then "sheet k front" and "sheet k back" for
    k = 1..sheets, read from the pages' headers; no page before the sheets has a sheet header."""
    texts = page_texts(pdf)
    first = step["instruction_pages"] + step["guide_pages"] + 1
    assert step["guide_pages"] % 2 == 0 and first % 2 == 1
    assert len(texts) == step["pages"] == first - 1 + 2 * step["sheets"]
    headers = [HEADER.findall(t) for t in texts]
    assert not any(headers[:first - 1]), "a sheet header before the sheets"
    assert [h[:1] for h in headers[first - 1:]] == [[(str(k), side)] for k in range(1, step["sheets"] + 1)
                                                   for side in ("front", "back")]
    if step["guide_pages"]:
        assert "Assembly guide" in texts[step["instruction_pages"]]
    return first


def sheet_images(pdf: Path, step: dict) -> list[int]:
    """Pages of the images drawn on the sheets, after checking that every other image is on a guide page (none
    on the instruction pages) and that the guide, when there is one, has its pictures."""
    first = first_sheet_page(pdf, step)
    pages = image_pages(pdf)
    before = [p for p in pages if p < first]
    assert all(p > step["instruction_pages"] for p in before), before
    assert bool(before) == bool(step["guide_pages"])  # the guide's renders, on its pages only
    return [p for p in pages if p >= first]


def on_fronts(pages: list[int], first: int) -> bool:
    """Every page is a sheet's front: an even number of pages after sheet 1's front."""
    return all(p >= first and (p - first) % 2 == 0 for p in pages)
