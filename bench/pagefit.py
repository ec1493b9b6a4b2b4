"""Benchmark page fitting: Takahashi meshes split into patches that each fit the A4 printable area.

Usage: `nice .venv/bin/python bench/pagefit.py [--seed 0] [--only a,b] [--ratios 1.5,3,6]`

Each mesh is unfolded at 175 mm (as in bench/unfold.py) into its single patch, then scaled so that the
patch's area (faces and tabs) is each ratio times the A4 printable area (190 x 253 mm), and split with
`split_to_fit`. Prints per mesh and ratio: patches, the area lower bound `ceil(area / printable area)`,
the bounding-rectangle share of the page used by the patches, whether the patches pass the net checker
and fit the page, and the seconds of the split (the unfolding is not counted).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from nestcraft.bench import takahashi_mesh as read_off
from nestcraft.net import Net
from nestcraft.netcheck import check_net, signed_areas_2d
from nestcraft.tasks.unfold.pagefit import FaceTooBigError, area_lower_bound, piece_points, split_to_fit
from nestcraft.tasks.unfold.rectfit import convex_hull, fits_page, poly_area
from nestcraft.tasks.unfold.unfolder import unfold

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "takahashi"
A4_USABLE = (190.0, 253.0)


def say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def area_with_tabs(piece) -> float:
    return float(np.abs(signed_areas_2d(np.asarray(piece.faces_2d))).sum()
                 + sum(poly_area(np.asarray(t.polygon, float)) for t in piece.tabs))


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", default="")
    ap.add_argument("--ratios", default="1.5,3,6")
    ap.add_argument("--after", default="", help="start after this mesh (resume a run)")
    args = ap.parse_args(argv)
    ratios = [float(r) for r in args.ratios.split(",")]
    names = sorted(p.stem for p in DATA.glob("*.off"))
    if args.only:
        names = [n for n in names if n in args.only.split(",")]
    if args.after:
        names = [n for n in names if n > args.after]
    page = A4_USABLE[0] * A4_USABLE[1]
    say(f"{'mesh':16s} {'faces':>5s} {'ratio':>5s} {'patches':>7s} {'bound':>5s} {'x bound':>7s} "
        f"{'hull/page':>9s} {'ok':>3s} {'seconds':>7s}")
    totals = {r: [0, 0, 0.0] for r in ratios}
    for name in names:
        v, f = read_off(DATA / f"{name}.off")
        result = unfold(v, f, name, seed=args.seed, workers=1)
        if len(result.pieces) != 1:
            say(f"{name:16s} {len(f):5d} unfolded into {len(result.pieces)} patches; skipped")
            continue
        piece = result.piece
        area = area_with_tabs(piece)
        for r in ratios:
            scale = float(np.sqrt(r * page / area))
            t = time.perf_counter()
            bound = area_lower_bound(piece, scale, A4_USABLE)
            try:
                out = split_to_fit(piece, scale, A4_USABLE, seed=args.seed)
            except FaceTooBigError as err:
                say(f"{name:16s} {len(f):5d} {r:5.1f} a face does not fit: up to {err.max_scale / scale:.0%} "
                    "of this size")
                continue
            dt = time.perf_counter() - t
            fit = all(fits_page(piece_points(p) * scale, A4_USABLE) for p in out)
            ok = fit and (len(out) == 1 or not check_net(Net([], out)))
            hull = np.mean([poly_area(convex_hull(piece_points(p) * scale)) / page for p in out])
            totals[r][0] += len(out)
            totals[r][1] += bound
            totals[r][2] += dt
            say(f"{name:16s} {len(f):5d} {r:5.1f} {len(out):7d} {bound:5d} {len(out) / bound:7.2f} "
                f"{hull:9.2f} {'yes' if ok else 'NO':>3s} {dt:7.2f}")
    for r, (n, b, s) in totals.items():
        say(f"ratio {r:g}: {n} patches against a bound of {b} ({n / max(b, 1):.2f} x), {s:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
