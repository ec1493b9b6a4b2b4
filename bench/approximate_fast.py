"""Where the approximation step's CPU goes: per group of a built entry, CPU seconds per phase of `approximate`.

Runs `approximate` on each group (its shell structures joined, the entry's budget, minimum edge and seed, the
build's print scale) in this process with the phases wrapped in CPU timers (user + sys: the machine is
shared), and prints per group the total, the digest of the papermesh (the rounded one of
bench/profile_steps.py) and the phases, largest first. Phases nest: `refine_fit` holds `closest_faces`,
`_solve` and `_guarded`; `_candidate` holds the decimation, fit and quality fix-up of one candidate.
For before/after pairs with exact digests use bench/approximate_small.py (alternating processes).

    .venv/bin/python bench/approximate_fast.py STORE [--entry catalog/colin27.yaml] [--only head,brain]
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import os
import sys
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from profile_steps import _by_name, _digest, print_scale, say  # noqa: E402

PHASES = {  # module -> functions timed
    "approximate": ["shrink_wrap", "sample_surface", "_presimplified", "_is_sphere", "_candidate", "_fidelity",
                    "_decimate", "refine_fit", "enforce_quality", "mesh_report", "self_intersecting_faces",
                    "untangle"],
    "refine": ["closest_faces", "_solve", "_guarded"],
    "shrinkwrap": ["remesh", "_deform", "hull_wrap"],
}


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def _wrap(module, name: str, totals: dict[str, float]) -> None:
    """Replace `module.name` by a version that adds its CPU seconds to `totals[name]` (outermost call only,
    so a recursive or re-entrant phase is not counted twice)."""
    inner = getattr(module, name)
    depth = [0]

    @functools.wraps(inner)
    def timed(*args, **kwargs):
        depth[0] += 1
        c0 = _cpu()
        try:
            return inner(*args, **kwargs)
        finally:
            depth[0] -= 1
            if not depth[0]:
                totals[name] += _cpu() - c0

    setattr(module, name, timed)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("store")
    ap.add_argument("--entry", default="catalog/colin27.yaml")
    ap.add_argument("--only", default="", help="comma-separated groups")
    args = ap.parse_args()

    from nestcraft.catalog import load_entry
    from nestcraft.geometry.topology import join_meshes
    from nestcraft.store import Store
    from nestcraft.tasks.papermesh import approximate, refine, shrinkwrap
    from nestcraft.tolerances import TOL

    totals: dict[str, float] = defaultdict(float)
    for module in (approximate, refine, shrinkwrap):
        for name in PHASES[module.__name__.rsplit(".", 1)[1]]:
            if hasattr(module, name):
                _wrap(module, name, totals)
    store = Store(args.store)
    surfaces = _by_name(store, "surface")
    meshes = {n: store.get_mesh(r) for n, r in surfaces.items()}
    mm_per_unit = print_scale(meshes.values())
    entry = load_entry(args.entry)
    only = set(filter(None, args.only.split(",")))
    grand = 0.0
    for g in entry.group_names():
        if only and g not in only:
            continue
        V, F = join_meshes(meshes[s.name] for s in entry.structures if s.role == "shell" and s.group_name == g)
        tol = dataclasses.replace(TOL, min_edge_mm=entry.min_edge_mm(g))
        totals.clear()
        c0 = _cpu()
        res = approximate.approximate(V, F, entry.face_budget(g), mm_per_unit, seed=entry.options.seed, tol=tol)
        cpu = _cpu() - c0
        grand += cpu
        say(f"{g:18s} {len(F):7d}f  cpu {cpu:6.2f}  {_digest(res.vertices, res.faces)}  {res.stats.candidate}")
        say("    " + "  ".join(f"{k} {v:.2f}" for k, v in sorted(totals.items(), key=lambda kv: -kv[1]) if v >= 0.005))
    say(f"total cpu {grand:.2f} s")


if __name__ == "__main__":
    main()
