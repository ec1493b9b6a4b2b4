"""Profile the heavy steps of a built entry in-process, on their plain functions (CPU seconds and wall).

Reads the artifacts a build left in a store (surfaces, fitted papermeshes, views) and runs, per item,
`read_structure` + `prepare_surface` (load, from the catalog entry's sources), `build_tree` on the groups'
solids (hierarchy), `approximate` (both candidates), `rank_views`, `open_level` (cut + stability attempts),
`unfold` per piece,
then prints CPU seconds (user + sys of this process: the machine is shared, so wall time alone misleads),
wall seconds and a digest of each result, so a faster version can be checked to give the same output.

    .venv/bin/python bench/profile_steps.py STORE [--steps load,hierarchy,approximate,viewpoint,cut,unfold]
        [--entry catalog/colin27.yaml] [--profile DIR]
"""

from __future__ import annotations

import argparse
import cProfile
import hashlib
import os
import pstats
import sys
import time
from pathlib import Path

import numpy as np

from nestcraft.store import Store

GROUPS = {"head": ["head"], "brain": ["brain"], "thalamus": ["thalamus"],
          "striatum-left": ["caudate-left", "putamen-left"], "striatum-right": ["caudate-right", "putamen-right"],
          "hippocampus-left": ["hippocampus-left"], "hippocampus-right": ["hippocampus-right"]}
SIZE_MM = 85.0
ENTRY = ["colin27"]  # the entry whose artifacts are read (its name, from --entry)


def say(*parts: object) -> None:
    """One line on stdout, flushed (a long run shows its rows as they come)."""
    sys.stdout.write(" ".join(str(p) for p in parts) + "\n")
    sys.stdout.flush()


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def _digest(*arrays: np.ndarray) -> str:
    h = hashlib.blake2b(digest_size=8)
    for a in arrays:
        h.update(np.ascontiguousarray(np.round(np.asarray(a, float), 9)).tobytes())
    return h.hexdigest()


def _by_name(store: Store, step: str) -> dict[str, str]:
    """Name -> ref of the step's artifacts; only those of `ENTRY`'s latest build when the store has its
    manifest (a catalog build's store holds several models with the same structure names)."""
    root = Path(store.url) / step
    keep = set(store.manifests().get(ENTRY[0], {}).get("refs", []))
    refs = [f"{step}/{h}" for h in sorted(os.listdir(root)) if h != "zarr.json"]
    return {store.get(r).attrs.get("name"): r for r in refs if not keep or r in keep}


def print_scale(meshes) -> float:
    """Millimetres per model unit of a build at SIZE_MM: its surfaces' largest bounding-box extent."""
    meshes = list(meshes)
    lo = np.min([v.min(axis=0) for v, _ in meshes], axis=0)
    hi = np.max([v.max(axis=0) for v, _ in meshes], axis=0)
    return SIZE_MM / float(np.max(hi - lo))


def _timed(label: str, fn, profile_dir: Path | None):
    prof = cProfile.Profile(time.process_time) if profile_dir else None  # CPU, not wall
    c0, w0 = _cpu(), time.perf_counter()
    if prof:
        prof.enable()
    out = fn()
    if prof:
        prof.disable()
        prof.dump_stats(profile_dir / f"{label.replace('/', '-')}.prof")
    return out, _cpu() - c0, time.perf_counter() - w0


def _load_rows(entry_path: str, only: set[str], profile_dir: Path | None) -> list[tuple]:
    """The load step per structure of the entry: its source read and meshed, then welded and checked."""
    from nestcraft.catalog import load_entry
    from nestcraft.sources import resolve_sources
    from nestcraft.tasks.input.load import meshed_from_volume, prepare_surface, read_structure

    entry = load_entry(entry_path)
    paths = resolve_sources(entry, Path(entry_path).resolve().parent)
    rows = []
    for s in entry.structures:
        if only and s.name not in only:
            continue
        path, source = paths[s.name], s.source.model_dump()

        def load(path=path, source=source):
            V, F, notes = read_structure(path, source)
            return prepare_surface(V, F, source=str(path), meshed=meshed_from_volume(source)), notes

        (surface, notes), cpu, wall = _timed(f"load-{s.name}", load, profile_dir)
        report = hashlib.blake2b(repr((surface.report, surface.repairs, notes)).encode(), digest_size=4).hexdigest()
        rows.append(("load", s.name, cpu, wall, _digest(surface.vertices, surface.faces),
                     f"{len(surface.faces)}f report {report}"))
        say(*rows[-1])
    return rows


