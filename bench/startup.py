"""Where the seconds of a small `nestcraft unfold` go: imports, work, wall (each call a fresh process).

Usage: `.venv/bin/python bench/startup.py [--repeat 3] [--mesh octa-008 --mesh bunny-128] [--flow]
[--modules]`

For each mesh (a Takahashi benchmark name or a path), runs `nestcraft unfold` into a fresh store and a fresh
Prefect home, `--repeat` times, under `python -X importtime`, and prints one markdown row: the median wall
seconds of the process, the seconds of imports (the sum of the top-level entries of `-X importtime`, which
counts every module the command loads, however late), the work (the command's own `total s`: from the
options being checked to the table), split into the steps (the sum of the per-step seconds it prints: step
bodies, cache look-ups, store writes) and the orchestration around them (a `--flow` run's Prefect server
start-up and flow and task runs; a direct run's store opening and export), and whether Prefect, trimesh,
pymeshlab and pyrender were imported. `--modules` also lists, for the last run, the third-party packages
costing over 50 ms with the nestcraft module that imported them. `--flow` times `--flow` runs instead.
The rest of the wall time (interpreter start-up, exit, atexit hooks) is wall - imports - work. CPU s is the
process's user + system time (its children's too): on a busy machine the wall time is inflated by waiting for
a core, the CPU time much less, so it bounds what a quiet machine's wall time would be from below. The load
averages (1, 5, 15 min) are printed before and after.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "takahashi"
ENV = {"PYOPENGL_PLATFORM": "egl", "PREFECT_SERVER_ANALYTICS_ENABLED": "false", "DO_NOT_TRACK": "1",
       "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "120", "PREFECT_LOGGING_LEVEL": "WARNING"}
WATCHED = ("prefect", "trimesh", "pymeshlab", "pyrender", "xarray", "fpdf")
LINE = re.compile(r"import time:\s*(\d+) \|\s*(\d+) \| (\s*)(\S+)")


def say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def imports(stderr: str) -> list[tuple[int, int, int, str]]:
    """(depth, self us, cumulative us, module) of every `-X importtime` line, in the order printed."""
    out = []
    for line in stderr.splitlines():
        m = LINE.match(line)
        if m:
            out.append((len(m.group(3)) // 2, int(m.group(1)), int(m.group(2)), m.group(4)))
    return out


def costly_packages(rows: list[tuple[int, int, int, str]], floor_us: int = 50_000) -> list[tuple[float, str, str]]:
    """(seconds, package, importing module) of third-party imports made by nestcraft code or at run time (`-`),
    and nestcraft modules whose own module-level code takes that long."""
    parent: dict[int, int | None] = {}
    stack: list[int] = []
    for i in range(len(rows) - 1, -1, -1):  # children are printed before their parent
        while stack and rows[stack[-1]][0] >= rows[i][0]:
            stack.pop()
        parent[i] = stack[-1] if stack else None
        stack.append(i)
    out = []
    for i, (_, _, cum, name) in enumerate(rows):
        p = parent[i]
        by = rows[p][3] if p is not None else "-"
        if cum >= floor_us and not name.startswith("nestcraft") and (by.startswith("nestcraft") or by == "-"):
            out.append((cum / 1e6, name, by))
        elif name.startswith("nestcraft") and rows[i][1] >= floor_us:  # module-level work of our own
            out.append((rows[i][1] / 1e6, f"{name} (own code)", by))
    return sorted(out, reverse=True)


STEP_LINE = re.compile(r"^\[\d+/\d+\] (\S+): .*, ([0-9.]+) s$", re.MULTILINE)  # one per step (no terminal)


def load() -> str:
    return " / ".join(f"{x:.2f}" for x in os.getloadavg())


def one_run(mesh: Path, flow: bool) -> tuple[float, float, float, float, float, set[str], list, dict]:
    """Wall, import, work, step and CPU seconds of one `nestcraft unfold` process (its children included: a
    `--flow` run's server), the watched packages it loaded, its import rows and its seconds per step."""
    with tempfile.TemporaryDirectory(prefix="nestcraft-startup-") as tmp:
        env = {**os.environ, **ENV, "PREFECT_HOME": str(Path(tmp) / "prefect")}
        env.pop("PREFECT_API_URL", None)
        args = [sys.executable, "-X", "importtime", "-c", "from nestcraft.cli import app; app()", "unfold",
                str(mesh), "-o", str(Path(tmp) / "out.pdf"), "--store", str(Path(tmp) / "store.zarr"),
                "--flow" if flow else "--no-flow"]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run(args, cwd=tmp, env=env, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode != 0:
        raise SystemExit(f"{mesh.name}: exit {proc.returncode}: {proc.stdout[-500:]} {proc.stderr[-500:]}")
    rows = imports(proc.stderr)
    top = sum(cum for depth, _, cum, _ in rows if depth == 0) / 1e6
    m = re.search(r"│\s*([0-9.]+)\s*│\s*\d+/\d+\s*│", proc.stdout)  # the table's `total s` column
    work = float(m.group(1)) if m else float("nan")
    per_step = {name: float(x) for name, x in STEP_LINE.findall(proc.stdout)}
    loaded = {name.split(".")[0] for _, _, _, name in rows} & set(WATCHED)
    return wall, top, work, sum(per_step.values()), cpu, loaded, rows, per_step


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", action="append", help="Takahashi name or mesh path (default octa-008, bunny-128)")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--flow", action="store_true", help="time `--flow` runs")
    parser.add_argument("--modules", action="store_true", help="list the costly third-party imports")
    args = parser.parse_args(argv)
    meshes = [Path(m) if Path(m).exists() else DATA / f"{m}.off" for m in (args.mesh or ["octa-008", "bunny-128"])]
    say(f"load {load()}; median of {args.repeat} {'--flow ' if args.flow else ''}runs, fresh store")
    say("| mesh | wall s | CPU s | imports s | work s | steps s | orchestration s | other s | loaded |")
    say("|---|---:|---:|---:|---:|---:|---:|---:|---|")
    for mesh in meshes:
        runs = [one_run(mesh, args.flow) for _ in range(args.repeat)]
        wall, imp, work, steps, cpu = (statistics.median(r[k] for r in runs) for k in range(5))
        say(f"| {mesh.stem} | {wall:.2f} | {cpu:.2f} | {imp:.2f} | {work:.2f} | {steps:.2f} | {work - steps:.2f} | "
            f"{wall - imp - work:.2f} | {', '.join(sorted(runs[-1][5])) or '-'} |")
        per_step = runs[len(runs) // 2][7]
        say(f"    steps (one run): {', '.join(f'{k} {v:.1f} s' for k, v in per_step.items())}")
        if args.modules:
            for seconds, name, by in costly_packages(runs[-1][6]):
                say(f"    {seconds:6.3f} s  {name:28s} <- {by}")
    say(f"load {load()} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
