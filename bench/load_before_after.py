"""The load step per structure, before (a git revision) and after (this checkout), in alternating processes.

Each round runs `bench/profile_steps.py STORE --steps load` once on a snapshot of REV (`git archive`, laid out
as the installed package: nestcraft/, nestcraft/tasks, nestcraft/flows) and once on the checkout, so both
see the same machine load; prints per structure the least CPU seconds of the rounds and whether the surface
and report digests agree in every run.

    .venv/bin/python bench/load_before_after.py STORE [--rev HEAD~3] [--rounds 2] [--only head,brain]
"""

from __future__ import annotations

import argparse
import io
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LAUNCH = """import runpy, sys
sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in getattr(f, "__module__", "")
                    and "editable" not in getattr(f, "__name__", "")]
sys.path.insert(0, {snapshot!r})
sys.argv = sys.argv[1:]
runpy.run_path(sys.argv[0], run_name="__main__")
"""


def snapshot(rev: str, into: Path) -> Path:
    """REV's nestcraft, tasks and flows under `into`, laid out as the package imports them."""
    raw = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "nestcraft", "tasks", "flows"],
                         check=True, capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(raw)) as tar:
        tar.extractall(into / "x", filter="data")
    (into / "x" / "nestcraft").rename(into / "nestcraft")
    (into / "x" / "tasks").rename(into / "nestcraft" / "tasks")
    (into / "x" / "flows").rename(into / "nestcraft" / "flows")
    return into


def rows(cmd: list[str]) -> dict[str, tuple[float, str]]:
    """name -> (cpu s, surface digest + report digest) from one profile_steps run."""
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT).stdout
    found = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 8 and parts[0] == "load" and parts[1] != "total" and "report" in parts:
            found.setdefault(parts[1], (float(parts[2]), parts[4] + "/" + parts[-1]))
    return found


def say(line: str) -> None:
    """One line on stdout, flushed."""
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("store")
    ap.add_argument("--rev", default="HEAD")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--only", default="")
    args = ap.parse_args()
    bench = [str(ROOT / "bench" / "profile_steps.py"), args.store, "--steps", "load"]
    if args.only:
        bench += ["--only", args.only]
    with tempfile.TemporaryDirectory() as tmp:
        base = snapshot(args.rev, Path(tmp))
        launcher = Path(tmp) / "launch.py"
        launcher.write_text(LAUNCH.format(snapshot=str(base)))
        before, after = [], []
        for _ in range(args.rounds):
            before.append(rows([sys.executable, str(launcher), *bench]))
            after.append(rows([sys.executable, *bench]))
    say(f"{'structure':<20}{'before cpu s':>13}{'after cpu s':>13}  digests")
    total_b = total_a = 0.0
    for name in before[0]:
        b = min(r[name][0] for r in before)
        a = min(r[name][0] for r in after)
        same = len({r[name][1] for r in before + after}) == 1
        total_b, total_a = total_b + b, total_a + a
        say(f"{name:<20}{b:>13.2f}{a:>13.2f}  {'same' if same else 'DIFFERENT'}")
    say(f"{'total':<20}{total_b:>13.2f}{total_a:>13.2f}")


if __name__ == "__main__":
    main()
