"""Re-run the cut step (cut + stability, plain functions, serial) of any built entry on its stored inputs and
compare the pieces with the ones its build stored: a faster cut must give the same pieces, bit for bit.

    .venv/bin/python bench/cut_entry.py STORE catalog/ENTRY.yaml [--former REV]

Reads the build's hierarchy and fit records, its ranked views and its pieces (the entry's latest build in the
store), runs `open_level` per cut level as `cut_level_step` does (parents first, an inner level standing in
its parent's re-computed bottom pieces) and prints CPU seconds, the chosen view and whether every piece equals
the stored one, then per attempt its CPU seconds in the cut geometry and in the stability test and its
outcome. `--former REV` runs the cut and stability modules as committed at REV. The store is only read.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from profile_steps import _cpu  # noqa: E402


def _record(store_url: str, refs: set[str], step: str, want: str) -> dict:
    """The stored result of the entry's `step` whose refs the build used (`want`: a key of the result)."""
    folder = Path(store_url) / "_results"
    for f in sorted(folder.glob(f"{step}-*")):
        res = json.loads(json.loads(f.read_text())["result"])
        if step == "hierarchy" or set(res.get(want, {}).values()) <= refs:
            return res
    raise SystemExit(f"{store_url}: no {step} record of this build")


ROWS: list[list] = []  # per attempt: rank, cut CPU s, stability CPU s, the cut's reason


def _timed_attempts(plane_search) -> None:
    """Wrap the search's `cut_plane` and `check_pose` (one by one, in this process) so that every attempt's CPU
    seconds are split into cut and stability; its reason is the search's (`level.attempts`)."""
    cut, pose = plane_search.cut_plane, plane_search.check_pose

    def timed_cut(**kwargs):
        c0 = _cpu()
        out = cut(**kwargs)
        ROWS.append([kwargs["rank"], _cpu() - c0, 0.0, out.attempt.reason])
        return out

    def timed_pose(**kwargs):
        c0 = _cpu()
        try:
            return pose(**kwargs)
        finally:
            ROWS[-1][2] += _cpu() - c0

    plane_search.cut_plane, plane_search.check_pose = timed_cut, timed_pose


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("store")
    ap.add_argument("entry")
    ap.add_argument("--former", default="")
    a = ap.parse_args()
    if a.former:
        import cut_replay
        import stability_checks

        stability_checks._load_former(a.former)
        cut_replay.load_former(a.former, cut_replay.CUT_MODULES + cut_replay.STEP_MODULES)
    from nestcraft.catalog import load_entry
    from nestcraft.geometry.measure import face_areas
    from nestcraft.store import Store
    from nestcraft.tasks.cut import plane_search
    from nestcraft.tasks.cut.level_cut import open_level, subtree_density

    _timed_attempts(plane_search)
    entry = load_entry(a.entry)
    store = Store(a.store)
    refs = set(store.manifests()[entry.name]["refs"])
    tree = _record(a.store, refs, "hierarchy", "")
    fitted = _record(a.store, refs, "fit", "refs")["refs"]
    mm_per_unit = entry.options.size_mm / tree["extent"]
    groups = list(tree["order"])
    children = {g: [c for c in groups if tree["parents"][c] == g] for g in groups}
    views = {store.get(r).attrs["level"]: r for r in sorted(refs) if r.startswith("viewpoint/")}
    stored = {store.get(r).attrs["name"]: r for r in sorted(refs) if r.startswith("piece/")}

    def subtree(g: str) -> list[str]:
        out, stack = [], list(children[g])
        while stack:
            c = stack.pop()
            out.append(c)
            stack += children[c]
        return out

    pieces: dict[str, dict] = {}
    total, same = 0.0, True
    for g in [g for g in groups if children[g]]:
        parent = tree["parents"][g]
        support = ({f"{parent}/{n}": m for n, m in pieces[parent].items() if not n.startswith("top")}
                   if parent in pieces else None)
        kids = {c: store.get_mesh(fitted[c]) for c in children[g]}
        areas = {c: float(face_areas(*store.get_mesh(fitted[c])).sum()) for c in subtree(g)}
        dens = {c: subtree_density(c, children, areas, entry.options.grammage_gsm) for c in kids}
        ROWS.clear()
        c0 = _cpu()
        level = open_level(store.get_mesh(fitted[g]), kids, dens, store.get(views[g])["direction"].values,
                           mm_per_unit, entry.face_budget(g), name=g, start=entry.view_start(g),
                           max_attempts=entry.options.cut_attempts, stability=entry.options.stability,
                           grammage=entry.options.grammage_gsm, support=support,
                           paper_mm=entry.options.paper_thickness_mm)
        cpu = _cpu() - c0
        total += cpu
        pieces[g] = {p.name: (p.vertices, p.faces) for p in level.cut.pieces}
        equal = []
        for p in level.cut.pieces:
            ref = stored.get(f"{g}/{p.name}")
            V, F = store.get_mesh(ref) if ref else (None, None)
            equal.append(ref is not None and np.array_equal(V, p.vertices) and np.array_equal(F, p.faces))
        same &= all(equal) and len(equal) == sum(n.startswith(f"{g}/") for n in stored)
        chosen = next(x for x in level.attempts if x.ok)
        sys.stdout.write(f"{g:10s} cpu {cpu:6.2f} s  view {chosen.rank}  attempts "
                         f"{sum(x.cut_s > 0 for x in level.attempts)}  pieces "
                         f"{'same as stored' if all(equal) else 'DIFFERENT'}\n")
        reasons = {x.rank: x.reason for x in level.attempts}
        for rank, cut, check, why in ROWS:
            reason = reasons.get(rank, why)
            sys.stdout.write(f"  attempt view {rank:3d}  cut {cut:5.2f} s  stability {check:5.2f} s  {reason[:90]}\n")
        sys.stdout.flush()
    sys.stdout.write(f"total cpu {total:.2f} s; {'all pieces same' if same else 'PIECES DIFFER'}\n")


if __name__ == "__main__":
    main()
