"""The plane search's rejected stability checks with and without `fail_fast`: steps, CPU seconds and verdicts.

    .venv/bin/python bench/stability_fail_fast.py STORE [--entry catalog/colin27.yaml] [--repeat 2] [--search]

Runs the cut step of the entry serially on its stored inputs (`bench/cut_entry.py`: parents first, an inner level
in its parent's bottom pieces, the pieces compared with the stored ones) and records every `check_stability` call
the search makes. Each recorded check is then replayed alternately without and with `fail_fast` (`--repeat`
pairs, CPU seconds of this process, user + sys; the machine is shared, so pairs are measured back to back): a
rejected check must keep its verdict with fewer steps, a passing one must give the equal result. `--search` runs
the cut step a second time with `fail_fast` wired into the search (`Stands`' `check_assembly`) and compares the
chosen views and pieces with the first run. The store is only read.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import io
import re
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import cut_entry  # noqa: E402
from profile_steps import _cpu, say  # noqa: E402


def _cut(store: str, entry: str) -> tuple[list[str], float]:
    """`cut_entry`'s output lines for the entry and the CPU seconds of the run."""
    out, argv = io.StringIO(), sys.argv
    sys.argv = [argv[0], store, entry]  # cut_entry reads its arguments from there
    try:
        c0 = _cpu()
        with contextlib.redirect_stdout(out):
            cut_entry.main()
        return out.getvalue().splitlines(), _cpu() - c0
    finally:
        sys.argv = argv


def _level(bodies) -> str:
    """Which level a check belongs to: brain's children are in the brain's checks, the brain in the head's."""
    names = {b.name for b in bodies}
    return "brain" if "thalamus" in names else "head" if "brain" in names else "?"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("store")
    ap.add_argument("--entry", default="catalog/colin27.yaml")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--search", action="store_true")
    a = ap.parse_args()

    from nestcraft.tasks.cut import level_cut
    from nestcraft.tasks.stability import assembly

    plain = assembly.check_stability
    direct = hasattr(level_cut, "check_stability")  # `Stands` simulates each pose itself, not by check_assembly
    calls: list[tuple[tuple, dict, object]] = []

    def recorded(*args, **kwargs):
        res = plain(*args, **kwargs)
        calls.append((args, {k: v for k, v in kwargs.items() if k != "stop"}, res))
        return res

    assembly.check_stability = recorded
    if direct:
        level_cut.check_stability = recorded
    try:
        lines, cut_cpu = _cut(a.store, a.entry)
    finally:
        assembly.check_stability = plain
        if direct:
            level_cut.check_stability = plain
    for line in lines:
        say(line)
    say(f"cut step (serial, plain): cpu {cut_cpu:.2f} s, {len(calls)} stability checks")

    watch_call = assembly._FailWatch.__call__
    watched = {"s": 0.0, "samples": 0}

    def timed_watch(self, *args, **kwargs):  # the watch's own CPU, the overhead a passing check pays
        t0 = time.process_time()
        try:
            return watch_call(self, *args, **kwargs)
        finally:
            watched["s"] += time.process_time() - t0
            watched["samples"] += 1

    assembly._FailWatch.__call__ = timed_watch
    say("\nlevel  pose       verdict  steps plain -> fail_fast  cpu_s plain / fail_fast (pairs)  same")
    totals = {"rejected": [0.0, 0.0, 0, 0], "passed": [0.0, 0.0, 0, 0]}
    for args, kwargs, first in calls:
        runs = {False: [], True: []}
        for _ in range(a.repeat):
            for fast in (False, True):
                c0 = _cpu()
                res = plain(*args, fail_fast=fast, **kwargs)
                runs[fast].append((_cpu() - c0, res))
        slow_res, fast_res = runs[False][0][1], runs[True][0][1]
        assert all(r == first for _, r in runs[False]), "the plain replay differs from the search's check"
        assert all(r == fast_res for _, r in runs[True]), "fail_fast runs differ"
        assert fast_res.stable == slow_res.stable, "the verdict moved"
        if slow_res.stable:
            assert fast_res == slow_res, "a passing check changed"
        cpu = {f: min(c for c, _ in runs[f]) for f in runs}
        kind = "passed" if slow_res.stable else "rejected"
        t = totals[kind]
        t[0] += cpu[False]
        t[1] += cpu[True]
        t[2] += slow_res.steps
        t[3] += fast_res.steps
        pairs = " ".join(f"{runs[False][i][0]:.2f}/{runs[True][i][0]:.2f}" for i in range(a.repeat))
        failed = [b.name for b in fast_res.bodies if b.failed]
        say(f"{_level(args[0]):6s} {slow_res.pose:10s} {str(slow_res.stable):7s}  {slow_res.steps:5d} -> "
            f"{fast_res.steps:5d}        {pairs:30s}  {'equal' if fast_res == slow_res else 'stopped'} "
            f"{failed if failed else ''}")
        if not slow_res.stable:
            say(f"       fail_fast: {fast_res.failures[0][:150]}")
            say(f"       plain:     {slow_res.failures[0][:150]}")
    assembly._FailWatch.__call__ = watch_call
    for kind, (c_plain, c_fast, s_plain, s_fast) in totals.items():
        say(f"{kind}: steps {s_plain} -> {s_fast}, cpu {c_plain:.2f} -> {c_fast:.2f} s (min of the pairs)")
    say(f"the watch itself: {watched['s']:.3f} CPU s over {watched['samples']} samples of the fail_fast runs "
        f"({1e6 * watched['s'] / max(watched['samples'], 1):.0f} us per sample)")

    if a.search:
        name = "check_stability" if direct else "check_assembly"  # what `Stands` calls
        whole = getattr(level_cut, name)
        setattr(level_cut, name, functools.partial(whole, fail_fast=True))
        try:
            fast_lines, fast_cpu = _cut(a.store, a.entry)
        finally:
            setattr(level_cut, name, whole)
        chosen = [ln for ln in lines if " view " in ln and "attempt" not in ln.split()[0]]
        fast_chosen = [ln for ln in fast_lines if " view " in ln and "attempt" not in ln.split()[0]]
        for line in fast_lines:
            say(line)
        say(f"cut step (serial) with fail_fast in the search: cpu {fast_cpu:.2f} s (plain {cut_cpu:.2f} s, "
            "one run each, not alternated)")
        views = [re.sub(r"cpu +[\d.]+ s +", "", ln) for ln in chosen]  # level, view, attempts, pieces
        fast_views = [re.sub(r"cpu +[\d.]+ s +", "", ln) for ln in fast_chosen]
        say(f"same chosen views and pieces: {views == fast_views} {fast_views}")


if __name__ == "__main__":
    main()
