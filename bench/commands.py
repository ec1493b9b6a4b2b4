"""Wall time of the user-facing commands, as a new user runs them (each call a fresh process).

Usage: `.venv/bin/python bench/commands.py [--repo DIR] [--skip-build] [--repeat N] [--meshes a,b]`

Times, with a fresh Prefect home and a fresh store per cold run: `nestcraft --help`, `nestcraft unfold` of a
10-face-class mesh (octa-008), bunny-128 and mannequin-1376, then `nestcraft build catalog/colin27.yaml` cold
and warm (same store). `--repo` points at another checkout with its own `.venv` (e.g. a `git worktree` of an
older commit); bench/before_after.py times two checkouts interleaved in one run (issue 14's table). Prints one
markdown table row per command: median and min wall seconds over `--repeat` runs, and the pipeline seconds the
build reports.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV = {"PYOPENGL_PLATFORM": "egl", "PREFECT_SERVER_ANALYTICS_ENABLED": "false", "DO_NOT_TRACK": "1",
       "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "120", "PREFECT_LOGGING_LEVEL": "WARNING",
       "COLUMNS": "1000"}  # rich must not wrap the build's summary line between a figure and its name


def say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def run(repo: Path, args: list[str], home: Path) -> tuple[float, str]:
    """Wall seconds and combined output of one `nestcraft` call in `repo` (fails loudly)."""
    env = {**os.environ, **ENV, "PREFECT_HOME": str(home)}
    t0 = time.perf_counter()
    proc = subprocess.run([str(repo / ".venv/bin/nestcraft"), *args], cwd=repo, env=env, capture_output=True,
                          text=True, check=False)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:  # a failure is a result too (e.g. a net that fails its checks under load)
        last = (proc.stdout + proc.stderr).strip().splitlines()[-1:] or [""]
        say(f"<!-- {' '.join(args)} failed ({proc.returncode}): {last[0][:300]} -->")
        return seconds, f"FAILED exit {proc.returncode}"
    return seconds, proc.stdout + proc.stderr


def pipeline_seconds(output: str) -> str:
    """The pipeline seconds a build's summary reports ('NN.N s pipeline'), if any."""
    m = re.search(r"([0-9]+(?:\.[0-9]+)?)\s*s pipeline", output)
    return m.group(1) if m else "-"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repo", type=Path, default=ROOT)
    parser.add_argument("--skip-build", action="store_true", help="no Colin27 builds (they take minutes)")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--meshes", default="octa-008,bunny-128,mannequin-1376",
                        help="comma-separated Takahashi meshes to unfold (tests/data/takahashi/<name>.off)")
    args = parser.parse_args(argv)
    repo = args.repo.resolve()
    data = repo / "tests/data/takahashi"
    say(f"| command ({repo.name}) | median wall s | min wall s | pipeline s |")
    say("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cases = [("--help", ["--help"])]
        for mesh in filter(None, args.meshes.split(",")):
            cases.append((f"unfold {mesh}", ["unfold", str(data / f"{mesh}.off"), "-o", str(tmp / f"{mesh}.pdf")]))
        for label, cmd in cases:
            times = []
            for k in range(args.repeat):
                home = tmp / f"home-{label.replace(' ', '-')}-{k}"
                cmd_k = [c.replace(".pdf", f"-{k}.pdf") for c in cmd]
                if cmd[0] == "unfold":
                    cmd_k += ["--store", str(tmp / f"store-{label.replace(' ', '-')}-{k}.zarr")]
                times.append(run(repo, cmd_k, home)[0])
            say(f"| `nestcraft {label}` | {statistics.median(times):.2f} | {min(times):.2f} | - |")
        if not args.skip_build:
            home, store, out = tmp / "home-build", tmp / "colin27.zarr", tmp / "colin27"
            build = ["build", "catalog/colin27.yaml", "--out", str(out), "--store", str(store)]
            cold, text = run(repo, build, home)
            say(f"| `nestcraft build colin27` cold | {cold:.1f} | {cold:.1f} | {pipeline_seconds(text)} |")
            warm = [run(repo, build, home) for _ in range(args.repeat)]
            w = [t for t, _ in warm]
            say(f"| `nestcraft build colin27` warm | {statistics.median(w):.1f} | {min(w):.1f} | "
                f"{pipeline_seconds(warm[-1][1])} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
