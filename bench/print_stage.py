"""Profile the last steps of a build (layout, project, colour, pdf) on their plain functions, in-process.

Rebuilds each step's inputs from a built store (the hierarchy, cut and unfold records, the catalog entry and
the artifacts' attrs), checks them against the build (the cache key of the original store must name a
record in `_results`, when the step's code is unchanged), runs `step.fn` and prints CPU seconds (user + sys),
wall seconds and the sha256 of what each step stored (net, projections, textures, PDF bytes), so a faster
version can be shown to store the same bytes. Steps chain: project reads the layout's net, colour the
projections and pdf the textures made here, so a changed net shows up downstream too.

    .venv/bin/python bench/print_stage.py STORE [--orig /tmp/c27/store.zarr] [--steps layout,project,colour,pdf]
        [--entry catalog/colin27.yaml] [--profile DIR] [--repeat N] [--per-piece]

STORE is written to: the build's artifacts of the steps run are removed first and each repeat's are removed
before the next, so every run writes its artifacts as a build does. Run it on a copy (`cp -a`).
"""

from __future__ import annotations

import argparse
import cProfile
import hashlib
import json
import os
import pstats
import sys
import time
from pathlib import Path

import numpy as np

from nestcraft.catalog import load_entry
from nestcraft.net import net_from_dataset
from nestcraft.settings import results_dir
from nestcraft.store import Store
from nestcraft.tasks.print.layout import layout_pieces
from nestcraft.tasks.print.pdf import print_pdf
from nestcraft.tasks.projection.step import colour_textures, project_textures


def say(line: str) -> None:
    """One line on stdout, flushed."""
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def _records(store_path: str, step: str) -> list[dict]:
    root = Path(results_dir(store_path))
    return [json.loads(json.loads((root / f).read_text())["result"])
            for f in sorted(os.listdir(root)) if f.startswith(step + "-")]


def _sha(store: Store, ref: str) -> str:
    """sha256 over every variable's bytes of an artifact (sorted by name) and its attrs' JSON."""
    ds = store.get(ref)
    h = hashlib.sha256()
    for name in sorted(ds.variables):
        h.update(name.encode())
        h.update(np.ascontiguousarray(ds[name].values).tobytes())
    h.update(json.dumps(ds.attrs, sort_keys=True, default=str).encode())
    return h.hexdigest()[:16]


def inputs(store: Store, entry_path: str, orig_url: str) -> dict[str, dict]:
    """Per step, the keyword arguments the build passed (store_url = `orig_url`, as in the records' keys)."""
    entry = load_entry(entry_path)
    o = entry.options
    tree = _records(store.url, "hierarchy")[0]
    mm_per_unit = o.size_mm / tree["extent"]
    cuts = {}
    for rec in _records(store.url, "cut"):
        level = store.get(next(iter(rec["refs"].values()))).attrs.get("level") or rec.get("level")
        cuts[level] = rec
    unfold_of = {}
    for rec in _records(store.url, "unfold"):
        pieces = store.get(rec["ref"]).attrs["pieces"]
        first = (json.loads(pieces) if isinstance(pieces, str) and pieces.startswith("[{\"") else
                 eval(pieces) if isinstance(pieces, str) else pieces)[0]  # noqa: S307 (our own attrs)
        unfold_of[first["name"].split(".")[0]] = rec["ref"]
    order = []
    for g in tree["order"]:
        order += [f"{g}/{p}" for p in cuts[g]["refs"]] if g in cuts else [g]
    layout = dict(unfold_refs=[unfold_of[p] for p in order], paper=o.paper, size_mm=o.size_mm,
                  model_extent=o.size_mm, seed=o.seed, store_url=orig_url, margin_mm=o.margin_mm)
    by_name = {}
    for step in ("papermesh", "fitted", "surface"):
        root = Path(store.url) / step
        keep = set(store.manifests().get(entry.name, {}).get("refs", []))
        by_name[step] = {store.get(f"{step}/{h}").attrs["name"]: f"{step}/{h}" for h in sorted(os.listdir(root))
                         if h != "zarr.json" and (not keep or f"{step}/{h}" in keep)}
    textured = {g: entry.textures(g) for g in entry.group_names() if entry.textures(g)}
    colours = {g: next(s.colour for s in entry.structures if s.group_name == g and s.role == "shell")
               for g in entry.group_names()}
    project = {g: dict(mm_per_unit=mm_per_unit, store_url=orig_url, dpi=o.dpi, bleed_mm=o.bleed_mm,
                       frames={g: [by_name["papermesh"][g], by_name["fitted"][g]]},
                       textures={g: [{"name": s.name, "ref": by_name["surface"][s.name], "mode": s.projection_mode,
                                      "near_mm": s.near_mm, "far_mm": s.far_mm} for s in ss]})
               for g, ss in textured.items()}
    colour = {g: dict(inks={s.name: s.ink for s in ss}, store_url=orig_url) for g, ss in textured.items()}
    pdf = dict(title=entry.title, store_url=orig_url, colours={p: colours[p.split("/")[0]] for p in order},
               ink_legend={g: [[s.name, s.ink] for s in ss] for g, ss in textured.items()} or None,
               parents=tree["parents"], guide=o.guide)
    return {"layout": layout, "project": project, "colour": colour, "pdf": pdf}


