"""CPU seconds of the stability step's convex hulls for a level's children, computed and then found in the
content-keyed cache: the second pass rebuilds every Body (as each plane attempt or worker task does).

    .venv/bin/python bench/hull_cache.py STORE [--level brain]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from profile_steps import GROUPS, _by_name, _cpu, print_scale, say  # noqa: E402

from nestcraft.store import Store  # noqa: E402
from nestcraft.tasks.stability import assembly  # noqa: E402
from nestcraft.tasks.stability.convex_parts import slab_parts  # noqa: E402
from nestcraft.tasks.stability.physics import shell_inertia  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("store")
    ap.add_argument("--level", default="brain")
    args = ap.parse_args()
    store = Store(args.store)
    mm = print_scale(store.get_mesh(r) for r in _by_name(store, "surface").values())
    fitted = _by_name(store, "fitted")
    kids = ["brain"] if args.level == "head" else [g for g in GROUPS if g not in ("head", "brain")]
    results = []
    for label in ("computed", "cached"):
        bodies = [assembly.Body(g, store.get_mesh(fitted[g])[0] * mm, store.get_mesh(fitted[g])[1]) for g in kids]
        shells = [shell_inertia(b.vertices, b.faces, b.density) for b in bodies]
        c0 = _cpu()
        results.append([assembly._hulls(b, s, slab_parts, "slab", {}) for b, s in zip(bodies, shells, strict=True)])
        say(f"{label:9s} cpu_s {_cpu() - c0:6.2f}  hulls {sum(len(h[1]) for h in results[-1])}")
    same = all(a is b for a, b in zip(*results, strict=True))
    say(f"second pass returned the first pass's hulls: {same}")


if __name__ == "__main__":
    main()
