"""Projection and colour steps before/after, in one process: CPU seconds per item, alternating, and every ref.

The "before" side is the projection modules (`tasks/projection/*.py`) of a git revision (`--base REV`, default
HEAD) loaded under another package name; "after" is this checkout. Both run the plain step functions on a
copy of a built store, with the build's inputs rebuilt from it as `bench/print_stage.py` does:
`project_textures.fn` once per piece (as the flow's workers run it), then `colour_textures.fn` per group. The
sides alternate (which goes first swaps every round), so both see the same machine load; CPU is user + sys
of this process (zarr's threads included). Each artifact a side writes is removed before the other writes it
again, so both do the same store work; refs are content hashes, so equal refs mean byte-identical artifacts.

    .venv/bin/python bench/projection_before_after.py STORE --orig ORIG [--entry catalog/colin27.yaml]
        [--base REV] [--rounds 3] [--fresh]

`--fresh` runs each projection item alone in a new process instead (imports and a first xarray Dataset
done before the clock starts), as a build's worker meets it: its first large arrays in that process.

STORE is written to (run it on a copy, `cp -a`); ORIG is the store the build ran on (print_stage's --orig).
"""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from print_stage import _records, inputs  # noqa: E402  (the build's inputs, rebuilt from its store)
from profile_steps import _cpu, say  # noqa: E402

from nestcraft.net import net_from_dataset  # noqa: E402
from nestcraft.store import Store  # noqa: E402

MODULES = ("rays", "raster", "colour", "step")




def base_steps(rev: str, folder: Path):
    """The `step` module of revision `rev`'s projection package, imported as `projection_base.step`."""
    pkg = folder / "projection_base"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    for mod in MODULES:
        text = subprocess.run(["git", "show", f"{rev}:tasks/projection/{mod}.py"], cwd=ROOT, check=True,
                              capture_output=True, text=True).stdout
        (pkg / f"{mod}.py").write_text(text.replace("nestcraft.tasks.projection.", "projection_base."))
    sys.path.insert(0, str(folder))
    return importlib.import_module("projection_base.step")


