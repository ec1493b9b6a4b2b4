"""The layout and the label placement's CPU before (a git revision) and after (this checkout), alternating.

Per round and side, a fresh process (dask.array and xarray imported first, as the build's workers preload
them) lays out the unfolded pieces of a built store (`layout`, as `layout_pieces` calls it) and plans the
sheets of that net (`sheet_plans`: the edge numbers and names placed, as the PDF and the SVG jobs each do), and
prints the CPU seconds (user + sys) of each and the sha256 of the net (every variable and attr of its
dataset, as stored) and of every placed label (bench/print_before_after.py's `label_digest`). The "before"
side loads the layout and label modules of `--base REV` (`git show`) in place of this checkout's; the sides
alternate round by round, so load drifts hit both alike.

Inputs: with `--entry` (a catalog entry) the layout's arguments as the build passed them
(bench/print_stage.py's `inputs`); without, every unfold record of the store in file order with
`--paper`, `--size-mm` and `--seed` (as `nestcraft unfold` passes them: model extent = size or 100 mm).

    .venv/bin/python bench/layout_fast.py /tmp/c27copy --entry catalog/colin27.yaml --rounds 3
    .venv/bin/python bench/layout_fast.py /tmp/mannequin-store.zarr --rounds 2
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from print_before_after import export_base, use_base  # noqa: E402  (imports no print module either)
from profile_steps import _cpu, say  # noqa: E402  (imports no print module: the base ones load first)

MODULES = ("obstacles", "labels", "free_space", "codes", "packing", "layout")  # dependencies first
REFERENCE_SIZE_MM = 100.0  # flows/unfold.py's model extent when no size is given


def net_digest(net) -> str:
    """sha256 of the net's dataset as `layout_pieces` stores it: every variable's bytes and the attrs."""
    import numpy as np

    from nestcraft.net import net_to_dataset

    ds = net_to_dataset(net)
    h = hashlib.sha256()
    for name in sorted(ds.variables):
        h.update(name.encode())
        h.update(np.ascontiguousarray(ds[name].values).tobytes())
    h.update(json.dumps(ds.attrs, sort_keys=True, default=str).encode())
    return h.hexdigest()[:16]


def layout_args(store, args: argparse.Namespace) -> dict:
    """`layout`'s keyword arguments: from the catalog entry's build, or the store's unfold records."""
    from print_stage import _records, inputs

    if args.entry:
        kw = inputs(store, args.entry, store.url)["layout"]
        return dict(refs=kw["unfold_refs"], paper=kw["paper"], size_mm=kw["size_mm"],
                    model_extent=kw["model_extent"], margin_mm=kw["margin_mm"], seed=kw["seed"])
    return dict(refs=[rec["ref"] for rec in _records(store.url, "unfold")], paper=args.paper,
                size_mm=args.size_mm, model_extent=args.size_mm or REFERENCE_SIZE_MM, margin_mm=10.0,
                seed=args.seed)


def child(args: argparse.Namespace) -> None:
    """One side's run: its figures as one JSON line."""
    import dask.array  # noqa: F401  (preloaded in the build's workers: not part of the step's CPU)
    import xarray  # noqa: F401

    if args.base_dir:
        use_base(Path(args.base_dir), MODULES)
    from print_before_after import label_digest

    from nestcraft.net import net_from_dataset
    from nestcraft.store import Store
    from nestcraft.tasks.print.layout import layout
    from nestcraft.tasks.print.sheet import sheet_plans

    store = Store(args.store)
    kw = layout_args(store, args)
    pieces = [p for ref in kw.pop("refs") for p in net_from_dataset(store.get(ref)).pieces]
    c = _cpu()
    net = layout(pieces, **kw)
    layout_s = _cpu() - c
    c = _cpu()
    plans = sheet_plans(net)
    plans_s = _cpu() - c
    print(json.dumps({"layout_s": layout_s, "plans_s": plans_s, "net": net_digest(net),  # noqa: T201
                      "labels": label_digest(plans), "sheets": len(net.pages),
                      "numbers": sum(len(p.numbers) for p in plans)}), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store", help="a built store (only read)")
    ap.add_argument("--entry", default="", help="the catalog entry it was built from (else its unfold records)")
    ap.add_argument("--paper", default="A4")
    ap.add_argument("--size-mm", type=float, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--base", default="HEAD", help="git revision of the 'before' side")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--base-dir", default="", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args)
        return
    rows: list[tuple[str, dict]] = []
    extra = [args.store, "--entry", args.entry, "--paper", args.paper, "--seed", str(args.seed)]
    if args.size_mm is not None:
        extra += ["--size-mm", str(args.size_mm)]
    with tempfile.TemporaryDirectory() as base_dir:
        export_base(args.base, Path(base_dir), MODULES)
        for k in range(args.rounds):
            for side in (("before", "after") if k % 2 == 0 else ("after", "before")):
                cmd = [sys.executable, __file__, "--child", *extra] + (["--base-dir", base_dir] if side == "before"
                                                                       else [])
                out = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=ROOT,
                                     env={**os.environ, "PYOPENGL_PLATFORM": "egl"})
                r = json.loads(next(line for line in out.stdout.splitlines() if line.startswith("{")))
                rows.append((side, r))
                say(f"round {k} {side:6s} layout {r['layout_s']:6.2f}  plans {r['plans_s']:6.2f} CPU s  "
                    f"net {r['net']}  labels {r['labels']}  ({r['sheets']} sheets, {r['numbers']} numbers)")
    for field in ("layout_s", "plans_s"):
        b = sorted(r[field] for s, r in rows if s == "before")
        a = sorted(r[field] for s, r in rows if s == "after")
        say(f"{field:9s} before {b[0]:6.2f} (median {b[len(b) // 2]:6.2f})  after {a[0]:6.2f} "
            f"(median {a[len(a) // 2]:6.2f}) CPU s, best of {len(b)}")
    same = {f: len({r[f] for _, r in rows}) == 1 for f in ("net", "labels")}
    say("identical: " + ", ".join(f"{f} {'yes' if v else 'NO'}" for f, v in same.items()))


if __name__ == "__main__":
    main()
