"""CPU seconds of shrinking the convex parts of Colin27's stability bodies by the collision margin: the former
linear program (Chebyshev centre) against the centroid interior point of `physics.shrink_hull`, in one run, and
the largest distance between their vertices (they must agree up to round-off).

    .venv/bin/python bench/shrink_hull.py STORE
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from profile_steps import GROUPS, _by_name, _cpu, print_scale, say  # noqa: E402

from nestcraft.store import Store  # noqa: E402
from nestcraft.tasks.stability.assembly import MARGIN_MM  # noqa: E402
from nestcraft.tasks.stability.convex_parts import slab_parts  # noqa: E402
from nestcraft.tasks.stability.physics import shell_inertia, shrink_hull, shrink_hull_by_linprog  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("store")
    args = ap.parse_args()
    store = Store(args.store)
    mm = print_scale(store.get_mesh(r) for r in _by_name(store, "surface").values())
    fitted = _by_name(store, "fitted")
    meshes = {g: store.get_mesh(fitted[g]) for g in GROUPS if g != "head"}
    meshes.update({n: store.get_mesh(r) for n, r in _by_name(store, "piece").items()})
    total = {"linprog": 0.0, "centroid": 0.0}
    worst, n_parts, gone = 0.0, 0, 0
    for name, (V, F) in meshes.items():
        V = V * mm
        s = shell_inertia(V, F, 160.0)
        parts = [(p - s.centre) @ s.axes for p in slab_parts(V, F, source=name)]
        c0 = _cpu()
        old = [shrink_hull_by_linprog(p, MARGIN_MM) for p in parts]
        c1 = _cpu()
        new = [shrink_hull(p, MARGIN_MM) for p in parts]
        c2 = _cpu()
        total["linprog"] += c1 - c0
        total["centroid"] += c2 - c1
        for a, b in zip(new, old, strict=True):
            if len(a) == 0 or len(b) == 0:
                assert len(a) == len(b) == 0, name
                gone += 1
                continue
            d = np.linalg.norm(a[:, None] - b[None], axis=2)
            worst = max(worst, float(d.min(axis=1).max()), float(d.min(axis=0).max()))
        n_parts += len(parts)
        say(f"{name:28s} parts {len(parts):4d}  linprog cpu_s {c1 - c0:6.2f}  centroid cpu_s {c2 - c1:6.2f}")
    say(f"total parts {n_parts} (vanished {gone})  linprog cpu_s {total['linprog']:.2f}  "
        f"centroid cpu_s {total['centroid']:.2f}  largest vertex distance {worst:.3g} mm")


if __name__ == "__main__":
    main()
