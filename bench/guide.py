"""Benchmark and determinism check of the assembly guide in a catalog build.

Usage: `nice .venv/bin/python bench/guide.py ENTRY.yaml [--workers 2]` or `bench/guide.py --net NET.json ...`

Three builds of one entry: (1) cold into a fresh store with the guide on (the default), (2) into the same
store with `options.guide: false` (only the PDF step may run again), (3) cold into a second fresh store with
`--workers` worker processes. Prints the PDF step's seconds with and without the guide, the guide's pages,
and whether (1) and (3) wrote byte-identical PDFs. The entry is copied with its options edited, so its
sources must not be relative files (procedural, `pypi:` volumes).

With `--net`: `write_pdf` of each saved net (a build's `<entry>.net.json`; the nesting read from the pieces'
boxes) without the guide and with it, four times each in turn (best wall and CPU seconds; the first with the
guide also starts the renderer).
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


def time_nets(paths: list[Path]) -> int:
    from nestcraft.net import Net
    from nestcraft.tasks.print.guide import draw_guide
    from nestcraft.tasks.print.pdf import _document, write_pdf

    for path in paths:
        net = Net.load(path)
        times: dict[bool, list[tuple[float, float]]] = {False: [], True: []}
        with tempfile.TemporaryDirectory() as tmp:
            for k in range(8):  # off and on in turn; the first "on" starts the renderer
                guide = bool(k % 2)
                t, c = time.perf_counter(), time.process_time()
                info = write_pdf(net, Path(tmp) / f"{k}.pdf", path.name, guide=guide)
                times[guide].append((time.perf_counter() - t, time.process_time() - c))
            same = len({(Path(tmp) / f"{k}.pdf").read_bytes() for k in range(1, 8, 2)}) == 1
        first, rest = times[True][0], times[True][1:]
        alone = []
        for _ in range(3):  # the guide's pages alone, into an empty document (renderer already started)
            t = time.perf_counter()
            draw_guide(_document(path.name), net, None, *net.pages[0])
            alone.append(time.perf_counter() - t)
        say(f"{path.name}: draw_guide alone {', '.join(f'{a:.2f}' for a in alone)} s")
        say(f"{path.name}: {len(net.pieces)} pieces, {info.guide_pages} guide pages; write_pdf wall/CPU s, "
            f"best of 4 without the guide {min(w for w, _ in times[False]):.2f}/{min(c for _, c in times[False]):.2f}"
            f", with it {min(w for w, _ in rest):.2f}/{min(c for _, c in rest):.2f} (first, with the renderer's "
            f"start-up: {first[0]:.2f}/{first[1]:.2f}); the four with the guide identical: {same}")
    return 0


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("entry", type=Path, nargs="?")
    ap.add_argument("--net", type=Path, nargs="*", default=[], help="time write_pdf on these nets instead")
    ap.add_argument("--workers", type=int, default=2, help="worker processes of the third build")
    args = ap.parse_args(argv)
    if args.net:
        return time_nets(args.net)
    from prefect.testing.utilities import prefect_test_harness

    from nestcraft.flows.build import build_model

    doc = yaml.safe_load(args.entry.read_text())
    with tempfile.TemporaryDirectory() as tmp, prefect_test_harness(server_startup_timeout=600):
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
