"""The parallel plane search of the Colin27 cut step as a build runs it: two worker processes, as many planes at
once as workers. Per level: the search's wall seconds, then how long the workers stay busy after it returned
(attempts past the chosen plane finishing a phase that can no longer be used: the next step's items wait for
them), the workers' CPU seconds, and the digest of the chosen pieces (the same as a serial search's).

    .venv/bin/python bench/cut_search.py STORE [--workers 2]

The store must be a copy (the cut step only reads it). The machine is shared: compare the tails and CPU.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
TICK = os.sysconf("SC_CLK_TCK")
IDLE_S = 0.3  # a worker whose CPU clock stood still this long is idle


def _cpu(pids: list[int]) -> float:
    """User + system CPU seconds of the worker processes so far (/proc; the fork server is their parent)."""
    total = 0.0
    for pid in pids:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        total += (int(fields[11]) + int(fields[12])) / TICK
    return total


def _until_idle(pids: list[int]) -> float:
    """Wait until no worker has used CPU for IDLE_S; returns when that idle stretch began (perf_counter)."""
    last, since = _cpu(pids), time.perf_counter()
    while time.perf_counter() - since < IDLE_S:
        time.sleep(0.05)
        now = _cpu(pids)
        if now != last:
            last, since = now, time.perf_counter()
    return since


def main() -> None:
    import profile_steps

    from nestcraft.geometry.measure import face_areas
    from nestcraft.store import Store
    from nestcraft.tasks.cut.level_cut import open_level, subtree_density
    from nestcraft.workers import _POOL, StepPool, submit, width

    ap = argparse.ArgumentParser()
    ap.add_argument("store")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    store = Store(a.store)
    surfaces = profile_steps._by_name(store, "surface")
    mm_per_unit = profile_steps.print_scale(store.get_mesh(r) for r in surfaces.values())
    fitted = profile_steps._by_name(store, "fitted")
    views = {store.get(f"viewpoint/{h}").attrs["level"]: f"viewpoint/{h}"
             for h in sorted(os.listdir(Path(a.store) / "viewpoint")) if h != "zarr.json"}
    groups = profile_steps.GROUPS
    children = {"head": ["brain"], "brain": [g for g in groups if g not in ("head", "brain")]}
    children.update({g: [] for g in groups if g not in children})
    areas = {g: float(face_areas(*store.get_mesh(fitted[g])).sum()) for g in groups}
    support = None
    for level in ("head", "brain"):
        kids = {g: store.get_mesh(fitted[g]) for g in children[level]}
        dens = {g: subtree_density(g, children, areas, 160.0) for g in kids}
        dirs = store.get(views[level])["direction"].values
        pool = StepPool(a.workers)
        for f in pool.warm():
            f.result()
        pids = sorted(pool._pool()._processes)  # the worker processes (private, but this is a bench)
        _until_idle(pids)
        token = _POOL.set(pool)
        try:
            c0, t0 = _cpu(pids), time.perf_counter()
            res = open_level(store.get_mesh(fitted[level]), kids, dens, dirs, mm_per_unit, 150, name=level,
                             max_attempts=12, support=support, submit=submit, window=width())
            t1 = time.perf_counter()
        finally:
            _POOL.reset(token)
        t2 = _until_idle(pids)  # the attempts past the chosen plane still running
        cpu = _cpu(pids) - c0
        pool.close()
        pieces = res.cut.pieces
        digest = profile_steps._digest(*[x for p in pieces for x in (p.vertices, p.faces)])
        cut = [a for a in res.attempts if a.cut_s > 0]
        profile_steps.say(f"{level:6s} search {t1 - t0:6.2f} s  tail {t2 - t1:5.2f} s  workers' cpu "
                          f"{cpu:6.2f} s  attempts {len(cut)}  {digest}")
        if level == "head":
            support = {f"head/{p.name}": (p.vertices, p.faces) for p in pieces if not p.name.startswith("top")}


if __name__ == "__main__":
    main()
