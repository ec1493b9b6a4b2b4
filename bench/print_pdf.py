"""Benchmark the print step: label placement and the PDF of Takahashi nets and of saved nets.

Usage: `nice .venv/bin/python bench/print_pdf.py [--only bunny-128,tiger-112] [--guide] [NET.json ...]`

Per net: sheets, labels, leaders, labels under the 2 mm floor (`small`) and without a free place (`unfit`),
the smallest cap height, the seconds of `write_pdf` and the PDF's size. Takahashi meshes are unfolded
(seed 0, one worker) and laid out on A4 at the largest size that fits; the net JSON files are taken as they
are (e.g. a build's `<entry>.net.json`).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from nestcraft.bench import takahashi_mesh as read_off
from nestcraft.net import Net
from nestcraft.tasks.print.labels import cap_mm
from nestcraft.tasks.print.layout import layout
from nestcraft.tasks.print.pdf import write_pdf
from nestcraft.tasks.print.sheet import sheet_plan
from nestcraft.tasks.unfold.unfolder import unfold

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "takahashi"


def say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def row(name: str, net: Net, guide: bool) -> None:
    plans = [sheet_plan(net, k) for k in range(len(net.pages))]
    labels = [lab for p in plans for lab in p.numbers + p.names]
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        write_pdf(net, Path(tmp) / "net.pdf", name, guide=guide)
        dt = time.perf_counter() - t
        size = (Path(tmp) / "net.pdf").stat().st_size
    say(f"{name:18s} {len(plans):6d} {len(labels):6d} {sum(len(p.leaders) for p in plans):7d} "
        f"{sum(p.small for p in plans):5d} {sum(p.unfit for p in plans):5d} "
        f"{min(cap_mm(lab.size_pt, lab.bold) for lab in labels):7.2f} {dt:8.2f} {size / 1024:8.0f}")


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="bunny-128,tiger-112,kitten-122,moneybox-128")
    ap.add_argument("--guide", action="store_true", help="write the assembly guide pages too")
    ap.add_argument("nets", nargs="*", help="net JSON files (nestcraft-net/1)")
    args = ap.parse_args(argv)
    say(f"{'net':18s} {'sheets':>6s} {'labels':>6s} {'leaders':>7s} {'small':>5s} {'unfit':>5s} {'cap mm':>7s} "
        f"{'seconds':>8s} {'kB':>8s}")
    for name in [n for n in args.only.split(",") if n]:
        v, f = read_off(DATA / f"{name}.off")
        row(name, layout(unfold(v, f, name, seed=0, workers=1).pieces, "A4", None, 175.0), args.guide)
    for path in args.nets:
        row(Path(path).name.split(".")[0], Net.load(path), args.guide)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
