"""Build catalog entries cold (a fresh store) and warm, and print the paper's Table 2 per model.

Usage: `nice .venv/bin/python bench/catalog.py [catalog/colin27.yaml ...] [--out DIR]` (default: every entry)

Per model: seconds per step (approximation, hierarchy, viewpoint, cutting, stability, unfolding, and the
rest: loading, fit, layout, PDF), the pipeline total, the warm rebuild, faces per level, pieces and PDF pages.
Stability runs inside the cut step (it decides the fallback); its share is reported separately.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("entries", nargs="*", type=Path)
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: a temporary one)")
    args = parser.parse_args(argv)
    entries = args.entries or sorted((ROOT / "catalog").glob("*.yaml"))
    from prefect.testing.utilities import prefect_test_harness

    from nestcraft.errors import NestcraftError
    from nestcraft.flows.build import build_model
    from nestcraft.reports import step_seconds

    cols = ("approximate", "hierarchy", "viewpoint", "cut", "stability", "unfold")
    say("| model | " + " | ".join(cols) + " | other | total s | warm s | faces per level | pieces | pages |")
    say("|---" * (len(cols) + 7) + "|")
    failed = 0
    with tempfile.TemporaryDirectory() as tmp, prefect_test_harness(server_startup_timeout=600):
        for entry in entries:
            store = str(Path(tmp) / f"{entry.stem}.zarr")
            out = str((args.out or Path(tmp)) / entry.stem)
            try:
                t0 = time.perf_counter()
                cold = build_model(str(entry), out, store)
                total = time.perf_counter() - t0
                t0 = time.perf_counter()
                build_model(str(entry), out, store)
                warm = time.perf_counter() - t0
            except NestcraftError as exc:
                failed += 1
                say(f"| {entry.stem} | failed: {exc} |")
                continue
            s = step_seconds(cold)
            other = sum(v for k, v in s.items() if k not in cols)
            faces = ", ".join(f"{g} {v['faces']}" for g, v in cold.groups.items())
            say(f"| {entry.stem} | " + " | ".join(f"{s.get(c, 0.0):.1f}" for c in cols)
                + f" | {other:.1f} | {total:.1f} | {warm:.1f} | {faces} | {len(cold.pieces)} | {cold.pages} |")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
