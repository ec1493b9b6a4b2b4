"""Paper thickness in the geometry: the gap a cavity leaves around its child, and the nesting clearance.

Both are at print scale (mm). A sheet of `paper_mm` lies on each papermesh surface; where a fold bulges or a
glued tab doubles it, it takes up to one sheet on each side of a gap, and a glue film GLUE_MM on top:

    cavity gap      = 2 x paper_mm + GLUE_MM                    (0.5 mm for 0.2 mm card; the grown cavity's
                                                                  old floor was 0.35 mm, below that)
    clearance (min) = cavity gap + 2 x paper_mm = 4 x paper_mm + GLUE_MM   (0.9 mm for 0.2 mm card)
    sibling gap     = 2 x cavity gap + 2 x paper_mm                        (1.4 mm for 0.2 mm card)

Between an inner papermesh and its parent's outer surface lie the cavity gap and the parent piece's two walls
(the cavity's sheet and the outer sheet), hence the clearance. A catalog's `clearance_mm` stays a floor:
the clearance used is the larger of the two. Between two siblings lie both their cavity gaps and the two
walls of the parent piece that part the cavities, hence the sibling gap: closer siblings get cavity gaps
under the paper's. `paper_mm=None` keeps the former behaviour (the catalog's
clearance alone, a cavity gap of a share of it), so callers that give no thickness build as before.
"""

from __future__ import annotations

DEFAULT_PAPER_MM = 0.2  # 160 g/m2 card, the catalog's default grammage
GLUE_MM = 0.1  # a film of PVA or stick glue between two sheets


def cavity_gap_mm(paper_mm: float) -> float:
    """Smallest gap between a child papermesh and its cavity (mm): two sheets and a glue film."""
    return 2.0 * paper_mm + GLUE_MM


def min_clearance_mm(paper_mm: float) -> float:
    """Smallest nesting clearance (mm): the cavity gap plus the parent piece's two walls."""
    return cavity_gap_mm(paper_mm) + 2.0 * paper_mm


def nesting_clearance_mm(clearance_mm: float, paper_mm: float | None) -> float:
    """The clearance the fit keeps: the catalog's `clearance_mm`, raised to what the paper needs."""
    return clearance_mm if paper_mm is None else max(clearance_mm, min_clearance_mm(paper_mm))


def sibling_gap_mm(paper_mm: float) -> float:
    """Smallest gap between two sibling papermeshes (mm): a cavity gap around each and two walls between."""
    return 2.0 * cavity_gap_mm(paper_mm) + 2.0 * paper_mm


def walls_mm(cavity_gap: float) -> float:
    """The two sheets of a cavity gap (mm), without its glue film: what must part two cavities, or a cavity
    and its parent's outer surface."""
    return max(cavity_gap - GLUE_MM, 0.0)