def _hierarchy_rows(entry_path: str, store: Store, profile_dir: Path | None) -> list[tuple]:
    """The hierarchy step on the entry's stored surfaces: each group's solid, then `build_tree`."""
    import manifold3d as m3d

    from nestcraft.catalog import load_entry
    from nestcraft.geometry.solids import to_manifold
    from nestcraft.tasks.nesting.hierarchy import build_tree

    entry = load_entry(entry_path)
    surfaces = _by_name(store, "surface")

    def hierarchy():
        solids = {}
        for g in entry.group_names():
            parts = [to_manifold(*store.get_mesh(surfaces[s.name]), s.name) for s in entry.structures
                     if s.role == "shell" and s.group_name == g]
            solids[g] = m3d.Manifold.batch_boolean(parts, m3d.OpType.Add) if len(parts) > 1 else parts[0]
        touching: dict[str, float] = {}
        return build_tree(solids, touching), touching

    (parent, touching), cpu, wall = _timed("hierarchy", hierarchy, profile_dir)
    text = repr((parent, {k: round(v, 9) for k, v in touching.items()}))
    return [("hierarchy", "all groups", cpu, wall, hashlib.blake2b(text.encode(), digest_size=8).hexdigest(),
             f"touching {len(touching)}")]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("store")
    ap.add_argument("--steps", default="approximate,viewpoint,cut,unfold")
    ap.add_argument("--entry", default="catalog/colin27.yaml", help="catalog entry (load and hierarchy steps)")
    ap.add_argument("--only", default="", help="comma-separated item names")
    ap.add_argument("--profile", default="", help="folder for cProfile dumps")
    args = ap.parse_args()
    store = Store(args.store)
    ENTRY[0] = Path(args.entry).stem
    profile_dir = Path(args.profile) if args.profile else None
    if profile_dir:
        profile_dir.mkdir(parents=True, exist_ok=True)
    only = set(filter(None, args.only.split(",")))
    steps = args.steps.split(",")
    rows = []
    if "load" in steps:
        rows += _load_rows(args.entry, only, profile_dir)
    if "hierarchy" in steps:
        rows += _hierarchy_rows(args.entry, store, profile_dir)
    surfaces = _by_name(store, "surface")
    meshes = {n: store.get_mesh(r) for n, r in surfaces.items()}
    mm_per_unit = print_scale(meshes.values())
    if "approximate" in steps:
        import dataclasses

        from nestcraft.catalog import load_entry
        from nestcraft.geometry.topology import join_meshes
        from nestcraft.tasks.papermesh.approximate import approximate
        from nestcraft.tolerances import TOL

        entry = load_entry(args.entry)  # the build's budgets, minimum edges and seed, per group
        for g in entry.group_names():
            if only and g not in only:
                continue
            V, F = join_meshes(meshes[s.name] for s in entry.structures if s.role == "shell" and s.group_name == g)
            tol = dataclasses.replace(TOL, min_edge_mm=entry.min_edge_mm(g))
            res, cpu, wall = _timed(f"approximate-{g}", lambda V=V, F=F, g=g, tol=tol: approximate(
                V, F, entry.face_budget(g), mm_per_unit, seed=entry.options.seed, tol=tol), profile_dir)
            s = res.stats
            rows.append(("approximate", g, cpu, wall, _digest(res.vertices, res.faces),
                         f"{s.candidate} {s.faces}f mean {s.mean_error / s.bbox_diag:.3%} "
                         f"haus {s.hausdorff / s.bbox_diag:.3%}"))
            say(*rows[-1])
    fitted = _by_name(store, "fitted")
    if "viewpoint" in steps:
        from nestcraft.geometry.topology import join_meshes
        from nestcraft.tasks.viewpoint.entropy import rank_views

        for level, kids in (("head", ["brain"]), ("brain", [g for g in GROUPS if g not in ("head", "brain")])):
            V, F = join_meshes(store.get_mesh(fitted[k]) for k in kids)
            r, cpu, wall = _timed(f"viewpoint-{level}", lambda V=V, F=F: rank_views(V, F, 256, 256), profile_dir)
            rows.append(("viewpoint", level, cpu, wall, _digest(r.directions), f"best {np.round(r.directions[0], 3)}"))
            say(*rows[-1])
    if "cut" in steps:
        from nestcraft.geometry.measure import face_areas
        from nestcraft.tasks.cut.level_cut import open_level, subtree_density

        views = {store.get(f"viewpoint/{h}").attrs["level"]: f"viewpoint/{h}"
                 for h in sorted(os.listdir(Path(args.store) / "viewpoint")) if h != "zarr.json"}
        children = {"head": ["brain"], "brain": [g for g in GROUPS if g not in ("head", "brain")]}
        children.update({g: [] for g in GROUPS if g not in children})
        areas = {g: float(face_areas(*store.get_mesh(fitted[g])).sum()) for g in GROUPS}
        support = None
        for level in ("head", "brain"):
            if only and level not in only:
                continue
            kids = {g: store.get_mesh(fitted[g]) for g in children[level]}
            dens = {g: subtree_density(g, children, areas, 160.0) for g in kids}
            dirs = store.get(views[level])["direction"].values
            def cut(level=level, kids=kids, dens=dens, dirs=dirs, support=support):
                return open_level(store.get_mesh(fitted[level]), kids, dens, dirs, mm_per_unit, 150, name=level,
                                  max_attempts=12, support=support)

            res, cpu, wall = _timed(f"cut-{level}", cut, profile_dir)
            pieces = res.cut.pieces
            rows.append(("cut", level, cpu, wall, _digest(*[a for p in pieces for a in (p.vertices, p.faces)]),
                         f"attempts {sum(a.cut_s > 0 for a in res.attempts)} "
                         f"cut_s {sum(a.cut_s for a in res.attempts):.1f} "
                         f"check_s {sum(a.check_s for a in res.attempts):.1f}"))
            say(*rows[-1])
            if level == "head":
                support = {f"head/{p.name}": (p.vertices, p.faces) for p in pieces if not p.name.startswith("top")}
    if "unfold" in steps:
        from nestcraft.tasks.unfold.unfolder import unfold

        for name, ref in {**_by_name(store, "piece"), **{g: fitted[g] for g in GROUPS if g not in ("head", "brain")}
                          }.items():
            V, F = store.get_mesh(ref)
            res, cpu, wall = _timed(f"unfold-{name}", lambda V=V, F=F: unfold(V, F, seed=0), profile_dir)
            rows.append(("unfold", name, cpu, wall, "", ""))
            say(*rows[-1])
    say("\nstep         item                 cpu_s   wall_s  digest            result")
    for step, item, cpu, wall, dig, note in rows:
        say(f"{step:12s} {item:20s} {cpu:7.2f} {wall:7.2f}  {dig:16s}  {note}")
    totals: dict[str, list[float]] = {}
    for step, _, cpu, wall, _, _ in rows:
        totals.setdefault(step, [0.0, 0.0])
        totals[step][0] += cpu
        totals[step][1] += wall
    for step, (cpu, wall) in totals.items():
        say(f"{step:12s} {'total':20s} {cpu:7.2f} {wall:7.2f}")
    if profile_dir:
        for f in sorted(profile_dir.glob("*.prof")):
            say(f"\n== {f.stem}")
            pstats.Stats(str(f)).sort_stats("cumulative").print_stats(25)


if __name__ == "__main__":
    main()
