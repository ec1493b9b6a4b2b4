"""Approximation step per group of a catalog entry, before/after: CPU s, fidelity, quality and a digest.

Runs `approximate` on each group of the entry (its shell structures joined, the entry's face budget and
minimum edge, the build's print scale) in a fresh process per (side, group), alternating the sides per group
so that both see the same machine load. The "after" side is this checkout; the "before" side is the
papermesh modules and `nestcraft/geometry/distance.py` of a git revision (`--base REV`, default HEAD), exported
read-only to a folder and loaded in their place. Besides the rounded digest of the papermesh, `exact` is a
digest of its raw bytes and its stats but the seconds: a change meant to keep the output must keep both.
Surfaces come from a built store (`--store`, read-only) or are loaded from the entry's sources and cached as
.npz in `--cache`.

    .venv/bin/python bench/approximate_small.py --entry catalog/colin27.yaml --store /tmp/c27/store.zarr
    .venv/bin/python bench/approximate_small.py --entry catalog/ct-head.yaml --only skin,skull --cache /tmp/ct
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MODULES = ("shrinkwrap", "quality", "refine", "approximate")  # in import order
BASE_PATHS = ("tasks/papermesh", "nestcraft/geometry/distance.py")  # what the "before" side takes from --base


def say(line: str) -> None:
    """One line on stdout, flushed (rows show as they come)."""
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def _digest(*arrays: np.ndarray) -> str:
    h = hashlib.blake2b(digest_size=8)
    for a in arrays:
        h.update(np.ascontiguousarray(np.round(np.asarray(a, float), 9)).tobytes())
    return h.hexdigest()


def _exact(vertices: np.ndarray, faces: np.ndarray, stats: dict) -> str:
    """Digest of the raw bytes of a papermesh and its stats (but the seconds): bit-identical or not."""
    h = hashlib.sha256()
    for a in (vertices, faces):
        h.update(str((a.dtype, a.shape)).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(repr(sorted((k, v) for k, v in stats.items() if k != "seconds")).encode())
    return h.hexdigest()[:16]


def _use_base(folder: Path) -> None:
    """Load the papermesh modules and the distance kernels of `folder` (an exported revision) under their
    package names (the kernels first: the papermesh modules import them)."""
    import nestcraft.geometry  # noqa: F401  (the packages themselves are unchanged)
    import nestcraft.tasks.papermesh  # noqa: F401

    paths = [("nestcraft.geometry.distance", folder / "nestcraft" / "geometry" / "distance.py")]
    paths += [(f"nestcraft.tasks.papermesh.{mod}", folder / "tasks" / "papermesh" / f"{mod}.py") for mod in MODULES]
    for name, path in paths:
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)


def _groups(entry_path: str, store: str | None, cache: Path) -> tuple[dict, float]:
    """Group -> (V, F, budget, min_edge_mm) and the print scale (entry size over the extent of all shells)."""
    from nestcraft.catalog import load_entry
    from nestcraft.geometry.topology import join_meshes

    entry = load_entry(entry_path)
    shells = [s for s in entry.structures if s.role == "shell"]
    meshes = {}
    if store:
        from nestcraft.store import Store

        st = Store(store)
        keep = set(st.manifests().get(entry.name, {}).get("refs", []))
        root = Path(store) / "surface"
        for h in sorted(os.listdir(root)):
            ref = f"surface/{h}"
            if h != "zarr.json" and (not keep or ref in keep):
                meshes[st.get(ref).attrs.get("name")] = st.get_mesh(ref)
    else:
        from nestcraft.sources import resolve_sources
        from nestcraft.tasks.input.load import meshed_from_volume, prepare_surface, read_structure

        cache.mkdir(parents=True, exist_ok=True)
        paths = None
        for s in shells:
            f = cache / f"{entry.name}-{s.name}.npz"
            if not f.exists():
                paths = paths or resolve_sources(entry, Path(entry_path).resolve().parent)
                source = s.source.model_dump()
                V, F, _ = read_structure(paths[s.name], source)
                surf = prepare_surface(V, F, source=str(paths[s.name]), meshed=meshed_from_volume(source))
                np.savez(f, V=surf.vertices, F=surf.faces)
            z = np.load(f)
            meshes[s.name] = (z["V"], z["F"])
    used = [meshes[s.name][0] for s in shells]
    extent = float(np.max(np.max([v.max(axis=0) for v in used], axis=0) - np.min([v.min(axis=0) for v in used],
                                                                                    axis=0)))
    out = {}
    for g in entry.group_names():
        V, F = join_meshes(meshes[s.name] for s in shells if s.group_name == g)
        out[g] = (V, F, entry.face_budget(g), entry.min_edge_mm(g))
    return out, entry.options.size_mm / extent


def _run_one(args: argparse.Namespace) -> None:
    """Child process: one group on one side; prints a JSON line."""
    if args.base_dir:
        _use_base(Path(args.base_dir))
    import dataclasses

    from nestcraft.tasks.papermesh.approximate import approximate, surface_distance
    from nestcraft.tolerances import TOL

    groups, mm_per_unit = _groups(args.entry, args.store, Path(args.cache))
    V, F, budget, min_edge_mm = groups[args.group]
    t = os.times()
    res = approximate(V, F, budget, mm_per_unit, seed=0, tol=dataclasses.replace(TOL, min_edge_mm=min_edge_mm))
    t2 = os.times()
    s = res.stats
    # the same independent measure for both sides (50 k samples each way, its own seed), after the timing
    mean, haus = surface_distance(V, F, res.vertices, res.faces, n_samples=50_000, seed=7)
    sys.stdout.write(json.dumps({
        "group": args.group, "input_faces": int(len(F)), "cpu": t2.user + t2.system - t.user - t.system,
        "mean": 100 * s.mean_error / s.bbox_diag, "haus": 100 * s.hausdorff / s.bbox_diag,
        "min_angle": s.min_angle_deg,
        "mean50k": 100 * mean / s.bbox_diag, "haus50k": 100 * haus / s.bbox_diag, "faces": s.faces,
        "candidate": s.candidate,
        "digest": _digest(res.vertices, res.faces), "exact": _exact(res.vertices, res.faces, dataclasses.asdict(s)),
        "notes": list(s.notes)}) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--entry", default="catalog/colin27.yaml")
    ap.add_argument("--store", default="", help="a built store to read the surfaces from (read-only)")
    ap.add_argument("--cache", default="/tmp/approximate-bench", help="loaded surfaces (.npz) without --store")
    ap.add_argument("--only", default="", help="comma-separated groups")
    ap.add_argument("--base", default="HEAD", help="git revision of the 'before' side; '' for after only")
    ap.add_argument("--notes", action="store_true", help="print each run's notes")
    ap.add_argument("--group", default="", help=argparse.SUPPRESS)  # child process
    ap.add_argument("--base-dir", default="", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.group:
        _run_one(args)
        return
    from nestcraft.catalog import load_entry

    groups = [g for g in load_entry(args.entry).group_names() if not args.only or g in args.only.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        sides = [("after", "")]
        if args.base:
            archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.base, *BASE_PATHS],
                                     check=True, capture_output=True).stdout
            subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
            sides.insert(0, ("before", tmp))
        common = ["--entry", args.entry, "--store", args.store, "--cache", args.cache]
        rows = []
        for g in groups:
            for side, folder in sides:
                out = subprocess.run([sys.executable, __file__, *common, "--group", g, "--base-dir", folder],
                                     check=True, capture_output=True, text=True, cwd=ROOT).stdout
                r = json.loads(out.strip().splitlines()[-1])
                rows.append((side, r))
                say(f"{side:6s} {g:18s} {r['input_faces']:7d}f in  cpu {r['cpu']:6.2f}  mean {r['mean']:6.3f} %  "
                    f"haus {r['haus']:6.3f} %  (50k: {r['mean50k']:6.3f} {r['haus50k']:6.3f})  "
                    f"min angle {r['min_angle']:5.2f}  {r['faces']:4d}f  {r['candidate']:11s} {r['digest']} "
                    f"exact {r['exact']}")
                if args.notes:
                    say("       " + "\n       ".join(r["notes"]))
    for side in dict(sides):
        say(f"{side:6s} total cpu {sum(r['cpu'] for s, r in rows if s == side):.2f} s")
    if len(sides) == 2:
        exact = {side: [r["exact"] for s, r in rows if s == side] for side, _ in sides}
        same = sum(a == b for a, b in zip(exact["before"], exact["after"], strict=True))
        say(f"bit-identical groups: {same} of {len(groups)}")


if __name__ == "__main__":
    main()
