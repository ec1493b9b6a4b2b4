"""Labels read back from a written PDF: overlaps on every sheet page, the smallest cap height, and whether the
planned labels are drawn where the plan put them (used on the Takahashi nets and on every shipped model)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nestcraft.net import Net
from nestcraft.tasks.print.labels import MIN_CAP_MM, cap_mm
from nestcraft.tasks.print.sheet import mirrored, sheet_plan
from tests.pdf_boxes import overlaps, read_pages


def sheet_problems(pdf_path, plans) -> tuple[list[str], float, int]:
    """Overlaps read from the PDF's sheet pages, the smallest cap height of their labels and how many
    planned labels were found at their planned place (a check of the reader itself)."""
    pages = [p for p in read_pages(pdf_path) if p.header().startswith("sheet ")]
    assert len(pages) == 2 * len(plans)
    problems, caps, found = [], [], 0
    for k, plan in enumerate(plans):
        for page, back in ((pages[2 * k], False), (pages[2 * k + 1], True)):
            assert page.header().startswith(f"sheet {k + 1} {'back' if back else 'front'}")
            problems += overlaps(page)
            caps += [t.cap_mm for t in page.texts if np.isfinite(t.cap_mm)]
            drawn = {}
            for t in page.texts:
                drawn.setdefault(t.text, []).append(t.polygon)
            for lab in (plan.numbers if back else plan.names):
                lab = mirrored(lab, plan.width, plan.height) if back else lab
                want = lab.corners()  # the same corners in the same order, within 0.1 mm
                if any(np.abs(p - want).max() < 0.1 for p in drawn.get(lab.text, [])):
                    found += 1
    return problems, min(caps), found


def assert_labels_legible(pdf_path: Path, net: Net) -> float:
    """Every label of `pdf_path` (the PDF written for `net`) clear of other labels, lines and tab outlines; the
    planned labels found where planned; every number and name at least MIN_CAP_MM high as printed (read from
    the PDF's own glyph boxes and text matrices: a number with no room in its patch goes to the free sheet space
    beside it, farther out where that is taken, and a crowded corner's numbers are placed again first).
    Returns the smallest cap height (mm)."""
    plans = [sheet_plan(net, k) for k in range(len(net.pages))]
    problems, smallest, found = sheet_problems(pdf_path, plans)
    assert problems == [], problems[:5]  # no label over another label, a line or a tab outline
    planned = sum(len(p.numbers) + len(p.names) for p in plans)
    assert found >= 0.99 * planned  # the reader sees the planned labels where they were planned
    assert all(p.unfit == 0 for p in plans)
    numbers = [lab for p in plans for lab in p.numbers]
    under = [lab.text for lab in numbers if cap_mm(lab.size_pt) < MIN_CAP_MM]
    assert under == [] and sum(p.small for p in plans) == 0, under[:10]
    assert smallest >= MIN_CAP_MM - 1e-3, smallest  # as printed: every text of every sheet page
    return smallest
