"""Cold build of one catalog entry (default Colin27) into a fresh store: wall, CPU and per-step seconds.

Usage: `.venv/bin/python bench/colin27_cold.py [--entry catalog/colin27.yaml] [--workers 2] [--keep DIR]
[-- extra build options, e.g. --size-mm 180 --paper A4]`

Runs `nestcraft build` in a child process with a new store and output folder (in a temporary folder, or
`--keep DIR`) and prints one block: the load averages before and after (the machine is shared: other jobs
inflate the wall time, the CPU time much less), the process's wall seconds, the CPU seconds of the build
process and of the children it reaped (its Prefect server; not the step workers, which the forkserver starts
and which are not reaped into it: their CPU is best read with bench/profile_steps.py), the build's own split
(imports, Prefect start-up, pipeline, finishing), each step's wall seconds as the build prints them
(`[i/11] step: ...`), and the five longest items of the build's step table (wall seconds inside a worker).
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STEP = re.compile(r"^\[(\d+)/\d+\] (\w+): (\d+) items?, (\d+) ran, (\d+) cached, ([\d.]+) s")
ITEM = re.compile(r"^│ (\w+)\s+│ (\S+)\s+│ (\w+)\s+│\s+([\d.]+) │")
SUMMARY = re.compile(r"([\d.]+) s wall: ([\d.]+) s imports, ([\d.]+) s start-up, ([\d.]+) s pipeline, "
                     r"([\d.]+) s finishing")


def say(*parts: object) -> None:
    """One line on stdout."""
    sys.stdout.write(" ".join(str(p) for p in parts) + "\n")


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def cold_build(entry: str, workers: int, folder: Path, extra: list[str]) -> dict:
    """Run the build; return its figures and the lines it printed."""
    cmd = [sys.executable, "-c", "import sys; from nestcraft.cli import app; sys.argv[0] = 'nestcraft'; "
           "sys.exit(app())", "build", entry, "--out", str(folder / "out"), "--store", str(folder / "store.zarr"),
           "--workers", str(workers), *extra]
    load0 = os.getloadavg()
    cpu0, t0 = _children_cpu(), time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, "COLUMNS": "200", "PREFECT_LOGGING_LEVEL": "WARNING"})
    wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    lines = proc.stdout.splitlines()
    return {"rc": proc.returncode, "wall": wall, "cpu": cpu, "load": (load0, os.getloadavg()), "lines": lines,
            "stderr": proc.stderr[-2000:]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--entry", default="catalog/colin27.yaml")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--keep", default="", help="folder for the store and outputs (default: a temporary one)")
    ap.add_argument("extra", nargs="*", help="further `nestcraft build` options, after --")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="nestcraft-cold-") as tmp:
        folder = Path(args.keep or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        r = cold_build(args.entry, args.workers, folder, args.extra)
    (l1, l5, _), (m1, m5, _) = r["load"]
    say(f"{args.entry} {' '.join(args.extra)} --workers {args.workers}: exit {r['rc']}")
    say(f"load average before {l1:.2f} / {l5:.2f}, after {m1:.2f} / {m5:.2f} (1 / 5 min)")
    say(f"wall {r['wall']:.1f} s, CPU {r['cpu']:.1f} s (the build process and the children it reaped, not the "
        "step workers)")
    items = []
    for line in r["lines"]:
        if m := SUMMARY.search(line):
            say(f"build: {m[1]} s wall = {m[2]} imports + {m[3]} start-up + {m[4]} pipeline + {m[5]} finishing")
        elif m := STEP.match(line):
            say(f"  step {m[2]:12s} {m[3]:>2s} items, {m[4]:>2s} ran: {float(m[6]):7.1f} s")
        elif m := ITEM.match(line):
            items.append((float(m[4]), m[1], m[2]))
    for seconds, step, item in sorted(items, reverse=True)[:5]:
        say(f"  longest: {step} {item} {seconds:.1f} s")
    for line in r["lines"]:
        if "sheets" in line or "printable area" in line:
            say(line.strip())
    if r["rc"]:
        say(r["stderr"])
        raise SystemExit(r["rc"])


if __name__ == "__main__":
    main()
