"""Benchmark the unfolding engine on the 36 Takahashi meshes (scaled to 175 mm, tabs included), and their layout.

Usage: `nice .venv/bin/python bench/unfold.py [--workers 2] [--seed 0] [--max-iterations N] [--only a,b]
[--paper A4] [--split 3]`

Prints per mesh: faces, seconds, search iterations and stream of the result, cut edges, patches of the
unfolding, and its layout on `--paper` at the largest size at which each piece fits one page (size,
sheets, share of the printable area used, whether `check_net` passes), then the median time of the meshes
up to 400 faces. `--split F` lays each mesh out again at sqrt(F) times that size, so its patch is F times
the area that just fits a page, which forces page splits: patches, sheets, area used, seconds of the
layout, check_net. The budget is in iterations per stream (the default is `unfolder.MAX_ITERATIONS`), so
nets, iterations, patches and sheets do not depend on the machine; only the seconds do. Korpitsch's
simulated-annealing unfolder with tabs (WSCG 2020) is listed where it was measured (seconds on an i7
3.3 GHz; "fail" = not solved in 100,000 iterations).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from nestcraft.bench import takahashi_mesh
from nestcraft.netcheck import check_net
from nestcraft.tasks.print.layout import area_used, layout
from nestcraft.tasks.unfold.unfolder import MAX_ITERATIONS, unfold

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "takahashi"
SIZE_MM = 175.0
KORPITSCH = {"tiger-112": "65", "bunny-128": "103", "moneybox-196": "324", "bunny-348": "976",
             "pooh-392": "957", "moneybox-392": "2200", "gear-508": "fail", "cat-702": "fail",
             "fish-950": "fail", "mannequin-1376": "fail"}


def read_off(path: Path) -> tuple[np.ndarray, np.ndarray]:
    return takahashi_mesh(path, SIZE_MM)


def say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-iterations", type=int, default=MAX_ITERATIONS)
    ap.add_argument("--only", default="")
    ap.add_argument("--paper", default="A4")
    ap.add_argument("--split", type=float, default=0.0, help="also lay out at sqrt(F) x the fitting size")
    args = ap.parse_args(argv)
    names = sorted(p.stem for p in DATA.glob("*.off"))
    if args.only:
        names = [n for n in names if n in args.only.split(",")]
    rows, split_rows = [], []
    say(f"{'mesh':16s} {'faces':>5s} {'seconds':>8s} {'iters':>6s} {'stream':>6s} {'cuts':>5s} {'patches':>7s} "
        f"{'restarts':>8s} {'Korpitsch s':>11s} {'fits mm':>7s} {'sheets':>6s} {'used':>5s} {'check':>5s}")
    for name in names:
        v, f = read_off(DATA / f"{name}.off")
        t = time.perf_counter()
        r = unfold(v, f, name, seed=args.seed, workers=args.workers, max_iterations=args.max_iterations)
        dt = time.perf_counter() - t
        s = r.stats
        net = layout(r.pieces, args.paper, None, SIZE_MM, seed=args.seed)
        ok = check_net(net) == []
        rows.append((name, len(f), dt, s.n_patches, len(net.pieces), ok))
        say(f"{name:16s} {len(f):5d} {dt:8.2f} {s.iterations:6d} {s.stream:6d} {s.n_cut_edges:5d} {s.n_patches:7d} "
            f"{s.restarts:8d} {KORPITSCH.get(name, ''):>11s} {net.size_mm:7.1f} {len(net.pages):6d} "
            f"{100 * area_used(net):4.0f}% {'ok' if ok else 'FAIL':>5s}")
        if args.split > 0:
            size = float(np.sqrt(args.split)) * net.size_mm
            t = time.perf_counter()
            big = layout(r.pieces, args.paper, size, SIZE_MM, seed=args.seed)
            lt = time.perf_counter() - t
            problems = check_net(big)
            split_rows.append((name, size, len(big.pieces), len(big.pages), area_used(big), lt, not problems))
            say(f"  split x{args.split:g}: {size:.1f} mm, {len(big.pieces)} patches on {len(big.pages)} sheets, "
                f"{100 * area_used(big):.0f}% used, layout {lt:.1f} s, check_net "
                f"{'ok' if not problems else 'FAIL: ' + problems[0]}")
    small = [dt for _, nf, dt, *_ in rows if nf <= 400]
    if small:
        say(f"median seconds, meshes <= 400 faces: {statistics.median(small):.2f} ({len(small)} meshes)")
    say(f"single patch: {sum(p == 1 for _, _, _, p, _, _ in rows)}/{len(rows)} unfolded, "
        f"{sum(n == 1 for *_, n, _ in rows)}/{len(rows)} laid out; "
        f"check_net ok {sum(r[-1] for r in rows)}/{len(rows)}; total {sum(r[2] for r in rows):.1f} s")
    if split_rows:
        say(f"split x{args.split:g}: {sum(r[2] for r in split_rows)} patches on {sum(r[3] for r in split_rows)} sheets "
            f"for {len(split_rows)} meshes (median {statistics.median([r[2] for r in split_rows]):g} patches), "
            f"area used median {100 * statistics.median([r[4] for r in split_rows]):.0f}%, "
            f"layout {sum(r[5] for r in split_rows):.1f} s; check_net ok {sum(r[6] for r in split_rows)}/"
            f"{len(split_rows)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
