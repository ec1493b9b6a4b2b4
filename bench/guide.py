"""Benchmark and determinism check of the assembly guide in a catalog build.

Usage: `nice .venv/bin/python bench/guide.py ENTRY.yaml [--workers 2]`

Three builds of one entry: (1) cold into a fresh store with the guide on (the default), (2) into the same
store with `options.guide: false` (only the PDF step may run again), (3) cold into a second fresh store with
`--workers` worker processes. Prints the PDF step's seconds with and without the guide, the guide's pages,
and whether (1) and (3) wrote byte-identical PDFs. The entry is copied with its options edited, so its
sources must not be relative files (procedural, `pypi:` volumes).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import yaml


def say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def _pdf(result) -> dict:
    return next(r for r in result.records if r.step == "pdf")


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("entry", type=Path)
    ap.add_argument("--workers", type=int, default=2, help="worker processes of the third build")
    args = ap.parse_args(argv)
    from prefect.testing.utilities import prefect_test_harness

    from nestcraft.flows.build import build_model

    doc = yaml.safe_load(args.entry.read_text())
    with tempfile.TemporaryDirectory() as tmp, prefect_test_harness(server_startup_timeout=120):
        root = Path(tmp)
        off = root / "off" / args.entry.name
        off.parent.mkdir()
        off.write_text(yaml.safe_dump({**doc, "options": {**doc.get("options", {}), "guide": False}},
                                      sort_keys=False))
        t = time.perf_counter()
        on = build_model(str(args.entry), str(root / "on"), str(root / "a.zarr"), workers=1)
        say(f"cold build, guide on: {time.perf_counter() - t:.1f} s; pdf step {_pdf(on).seconds:.2f} s, "
            f"{on.pages} pages, guide pages {_pdf(on).result['guide_pages']}")
        no = build_model(str(off), str(root / "no"), str(root / "a.zarr"), workers=1)
        ran = sorted((r.step, r.label) for r in no.records if not r.cached)
        say(f"guide off, same store: ran {ran}; pdf step {_pdf(no).seconds:.2f} s, {no.pages} pages, "
            f"guide pages {_pdf(no).result['guide_pages']}")
        again = build_model(str(args.entry), str(root / "again"), str(root / "b.zarr"), workers=args.workers)
        name = f"{doc['name']}.pdf"
        same = (root / "on" / name).read_bytes() == (root / "again" / name).read_bytes()
        say(f"cold build into a fresh store, {args.workers} workers: pdf step {_pdf(again).seconds:.2f} s; "
            f"PDF byte-identical to the first: {same}")
    return 0 if same and ran == [("pdf", doc["name"])] else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
