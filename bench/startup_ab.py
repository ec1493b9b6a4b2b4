"""Before/after of a small `nestcraft unfold`'s start-up: runs of another version and of this checkout, alternated.

Usage: `.venv/bin/python bench/startup_ab.py --base-commit <commit> [--repeat 5] [--mesh octa-008 ...]`
(or `--base DIR`, a folder already holding a version laid out as installed: `nestcraft/` with `tasks/` and
`flows/` inside it).

The base version is exported (`git archive`) into a temporary folder laid out as the installed package and run
with that folder first on PYTHONPATH, so both sides use the same interpreter and packages. Each repeat runs
both sides once, in alternating order (a busy machine slows both alike), each a fresh process, store and
Prefect home as in `bench/startup.py` (whose `one_run` this uses). Prints per mesh and side the medians of wall,
CPU (user + system), import and work seconds, and the change in CPU and import seconds.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from startup import DATA, ROOT, load, one_run, say  # noqa: E402


def export_tree(commit: str, folder: Path) -> Path:
    """`commit`'s sources laid out as the installed package under `folder` (nestcraft/, its tasks/ and flows/)."""
    src = folder / "src"
    src.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "nestcraft", "tasks", "flows"],
                             capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
    pkg = folder / "tree"
    shutil.copytree(src / "nestcraft", pkg / "nestcraft")
    shutil.copytree(src / "tasks", pkg / "nestcraft" / "tasks")
    shutil.copytree(src / "flows", pkg / "nestcraft" / "flows")
    return pkg


def run_side(mesh: Path, tree: Path | None) -> tuple[float, float, float, float]:
    """(wall, CPU, imports, work) seconds of one run, with `tree` first on PYTHONPATH (None: this checkout)."""
    old = os.environ.get("PYTHONPATH")
    try:
        if tree is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = str(tree)
        wall, imports, work, _, cpu, *_ = one_run(mesh, flow=False)
    finally:
        if old is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = old
    return wall, cpu, imports, work


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base-commit", help="the version to compare with (exported with git archive)")
    parser.add_argument("--base", type=Path, help="or: a folder holding it as installed (nestcraft/ with tasks/ "
                                                  "and flows/ inside)")
    parser.add_argument("--mesh", action="append", help="Takahashi name or mesh path (default octa-008, bunny-128)")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)
    if (args.base is None) == (args.base_commit is None):
        parser.error("give one of --base-commit and --base")
    meshes = [Path(m) if Path(m).exists() else DATA / f"{m}.off" for m in (args.mesh or ["octa-008", "bunny-128"])]
    with tempfile.TemporaryDirectory(prefix="nestcraft-ab-") as tmp:
        base = args.base or export_tree(args.base_commit, Path(tmp))
        say(f"load {load()}; median of {args.repeat} alternated runs per side, fresh store")
        say("| mesh | side | wall s | CPU s | imports s | work s |")
        say("|---|---|---:|---:|---:|---:|")
        for mesh in meshes:
            runs: dict[str, list[tuple[float, float, float, float]]] = {"before": [], "after": []}
            for k in range(args.repeat):
                order = [("before", base), ("after", None)]
                for side, tree in order if k % 2 == 0 else order[::-1]:
                    runs[side].append(run_side(mesh, tree))
            med = {side: [statistics.median(r[i] for r in rs) for i in range(4)] for side, rs in runs.items()}
            for side in ("before", "after"):
                wall, cpu, imports, work = med[side]
                say(f"| {mesh.stem} | {side} | {wall:.2f} | {cpu:.2f} | {imports:.2f} | {work:.2f} |")
            cpu, imports, work = (med["after"][i] - med["before"][i] for i in (1, 2, 3))
            say(f"    after - before: CPU {cpu:+.2f} s, imports {imports:+.2f} s, work {work:+.2f} s")
    say(f"load {load()} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
