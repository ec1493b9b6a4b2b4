"""Paper sizes and the page frame: named papers (A4, A3, US Letter, US Legal, Tabloid) or a custom `WxH` in mm.

`parse_paper` is the one place a paper spec is read (CLI `--paper`, catalog `options.paper`, the layout); it
raises ValueError with one line listing the accepted forms, so callers wrap it in their own error type.
`page_frame` turns a paper and a printer margin into the frame the layout packs into; a sheet may be used
portrait or landscape (`PageFrame.turned`), chosen per sheet by the layout.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from nestcraft.errors import UnfoldError


@dataclass(frozen=True)
class Paper:
    """A sheet size in portrait as named (custom sizes keep the order they were given in)."""

    name: str
    width_mm: float
    height_mm: float

    @property
    def size(self) -> tuple[float, float]:
        return self.width_mm, self.height_mm


PAPERS: dict[str, Paper] = {p.name: p for p in (
    Paper("A4", 210.0, 297.0),
    Paper("A3", 297.0, 420.0),
    Paper("Letter", 215.9, 279.4),
    Paper("Legal", 215.9, 355.6),
    Paper("Tabloid", 279.4, 431.8),
)}
ALIASES = {"us letter": "Letter", "usletter": "Letter", "letter": "Letter", "us legal": "Legal",
           "uslegal": "Legal", "legal": "Legal", "tabloid": "Tabloid", "us tabloid": "Tabloid",
           "a4": "A4", "a3": "A3"}
MAX_SIDE_MM = 2000.0  # larger custom sheets are a typo, not a printer
DEFAULT_MARGIN_MM = 10.0
HEADER_MM = 12.0  # band below the top margin: registration marks, sheet number, piece names
FOOTER_MM = 12.0  # band above the bottom margin: registration marks, scale bar, print hint
MARK_INSET_MM = 5.0  # registration mark centre, from the margin corner
MARK_R_MM, MARK_ARM_MM = 2.5, 4.5  # registration mark: circle radius and half-length of the cross
ACCEPTED = ("A4, A3, Letter (US Letter), Legal (US Legal), Tabloid (any case), "
            f"or WxH in mm such as 250x350 (each side > 0 and <= {MAX_SIDE_MM:g})")
_CUSTOM = re.compile(r"^(?P<w>[^x×*]+?)\s*(?:mm)?\s*[x×*]\s*(?P<h>[^x×*]+?)\s*(?:mm)?$")


def parse_paper(spec: str | Paper) -> Paper:
    """The Paper a spec names: a paper name (case-insensitive) or a custom `WxH` in mm; ValueError otherwise."""
    if isinstance(spec, Paper):
        spec = spec.name if spec.name in PAPERS else f"{spec.width_mm:g}x{spec.height_mm:g}"
    if not isinstance(spec, str):
        raise ValueError(f"paper {spec!r} is not a string; expected {ACCEPTED}")
    key = spec.strip().lower()
    alias = re.sub(r"[\s_-]+", " ", key)
    if alias in ALIASES:
        return PAPERS[ALIASES[alias]]
    m = _CUSTOM.match(key)
    if not m:
        raise ValueError(f"paper {spec!r} is not known; expected {ACCEPTED}")
    try:
        w, h = float(m["w"]), float(m["h"])
    except ValueError:
        raise ValueError(f"paper {spec!r}: sides must be numbers in mm; expected {ACCEPTED}") from None
    if not (math.isfinite(w) and math.isfinite(h)) or min(w, h) <= 0 or max(w, h) > MAX_SIDE_MM:
        raise ValueError(f"paper {spec!r} has sides {w:g} x {h:g} mm; expected {ACCEPTED}")
    return Paper(f"{w:g}x{h:g}", w, h)


def paper_name(width_mm: float, height_mm: float) -> str:
    """The name of a sheet of this size in either orientation (e.g. "A4", "A4 landscape"), else "W x H mm"."""
    for p in PAPERS.values():
        if np.allclose(p.size, (width_mm, height_mm)):
            return p.name
        if np.allclose(p.size, (height_mm, width_mm)):
            return f"{p.name} landscape"
    return f"{width_mm:g} x {height_mm:g} mm"


@dataclass(frozen=True)
class PageFrame:
    """A sheet and the rectangle pieces may occupy (mm, origin top-left, y down)."""

    paper: str
    width: float
    height: float
    margin: float

    @property
    def usable(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) of the area for pieces, between the header and footer bands."""
        m = self.margin
        return m, m + HEADER_MM, self.width - m, self.height - m - FOOTER_MM

    @property
    def usable_size(self) -> tuple[float, float]:
        x0, y0, x1, y1 = self.usable
        return x1 - x0, y1 - y0

    def turned(self) -> PageFrame:
        """The same sheet in the other orientation (portrait <-> landscape)."""
        return PageFrame(self.paper, self.height, self.width, self.margin)

    def registration_marks(self) -> np.ndarray:
        """(4, 2) crosshair centres: TL, TR, BL, BR; symmetric under x' = width - x (duplex)."""
        d = self.margin + MARK_INSET_MM
        return np.array([[d, d], [self.width - d, d], [d, self.height - d], [self.width - d, self.height - d]])


def page_frame(paper_spec: str | Paper, margin_mm: float = DEFAULT_MARGIN_MM) -> PageFrame:
    """The portrait frame of a paper spec with a printer margin; UnfoldError for a bad spec or a margin
    that leaves no room for pieces (the header and footer bands sit inside the margin)."""
    try:
        paper = parse_paper(paper_spec)
    except ValueError as exc:
        raise UnfoldError(str(exc), source="paper") from None
    try:
        margin = float(margin_mm)
    except (TypeError, ValueError):
        raise UnfoldError(f"margin_mm={margin_mm!r} is not a length in mm", source="paper") from None
    if not math.isfinite(margin) or margin < 0:
        raise UnfoldError(f"margin_mm={margin_mm!r} must be a length >= 0 mm", source="paper")
    frame = PageFrame(paper.name, paper.width_mm, paper.height_mm, margin)
    uw, uh = frame.usable_size
    if min(uw, uh) <= 0:
        room = min(paper.width_mm / 2, (paper.height_mm - HEADER_MM - FOOTER_MM) / 2)
        raise UnfoldError(f"margin_mm={margin:g} leaves no room on {paper.name} "
                          f"({paper.width_mm:g} x {paper.height_mm:g} mm, with {HEADER_MM:g} + {FOOTER_MM:g} mm "
                          f"header and footer bands); use less than {room:g} mm", source="paper")
    return frame
