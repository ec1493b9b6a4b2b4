"""Projection and colour steps before/after, in one process: CPU seconds per item, alternating, and every ref.

The "before" side is the projection modules (`tasks/projection/*.py`) of a git revision (`--base REV`, default
HEAD) loaded under another package name; "after" is this checkout. Both run the plain step functions on a
copy of a built store, with the build's inputs rebuilt from it as `bench/print_stage.py` does:
`project_textures.fn` once per piece (as the flow's workers run it), then `colour_textures.fn` per group. The
sides alternate (which goes first swaps every round), so both see the same machine load; CPU is user + sys
of this process (zarr's threads included). Each artifact a side writes is removed before the other writes it
again, so both do the same store work; refs are content hashes, so equal refs mean byte-identical artifacts.

    .venv/bin/python bench/projection_before_after.py STORE --orig ORIG [--entry catalog/colin27.yaml]
        [--base REV] [--rounds 3]

STORE is written to (run it on a copy, `cp -a`); ORIG is the store the build ran on (print_stage's --orig).
"""

from __future__ import annotations

import argparse
import importlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from print_stage import _records, inputs  # noqa: E402  (the build's inputs, rebuilt from its store)

from nestcraft.net import net_from_dataset  # noqa: E402
from nestcraft.store import Store  # noqa: E402

MODULES = ("rays", "raster", "colour", "step")


def say(line: str) -> None:
    """One line on stdout, flushed."""
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store")
    ap.add_argument("--orig", required=True, help="the store the build ran on")
    ap.add_argument("--entry", default="catalog/colin27.yaml")
    ap.add_argument("--base", default="HEAD", help="git revision of the 'before' side")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    from nestcraft.tasks.projection import step as after

    before = base_steps(args.base, Path(tempfile.mkdtemp(prefix="projection-base-")))
    sides = {"before": before, "after": after}
    store = Store(args.store)
    kw = inputs(store, args.entry, args.orig)
    for step in ("project", "colour"):  # the build's artifacts away: every run writes its own
        for rec in _records(store.url, step):
            for ref in rec.get("created", []):
                if store.exists(ref):
                    store.delete(ref)
    net_ref = _records(store.url, "layout")[0]["ref"]
    pieces = list(dict.fromkeys(p.base for p in net_from_dataset(store.get(net_ref)).pieces))  # as the flow
    items = [(g, name) for g in kw["project"] for name in pieces if name.split("/")[0].split(".")[0] == g]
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


if __name__ == "__main__":
    main()
