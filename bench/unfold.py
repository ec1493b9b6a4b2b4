"""Benchmark the unfolding engine on the 36 Takahashi meshes (scaled to 175 mm, tabs included).

Usage: `nice .venv/bin/python bench/unfold.py [--workers 2] [--seed 0] [--max-iterations N] [--only a,b]`

Prints per mesh: faces, seconds, search iterations and stream of the result, cut edges, patches, and the
median time of the meshes up to 400 faces. The budget is in iterations per stream (the default is
`unfolder.MAX_ITERATIONS`), so the nets, iterations and patches do not depend on the machine; only the
seconds do. Korpitsch's simulated-annealing unfolder with tabs (WSCG 2020) is listed where
it was measured (seconds on an i7 3.3 GHz; "fail" = not solved in 100,000 iterations).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from nestcraft.tasks.unfold.unfolder import MAX_ITERATIONS, unfold

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "takahashi"
KORPITSCH = {"tiger-112": "65", "bunny-128": "103", "moneybox-196": "324", "bunny-348": "976",
             "pooh-392": "957", "moneybox-392": "2200", "gear-508": "fail", "cat-702": "fail",
             "fish-950": "fail", "mannequin-1376": "fail"}


def read_off(path: Path) -> tuple[np.ndarray, np.ndarray]:
    tok = path.read_text().split()
    nv, nf = int(tok[1]), int(tok[2])
    v = np.array(tok[4:4 + 3 * nv], float).reshape(nv, 3)
    f = np.array(tok[4 + 3 * nv:4 + 3 * nv + 4 * nf], np.int64).reshape(nf, 4)[:, 1:]
    return (v - v.min(axis=0)) * (175.0 / np.ptp(v, axis=0).max()), f


def say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-iterations", type=int, default=MAX_ITERATIONS)
    ap.add_argument("--only", default="")
    args = ap.parse_args(argv)
    names = sorted(p.stem for p in DATA.glob("*.off"))
    if args.only:
        names = [n for n in names if n in args.only.split(",")]
    rows = []
    say(f"{'mesh':16s} {'faces':>5s} {'seconds':>8s} {'iters':>6s} {'stream':>6s} {'cuts':>5s} {'patches':>7s} "
        f"{'restarts':>8s} {'Korpitsch s':>11s}")
    for name in names:
        v, f = read_off(DATA / f"{name}.off")
        t = time.perf_counter()
        r = unfold(v, f, name, seed=args.seed, workers=args.workers, max_iterations=args.max_iterations)
        dt = time.perf_counter() - t
        s = r.stats
        rows.append((name, len(f), dt, s.n_patches))
        say(f"{name:16s} {len(f):5d} {dt:8.2f} {s.iterations:6d} {s.stream:6d} {s.n_cut_edges:5d} {s.n_patches:7d} "
            f"{s.restarts:8d} {KORPITSCH.get(name, ''):>11s}")
    small = [dt for _, nf, dt, _ in rows if nf <= 400]
    if small:
        say(f"median seconds, meshes <= 400 faces: {statistics.median(small):.2f} ({len(small)} meshes)")
    say(f"single patch: {sum(p == 1 for *_, p in rows)}/{len(rows)}; total {sum(r[2] for r in rows):.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
