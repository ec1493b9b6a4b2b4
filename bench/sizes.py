"""Build shipped entries at their catalog size and at a chosen size on several papers; print one table row each.

Usage: `nice .venv/bin/python bench/sizes.py [catalog/colin27.yaml ...] [--size-mm 180] [--papers A4,Letter]
[--out DIR] [--store URL]` (default: every shipped entry; one store per entry, so each paper after the first
re-runs only the steps the size or the paper reaches; `--store` shares one, e.g. a warm store).

Per build: size, paper, pieces, patches, sheets, share of the printable area used, the smallest label cap
height on the sheets (mm; numbers and names as planned), how many numbers are under 2 mm, and the steps that
ran with their seconds (the ones the change reached). A build that fails prints its one-line reason.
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


def label_figures(out_dir: Path, name: str) -> tuple[float, int, int]:
    """(smallest cap height in mm, numbers under the 2 mm floor, numbers) of the net written to `out_dir`."""
    from nestcraft.net import Net
    from nestcraft.tasks.print.labels import MIN_CAP_MM, cap_mm
    from nestcraft.tasks.print.sheet import sheet_plan

    net = Net.load(out_dir / f"{name}.net.json")
    plans = [sheet_plan(net, k) for k in range(len(net.pages))]
    caps = [cap_mm(lab.size_pt) for p in plans for lab in list(p.numbers) + list(p.names)]
    numbers = [cap_mm(lab.size_pt) for p in plans for lab in p.numbers]
    return min(caps), sum(c < MIN_CAP_MM - 1e-9 for c in numbers), len(numbers)


def ran_steps(result) -> str:
    """Seconds per step that ran (not cached), summed over its items."""
    out: dict[str, float] = {}
    for r in result.records:
        if not r.cached:
            out[r.step] = out.get(r.step, 0.0) + r.seconds
    return ", ".join(f"{k} {v:.1f}" for k, v in out.items()) or "none (all cached)"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("entries", nargs="*", type=Path)
    parser.add_argument("--size-mm", type=float, default=180.0, help="the chosen size (default 180)")
    parser.add_argument("--papers", default="A4,Letter", help="papers for the chosen size (default A4,Letter)")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: a temporary one)")
    parser.add_argument("--skip-catalog-size", action="store_true",
                        help="build only the chosen size (the catalog size is built by the shipped-catalog tests)")
    parser.add_argument("--store", default=None,
                        help="one store for every entry, e.g. a warm one (default: a fresh one per entry)")
    args = parser.parse_args(argv)
    entries = args.entries or sorted((ROOT / "catalog").glob("*.yaml"))
    from prefect.testing.utilities import prefect_test_harness

    from nestcraft.catalog import load_entry
    from nestcraft.errors import NestcraftError
    from nestcraft.flows.build import build_model

    say("| model | size mm | paper | pieces | patches | sheets | area used | smallest label | numbers < 2 mm "
        "| wall s | steps that ran (s) |")
    say("|---" * 11 + "|")
    failed = 0
    with tempfile.TemporaryDirectory() as tmp, prefect_test_harness(server_startup_timeout=600):
        root = args.out or Path(tmp)
        for path in entries:
            entry = load_entry(path)
            store = args.store or str(Path(tmp) / f"{path.stem}.zarr")
            runs = [] if args.skip_catalog_size else [(None, entry.options.size_mm, entry.options.paper)]
            runs += [({"size_mm": args.size_mm, "paper": p}, args.size_mm, p) for p in args.papers.split(",")]
            for overrides, size, paper in runs:
                out = root / f"{path.stem}-{size:g}-{paper}"
                t0 = time.perf_counter()
                try:
                    result = build_model(str(path), str(out), store, overrides=overrides)
                except NestcraftError as exc:
                    failed += 1
                    say(f"| {path.stem} | {size:g} | {paper} | failed: {str(exc).splitlines()[0]} |")
                    continue
                wall = time.perf_counter() - t0
                smallest, under, numbers = label_figures(out, entry.name)
                say(f"| {path.stem} | {size:g} | {paper} | {len(result.pieces)} | {result.patches} | "
                    f"{result.sheets} | {result.area_used:.0%} | {smallest:.2f} mm | {under} of {numbers} | "
                    f"{wall:.1f} | {ran_steps(result)} |")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
