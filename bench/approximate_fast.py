"""Where the approximation step's CPU goes: per group of a built entry, CPU seconds per phase of `approximate`.

Runs `approximate` on each group (its shell structures joined, the entry's budget, minimum edge and seed, the
build's print scale) in this process with the phases wrapped in CPU timers (user + sys: the machine is
shared), and prints per group the total, the digest of the papermesh (the rounded one of
bench/profile_steps.py) and the phases, largest first. Phases nest: `refine_fit` holds `closest_faces`,
`_solve` and `_guarded`; `_candidate` holds the decimation, fit and quality fix-up of one candidate.
For before/after pairs with exact digests use bench/approximate_small.py (alternating processes).

`--pairs N`: instead, the kernels changed in session 13 against the versions they replaced (kept in
tests/test_papermesh_fast2_exact.py) on each group's own inputs, N alternating rounds each: `_is_sphere` of
the input, the dense `sample_surface`, the shrink-wrap (its `_deform` steps), a fit (`refine_fit`, 12 rounds
from the group's decimated wrap) and the fidelity's structure side (`_one_sided`); CPU seconds summed over the
rounds, and whether both give the same arrays. The machine is shared: whole-step pairs drown in its noise,
kernel pairs less so.

    .venv/bin/python bench/approximate_fast.py STORE [--entry catalog/colin27.yaml] [--only head,brain]
    .venv/bin/python bench/approximate_fast.py STORE --pairs 3 --only head,hippocampus-left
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


def _pairs(groups: dict, rounds: int) -> None:
    """Former and current kernels on each group's inputs, alternating; CPU s per kernel and side."""
    for g, (V, F) in groups.items():
        _group_pairs(g, V, F, rounds)


def _group_pairs(g: str, V, F, rounds: int) -> None:
    """`_pairs` for one group."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import numpy as np
    import test_papermesh_fast2_exact as former

    from nestcraft.tasks.papermesh import approximate, refine, shrinkwrap

    sample = shrinkwrap.sample_surface(V, F, approximate.DENSE_SAMPLES, 0)
    attract = sample.points[:: approximate.ATTRACT_EVERY]
    W, WF = shrinkwrap.shrink_wrap(sample, attract)
    P, PF = approximate._decimate(W, WF, 150, 0.5)
    own = shrinkwrap.sample_surface(P, PF, approximate.STATS_SAMPLES, 1)
    near = approximate._NearFaces(V, F)
    near.spheres()

    def wrap(deform):
        old = shrinkwrap._deform
        shrinkwrap._deform = deform
        try:
            return shrinkwrap.shrink_wrap(sample, attract)[0]
        finally:
            shrinkwrap._deform = old

    def fit(guarded):
        old = refine._guarded, refine.face_measures
        if guarded is not None:
            refine._guarded = guarded
            refine.face_measures = lambda X, F: (None, None, None)
        try:
            return refine.refine_fit(P, PF, sample, iterations=12, damping=0.3, min_angle_deg=5.0)
        finally:
            refine._guarded, refine.face_measures = old

    def former_guarded(old, new, F, floor, min_edge=0.0, si_old=None, old_measures=None):
        return (*former._guarded_before(old, new, F, floor, min_edge, si_old), None)

    kernels = {
        "_is_sphere": (lambda: former._is_sphere_before(F, len(V)), lambda: approximate._is_sphere(F, len(V))),
        "sample_surface": (lambda: former._sample_surface_before(V, F, approximate.DENSE_SAMPLES)[0],
                           lambda: shrinkwrap.sample_surface(V, F, approximate.DENSE_SAMPLES, tree=False).points),
        "shrink_wrap": (lambda: wrap(former._deform_before), lambda: wrap(shrinkwrap._deform)),
        "refine_fit": (lambda: fit(former_guarded), lambda: fit(None)),
        "_one_sided": (lambda: former._one_sided_gathered(own.points, sample, V, F, 6, near),
                       lambda: approximate._one_sided(own.points, sample, V, F, 6, near)),
    }
    for name, (before, after) in kernels.items():
        cpu = {"before": 0.0, "after": 0.0}
        out = {}
        for _ in range(rounds):
            for side, fn in (("before", before), ("after", after)):
                c0 = _cpu()
                out[side] = fn()
                cpu[side] += _cpu() - c0
        same = np.array_equal(out["before"], out["after"])
        say(f"{g:18s} {name:15s} before {cpu['before']:6.2f}  after {cpu['after']:6.2f}  "
            f"({rounds} rounds, CPU s)  same {same}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("store")
    ap.add_argument("--entry", default="catalog/colin27.yaml")
    ap.add_argument("--only", default="", help="comma-separated groups")
    ap.add_argument("--pairs", type=int, default=0, help="former against current kernels, this many rounds")
    args = ap.parse_args()

    from nestcraft.catalog import load_entry
    from nestcraft.geometry.topology import join_meshes
    from nestcraft.store import Store
    from nestcraft.tasks.papermesh import approximate, refine, shrinkwrap
    from nestcraft.tolerances import TOL

    store = Store(args.store)
    surfaces = _by_name(store, "surface")
    meshes = {n: store.get_mesh(r) for n, r in surfaces.items()}
    mm_per_unit = print_scale(meshes.values())
    entry = load_entry(args.entry)
    only = set(filter(None, args.only.split(",")))
    chosen = [g for g in entry.group_names() if not only or g in only]
    joined = {g: join_meshes(meshes[s.name] for s in entry.structures if s.role == "shell" and s.group_name == g)
              for g in chosen}
    if args.pairs:
        _pairs(joined, args.pairs)
        return
    totals: dict[str, float] = defaultdict(float)
    for module in (approximate, refine, shrinkwrap):
        for name in PHASES[module.__name__.rsplit(".", 1)[1]]:
            if hasattr(module, name):
                _wrap(module, name, totals)
    grand = 0.0
    for g in chosen:
        V, F = joined[g]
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
