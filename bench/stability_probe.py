"""Why a cut level does or does not stand: per body, what it rests on and how far it moves and turns.

Usage: `.venv/bin/python bench/stability_probe.py ENTRY LEVEL [--out DIR] [--store URL]`

Builds ENTRY (cached steps are reused: give the store of an earlier build), then checks the cut of LEVEL (a
level on the table; an inner level standing in its parent's pieces is not handled) the way the cut step does,
twice: with the set-down on its hull facet (as built) and without it (`rest_tilt_deg=0`, the check before
the set-down). For each pose it prints the set-down tilt, the tilt of the convex-hull facet each piece would
rest on alone (exact geometry, no physics), and every body's support, settling move and turn, and the moves
after settling. This is how the fsaverage skull-pial pair's 4 degree "rocking" was traced to a hull facet
3.9 degrees off level, not to the collision shapes.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("entry")
    ap.add_argument("level")
    ap.add_argument("--out", default="/tmp/nestcraft-stability-probe/out")
    ap.add_argument("--store", default="/tmp/nestcraft-stability-probe/store.zarr")
    args = ap.parse_args()

    from nestcraft.flows.build import build_model
    from nestcraft.geometry.measure import face_areas
    from nestcraft.store import Store
    from nestcraft.tasks.cut.level_cut import subtree_density
    from nestcraft.tasks.stability.assembly import REST_TILT_DEG, Body, check_assembly
    from nestcraft.tasks.stability.physics import shell_inertia
    from nestcraft.tasks.stability.resting import resting_rotation

    result = build_model(args.entry, args.out, args.store, workers=1)
    store = Store(args.store)
    steps = {r.step: r for r in result.records}
    mm = result.size_mm / steps["hierarchy"].result["extent"]
    fit = steps["fit"].result["refs"]
    children = {g: [c for c, p in result.parents.items() if p == g] for g in result.parents}
    if result.parents.get(args.level) is not None:
        raise SystemExit(f"{args.level!r} stands in its parent's pieces, not on the table: not handled here")
    cut = next(r for r in result.records if r.step == "cut"
               and all(f"{args.level}/{p}" in result.pieces for p in r.result["refs"]))
    grammage = 160.0
    areas = {g: float(face_areas(*store.get_mesh(ref)).sum()) for g, ref in fit.items()}
    pieces = [Body(n, store.get_mesh(ref)[0] * mm, store.get_mesh(ref)[1], grammage)
              for n, ref in cut.result["refs"].items()]
    inner = [Body(g, store.get_mesh(fit[g])[0] * mm, store.get_mesh(fit[g])[1],
                  subtree_density(g, children, areas, grammage)) for g in children[args.level]]
    ground = float(store.get_mesh(fit[args.level])[0][:, 2].min()) * mm
    lids = [p.name for p in pieces if p.name.startswith("top")]
    say(f"{args.entry} level {args.level!r}: view #{cut.result['plane']['view_rank']}, pieces "
          + ", ".join(f"{p.name} ({len(p.faces)} faces)" for p in pieces))
    for p in pieces:
        if p.name not in lids:
            s = shell_inertia(p.vertices, p.faces, p.density, p.name)
            tilt = resting_rotation(p.vertices[np.unique(p.faces)], s.centre, 90.0)[1]
            say(f"  {p.name} alone rests on a hull facet {tilt:.2f} deg off level")
    for tilt in (REST_TILT_DEG, 0.0):
        res = check_assembly(pieces, inner, 3.0, removed=lids, ground_z=ground, rest_tilt_deg=tilt)
        say(f"\nrest_tilt_deg {tilt:g}: {'stands' if res.stable else 'fails'}")
        for pose in (res.assembled, res.opened):
            say(f"  {pose.pose}: set down {pose.set_down_deg:.2f} deg, {pose.steps} steps, {pose.wall_s:.1f} s")
            for b in pose.bodies:
                say(f"    {b.name:24s} on {b.support or '-':24s} settle {b.settle_move_mm:5.2f} mm "
                      f"{b.settle_turn_deg:5.2f} deg, then {b.rest_move_mm:5.2f} mm {b.rest_turn_deg:5.2f} deg"
                      + (f"  FAILED {'/'.join(b.failed)}" if b.failed else ""))


if __name__ == "__main__":
    main()