def pair_args(doc: str, rounds: int) -> argparse.ArgumentParser:
    """The arguments of a before/after projection bench: a built store (a copy), the store it was built on,
    the entry, the 'before' revision and the rounds."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("store")
    ap.add_argument("--orig", required=True, help="the store the build ran on")
    ap.add_argument("--entry", default="catalog/colin27.yaml")
    ap.add_argument("--base", default="HEAD", help="git revision of the 'before' side")
    ap.add_argument("--rounds", type=int, default=rounds)
    return ap


def main() -> None:
    ap = pair_args(__doc__, rounds=3)
    ap.add_argument("--fresh", action="store_true", help="each projection item in a new process")
    ap.add_argument("--child", nargs=2, metavar=("SIDE", "PIECE"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    store = Store(args.store)
    kw = inputs(store, args.entry, args.orig)
    net_ref = _records(store.url, "layout")[0]["ref"]
    if args.child:
        return child(args, store, kw, net_ref)
    for step in ("project", "colour"):  # the build's artifacts away: every run writes its own
        for rec in _records(store.url, step):
            for ref in rec.get("created", []):
                if store.exists(ref):
                    store.delete(ref)
    pieces = list(dict.fromkeys(p.base for p in net_from_dataset(store.get(net_ref)).pieces))  # as the flow
    items = [(g, name) for g in kw["project"] for name in pieces if name.split("/")[0].split(".")[0] == g]
    if args.fresh:
        return fresh(args, items)
    from nestcraft.tasks.projection import step as after

    before = base_steps(args.base, Path(tempfile.mkdtemp(prefix="projection-base-")))
    sides = {"before": before, "after": after}
    cpu: dict[tuple[str, str], list[float]] = {}
    refs: dict[tuple[str, str], set[str]] = {}

    def run(side: str, label: str, call, keep: bool = False) -> dict:
        c0 = _cpu()
        out = call(sides[side])
        cpu.setdefault((label, side), []).append(_cpu() - c0)
        refs.setdefault((label, side), set()).update(out["refs"].values())
        if not keep:
            for ref in out["created"]:
                store.delete(ref)
        return out

    for rnd in range(args.rounds + 1):  # round 0 warms both sides up (imports, first Embree scene) unmeasured
        order = ("before", "after") if rnd % 2 else ("after", "before")
        proj: dict[str, dict[str, str]] = {}
        kept: list[str] = []
        for g, name in items:
            call = lambda m, g=g, name=name: m.project_textures.fn(  # noqa: E731
                net_ref=net_ref, **{**kw["project"][g], "store_url": store.url}, pieces=[name])
            run(order[0], f"project {name}", call)
            out = run(order[1], f"project {name}", call, keep=True)
            proj.setdefault(g, {}).update(out["refs"])
            kept += out["created"]
        for g in kw["colour"]:
            call = lambda m, g=g, raw=proj[g]: m.colour_textures.fn(  # noqa: E731
                projection_refs=raw, **{**kw["colour"][g], "store_url": store.url})
            for side in order:
                run(side, f"colour {g}", call)
        for ref in kept:
            store.delete(ref)
        if rnd == 0:
            cpu.clear()
    say(f"{'item':32s} {'before cpu_s':>14s} {'after cpu_s':>14s}  same refs  (per round, then the mean)")
    labels = dict.fromkeys(label for label, _ in cpu)
    total = {"before": 0.0, "after": 0.0}
    for label in labels:
        b, a = cpu[(label, "before")], cpu[(label, "after")]
        total["before"] += sum(b) / len(b)
        total["after"] += sum(a) / len(a)
        same = refs[(label, "before")] == refs[(label, "after")]
        say(f"{label:32s} {sum(b) / len(b):14.2f} {sum(a) / len(a):14.2f}  {'yes' if same else 'NO':9s}  "
            f"{' '.join(f'{x:.2f}' for x in b)} | {' '.join(f'{x:.2f}' for x in a)}")
    say(f"{'total':32s} {total['before']:14.2f} {total['after']:14.2f}")
    for label in labels:
        say(f"refs {label:28s} {' '.join(sorted(refs[(label, 'after')]))}")


def child(args, store: Store, kw: dict, net_ref: str) -> None:
    """One projection item in this new process: one JSON line (CPU s, refs); its artifacts removed again."""
    import numpy as np
    import xarray as xr
    from embreex import rtcore_scene  # noqa: F401  (imported, as in a worker that cast before)

    xr.Dataset({"a": (("x",), np.zeros(3))})  # xarray's first Dataset imports dask: not the step's
    side, piece = args.child
    if side == "after":
        from nestcraft.tasks.projection import step as module
    else:
        module = base_steps(args.base, Path(tempfile.mkdtemp(prefix="projection-base-")))
    group = piece.split("/")[0].split(".")[0]
    c0 = _cpu()
    out = module.project_textures.fn(net_ref=net_ref, **{**kw["project"][group], "store_url": store.url},
                                     pieces=[piece])
    seconds = _cpu() - c0
    for ref in out["created"]:
        store.delete(ref)
    say(json.dumps({"cpu": seconds, "refs": sorted(out["refs"].values())}))


def fresh(args, items: list[tuple[str, str]]) -> None:
    """Each projection item in new processes, the sides alternating; the mean CPU s and whether refs agree."""
    rows: dict[tuple[str, str], list[dict]] = {}
    for rnd in range(args.rounds):
        for _, piece in items:
            for side in (("before", "after") if rnd % 2 else ("after", "before")):
                cmd = [sys.executable, __file__, args.store, "--orig", args.orig, "--entry", args.entry,
                       "--base", args.base, "--child", side, piece]
                line = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT).stdout
                rows.setdefault((piece, side), []).append(json.loads(line.strip().splitlines()[-1]))
    say(f"{'item (fresh process)':32s} {'before cpu_s':>14s} {'after cpu_s':>14s}  same refs")
    total = {"before": 0.0, "after": 0.0}
    for _, piece in items:
        b, a = rows[(piece, "before")], rows[(piece, "after")]
        mean = {side: sum(r["cpu"] for r in rs) / len(rs) for side, rs in (("before", b), ("after", a))}
        total = {side: total[side] + mean[side] for side in total}
        seen = {tuple(r["refs"]) for r in b + a}  # one set of refs: every run of both sides wrote the same
        per_run = " | ".join(" ".join(f"{r['cpu']:.2f}" for r in rs) for rs in (b, a))
        say(f"project {piece:24s} {mean['before']:14.2f} {mean['after']:14.2f}  "
            f"{'yes' if len(seen) == 1 else 'NO':9s}  {per_run}")
    say(f"{'total':32s} {total['before']:14.2f} {total['after']:14.2f}")


if __name__ == "__main__":
    main()
