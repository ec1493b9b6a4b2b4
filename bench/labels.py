"""Label sizes of saved nets: how many edge and tab numbers are printed under the 2 mm cap floor, the smallest
cap, how many carry a leader and how many of those sit in the free sheet space beside their patch, the wall and
CPU seconds `sheet_plan` takes per net, and the note the PDF step logs (labels.legibility_note).

Usage: `nice .venv/bin/python bench/labels.py NET.json [NET.json ...]` (a build's `<entry>.net.json`).
With `--pdf DIR`: also write each net's PDF into DIR and run tests/label_checks.py's check on it (text boxes
read back from the PDF: no label over another, a line or a tab outline).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import shapely  # noqa: E402

from nestcraft.net import Net  # noqa: E402
from nestcraft.tasks.print.labels import MIN_CAP_MM, cap_mm, legibility_note  # noqa: E402
from nestcraft.tasks.print.sheet import sheet_plan  # noqa: E402


def measure(path: Path) -> dict:
    """Counts and seconds of one saved net's sheet plans."""
    net = Net.load(str(path))
    start, cpu = time.perf_counter(), time.process_time()
    plans = [sheet_plan(net, k) for k in range(len(net.pages))]
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
    numbers = [lab for p in plans for lab in p.numbers]
    outside = 0
    for plan in plans:  # a label whose box touches no face or tab sits in the free sheet space
        tree = shapely.STRtree([shapely.Polygon(t) for _, tris in plan.faces for t in tris]
                               + [shapely.Polygon(t) for t in plan.tabs])
        outside += sum(len(tree.query(shapely.Polygon(lab.corners()), predicate="intersects")) == 0
                       for lab in plan.numbers)
    caps = [cap_mm(lab.size_pt) for lab in numbers]
    return {"net": net, "plans": plans, "pages": len(plans), "numbers": len(numbers),
            "under": sum(c < MIN_CAP_MM for c in caps), "smallest": min(caps, default=float("nan")),
            "leaders": sum(lab.leader is not None for lab in numbers), "outside": outside,
            "unfit": sum(p.unfit for p in plans), "seconds": seconds, "cpu": cpu,
            "note": legibility_note(plans, net.size_mm)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("nets", nargs="+", type=Path)
    parser.add_argument("--pdf", type=Path, default=None)
    args = parser.parse_args()
    for path in args.nets:
        m = measure(path)
        line = (f"{path}: {m['pages']} pages, {m['numbers']} numbers, {m['under']} under {MIN_CAP_MM:g} mm, "
                f"smallest cap {m['smallest']:.2f} mm, {m['leaders']} with a leader ({m['outside']} beside the "
                f"patch), {m['unfit']} unfit, sheet_plan {m['seconds']:.1f} s ({m['cpu']:.1f} s CPU); "
                f"note: {m['note']}")
        if args.pdf is not None:
            from nestcraft.tasks.print.pdf import write_pdf
            from tests.label_checks import assert_labels_legible

            out = args.pdf / (path.name.removesuffix(".net.json") + ".pdf")
            write_pdf(m["net"], out, path.stem)
            try:
                line += f"; PDF check passed, smallest cap as printed {assert_labels_legible(out, m['net']):.2f} mm"
            except AssertionError as err:
                line += f"; PDF check FAILED: {str(err)[:200]}"
        print(line, flush=True)  # noqa: T201


if __name__ == "__main__":
    main()