CREATED: list[str] = []  # the artifacts this run wrote (removed between repeats, so each repeat writes its own)


def _run(step, kwargs: dict, run_url: str, label: str, profile_dir: Path | None, rows: list) -> dict:
    """Run `step.fn` on the copy; check the original key names a record; one row of figures."""
    key = step.key(step.bind(kwargs))
    known = (Path(results_dir(kwargs["store_url"])) / key).exists()
    prof = cProfile.Profile(time.process_time) if profile_dir else None
    c0, w0 = _cpu(), time.perf_counter()
    if prof:
        prof.enable()
    out = step.fn(**{**kwargs, "store_url": run_url})
    CREATED.extend(out.get("created", []))
    if prof:
        prof.disable()
        prof.dump_stats(profile_dir / f"{label.replace('/', '-')}.prof")
    rows.append((label, _cpu() - c0, time.perf_counter() - w0, "same" if known else "changed"))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store")
    ap.add_argument("--orig", default="/tmp/c27/store.zarr", help="the store the build ran on (its cache keys)")
    ap.add_argument("--entry", default="catalog/colin27.yaml")
    ap.add_argument("--steps", default="layout,project,colour,pdf")
    ap.add_argument("--profile", default="", help="folder for cProfile dumps")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--per-piece", action="store_true", help="project one piece per call (the flow's split)")
    args = ap.parse_args()
    store = Store(args.store)
    steps = args.steps.split(",")
    profile_dir = Path(args.profile) if args.profile else None
    if profile_dir:
        profile_dir.mkdir(parents=True, exist_ok=True)
    kw = inputs(store, args.entry, args.orig)
    for step in steps:  # the build's own artifacts of the steps run: away, so that each run writes its own
        for rec in _records(store.url, step):
            for ref in rec.get("created", []):
                if store.exists(ref):
                    store.delete(ref)
    digests: dict[str, str] = {}
    rows: list[tuple] = []
    for rep in range(args.repeat):
        if rep:  # the artifacts of the last repeat are written again, as a build writes them
            for ref in CREATED:
                store.delete(ref)
            CREATED.clear()
        net_ref = _records(store.url, "layout")[0]["ref"]
        if "layout" in steps:
            net_ref = _run(layout_pieces, kw["layout"], store.url, "layout", profile_dir, rows)["ref"]
        digests["net"] = _sha(store, net_ref)
        proj = {}
        for g, k in kw["project"].items():
            if "project" in steps and args.per_piece:  # one call per piece, as parallel workers would run them
                names = [p.name for p in net_from_dataset(store.get(net_ref)).pieces if p.name.split("/")[0] == g]
                proj[g] = {}
                for name in names:
                    proj[g].update(_run(project_textures, {"net_ref": net_ref, **k, "pieces": [name]}, store.url,
                                        f"project/{name}", profile_dir, rows)["refs"])
            elif "project" in steps:
                proj[g] = _run(project_textures, {"net_ref": net_ref, **k}, store.url, f"project/{g}",
                               profile_dir, rows)["refs"]
            else:
                proj[g] = next(r["refs"] for r in _records(store.url, "project")
                               if set(r["refs"]) and next(iter(r["refs"])).split("/")[0] == g)
            digests.update({f"projection {p}": _sha(store, r) for p, r in sorted(proj[g].items())})
        tex = {}
        for g, k in kw["colour"].items():
            if "colour" in steps:
                tex.update(_run(colour_textures, {"projection_refs": proj[g], **k}, store.url, f"colour/{g}",
                                profile_dir, rows)["refs"])
            else:
                tex.update(next(r["refs"] for r in _records(store.url, "colour")
                                if next(iter(r["refs"])).split("/")[0] == g))
        digests.update({f"texture {p}": _sha(store, r) for p, r in sorted(tex.items())})
        if "pdf" in steps:
            ref = _run(print_pdf, {"net_ref": net_ref, "texture_refs": tex, **kw["pdf"]}, store.url, "pdf",
                       profile_dir, rows)["ref"]
            data = store.get(ref)["pdf"].values.tobytes()
            digests["pdf bytes"] = hashlib.sha256(data).hexdigest()[:16] + f" ({len(data)} B)"
    say(f"{'step':28s} {'cpu_s':>7s} {'wall_s':>7s}  inputs vs build")
    for label, cpu, wall, known in rows:
        say(f"{label:28s} {cpu:7.2f} {wall:7.2f}  {known}")
    for name, d in digests.items():
        say(f"sha256 {name:32s} {d}")
    if profile_dir:
        for f in sorted(profile_dir.glob("*.prof")):
            say(f"\n== {f.stem}")
            pstats.Stats(str(f)).sort_stats("cumulative").print_stats(30)


if __name__ == "__main__":
    main()
