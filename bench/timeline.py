"""A build's timeline: when each step item started and ended, in the build process and in its workers.

Usage: `.venv/bin/python bench/timeline.py [--entry catalog/colin27.yaml] [--workers 2] [--trace FILE]`

Runs `nestcraft build` cold (fresh store and Prefect home, in a temporary folder) with `$NESTCRAFT_TRACE` set,
so the progress hook (build process: an item's start and end as the flow sees them) and the workers (`work:`
lines: the body's start and end in the worker process) append one line per event. Prints every item's
start, end and worker seconds relative to the first event, each worker's busy share, and the gaps in which no
worker ran anything (the build process working alone, or waiting): what a pipelined flow could hide.
With `--trace FILE` an existing trace is read instead of building.
"""

# ruff: noqa: T201 - a bench script prints its report
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def build(entry: str, workers: int, folder: Path, trace: Path) -> int:
    """Run a cold build with tracing on; its exit code."""
    cmd = [sys.executable, "-c", "import sys; from nestcraft.cli import app; sys.argv[0] = 'nestcraft'; "
           "sys.exit(app())", "build", entry, "--out", str(folder / "out"), "--store", str(folder / "store.zarr"),
           "--workers", str(workers)]
    env = {**os.environ, "NESTCRAFT_TRACE": str(trace), "PREFECT_HOME": str(folder / "prefect"),
           "PREFECT_LOGGING_LEVEL": "WARNING", "COLUMNS": "200"}
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True).returncode


def read(trace: Path) -> list[tuple[float, int, str, str, str]]:
    """(time, pid, event, step, label) per line."""
    rows = []
    for line in trace.read_text().splitlines():
        t, pid, event, step, label = (line.split("\t") + [""])[:5]
        rows.append((float(t), int(pid), event, step, label))
    return sorted(rows)


def report(rows: list[tuple[float, int, str, str, str]]) -> None:
    """Print items, worker busy shares and idle gaps."""
    t0 = rows[0][0]
    main_pid = next(pid for _, pid, event, _, _ in rows if not event.startswith("work:"))
    work: dict[int, list[tuple[float, float, str, str]]] = {}
    open_: dict[tuple[int, str, str], float] = {}
    for t, pid, event, step, label in rows:
        if event == "work:start":
            open_[(pid, step, label)] = t
        elif event == "work:end" and (pid, step, label) in open_:  # a job stopped before its start was traced
            work.setdefault(pid, []).append((open_.pop((pid, step, label)), t, step, label))
    flow: dict[tuple[str, str], list[float]] = {}
    for t, pid, _event, step, label in rows:
        if pid == main_pid:
            flow.setdefault((step, label), []).append(t)
    end = rows[-1][0]
    print(f"{'step':12s} {'item':28s} {'start':>7s} {'end':>7s} {'flow s':>7s}")
    for (step, label), ts in sorted(flow.items(), key=lambda kv: kv[1][0]):
        print(f"{step:12s} {label[:28]:28s} {ts[0] - t0:7.2f} {ts[-1] - t0:7.2f} {ts[-1] - ts[0]:7.2f}")
    print(f"\nspan {end - t0:.1f} s")
    for pid, spans in sorted(work.items()):
        busy = sum(b - a for a, b, _, _ in spans)
        print(f"worker {pid}: {len(spans)} items, busy {busy:.1f} s ({100 * busy / (end - t0):.0f} %)")
        for a, b, step, label in spans:
            print(f"  {a - t0:7.2f} .. {b - t0:7.2f}  {b - a:5.2f} s  {step} {label[:40]}")
    spans = sorted((a, b) for s in work.values() for a, b, _, _ in s)
    gaps, cursor = [], t0
    for a, b in spans:
        if a > cursor + 0.2:
            gaps.append((cursor, a))
        cursor = max(cursor, b)
    if end > cursor + 0.2:
        gaps.append((cursor, end))
    print(f"no worker busy: {sum(b - a for a, b in gaps):.1f} s in {len(gaps)} gaps over 0.2 s")
    for a, b in gaps:
        before = [(s, lab) for (s, lab), ts in flow.items() if ts[0] <= a + 0.05]
        step = max(before, key=lambda k: flow[k][0]) if before else ("", "")
        print(f"  {a - t0:7.2f} .. {b - t0:7.2f}  {b - a:5.2f} s  (after {step[0]} {step[1]})")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--entry", default="catalog/colin27.yaml")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--trace", default="", help="read this trace instead of building")
    ap.add_argument("--save", default="", help="keep the build's trace in this file")
    ap.add_argument("--keep", default="", help="build in this folder (kept: store, outputs, trace)")
    args = ap.parse_args()
    if args.trace:
        report(read(Path(args.trace)))
        return
    with tempfile.TemporaryDirectory(prefix="nestcraft-timeline-") as tmp:
        folder = Path(args.keep or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        trace = folder / "trace.tsv"
        trace.unlink(missing_ok=True)
        rc = build(args.entry, args.workers, folder, trace)
        if rc:
            raise SystemExit(f"build failed with exit {rc}")
        if args.save:
            shutil.copy(trace, args.save)
        report(read(trace))


if __name__ == "__main__":
    main()
