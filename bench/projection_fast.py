"""Projection's numerics before/after, without the store: CPU seconds per stage of each Colin27 textured piece
(best of several rounds, sides alternating) and whether every output is the same bit for bit.

Stages per piece: `rasterize`, the texture `Caster`s (Embree scenes of the group's structures, committed by a
first cast), `project_piece` (rays and casts), `colour_piece` (inks over the piece's own depth ranges). The
"before" side is `tasks/projection/*.py` of a git revision (`--base REV`, default HEAD, loaded as
`bench/projection_before_after.py` does), "after" this checkout; both take the same inputs, read once from a
built store (read only). CPU is user + sys of this process (Embree's build threads included).

    .venv/bin/python bench/projection_fast.py STORE --orig ORIG [--entry catalog/colin27.yaml] [--base REV]
        [--rounds 5] [--pieces brain/top ...]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from print_stage import _records, inputs  # noqa: E402
from profile_steps import say  # noqa: E402
from projection_before_after import base_steps, pair_args  # noqa: E402

from nestcraft.net import net_from_dataset  # noqa: E402
from nestcraft.store import Store  # noqa: E402


def _same(a, b) -> bool:
    """Equal bit for bit: arrays (dtype, shape, bytes), dataclasses and tuples field by field."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if hasattr(a, "__dataclass_fields__"):
        return all(_same(getattr(a, k), getattr(b, k)) for k in a.__dataclass_fields__ if k != "caster")
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def stages(step, piece, specs: list[dict], surfaces: dict, kw: dict, back: float, fit) -> dict:
    """One side's outputs per stage (and each stage's CPU s) for one piece."""
    out, cpu = {}, {}
    c0 = time.process_time()
    out["raster"] = step.rasterize(piece.faces_2d, kw["dpi"], kw["bleed_mm"])
    cpu["rasterize"] = time.process_time() - c0
    c0 = time.process_time()
    texs = []
    for spec in specs:
        V = step.to_piece_frame(surfaces[spec["name"]][0], kw["mm_per_unit"], fit)
        caster = step.Caster(V, surfaces[spec["name"]][1])
        caster.first_hits(np.zeros((1, 3)), np.ones((1, 3)))  # Embree commits (builds its BVH) at a first cast
        texs.append(step.Texture(spec["name"], caster, spec.get("mode", "inflation"), spec.get("near_mm"),
                                 spec.get("far_mm")))
    cpu["casters"] = time.process_time() - c0
    c0 = time.process_time()
    pr = step.project_piece(piece, texs, kw["dpi"], kw["bleed_mm"], back)
    cpu["project_piece"] = time.process_time() - c0
    out["projection"] = pr
    depths = {t.name: [pr.depth[k]] for k, t in enumerate(texs)}
    ranges = step.ramp_ranges(specs, depths)
    inks = ["CMY"[k % 3] for k in range(len(texs))]
    c0 = time.process_time()
    out["rgb"] = step.colour_piece(pr.hit, pr.depth, inks, [ranges[t.name] for t in texs])
    cpu["colour_piece"] = time.process_time() - c0
    return out, cpu


def main() -> None:
    ap = pair_args(__doc__, rounds=5)
    ap.add_argument("--pieces", nargs="*", help="net pieces (default: every textured one)")
    args = ap.parse_args()
    store = Store(args.store)
    kw = inputs(store, args.entry, args.orig)["project"]
    net = net_from_dataset(store.get(_records(store.url, "layout")[0]["ref"]))
    from nestcraft.tasks.projection import rays
    from nestcraft.tasks.projection import step as after

    before = base_steps(args.base, Path(tempfile.mkdtemp(prefix="projection-base-")))
    sides = {"before": before, "after": after}
    work = []
    for g, k in kw.items():
        a, b = (store.get(r)["vertices"].values for r in k["frames"][g])
        fit = after.similarity(a, b)
        surfaces = {s["name"]: (store.get(s["ref"])["vertices"].values, store.get(s["ref"])["faces"].values)
                    for s in k["textures"][g]}
        for p in net.pieces:
            if after.group_of(p.name) == g and (not args.pieces or p.name in args.pieces):
                work.append((p, k["textures"][g], surfaces, k, fit))
    back = rays.back_mm(net.size_mm)
    cpu: dict[tuple[str, str, str], list[float]] = {}
    same: dict[str, bool] = {}
    for rnd in range(args.rounds + 1):  # round 0 (imports, first Embree device) is not measured
        order = ("before", "after") if rnd % 2 else ("after", "before")
        for piece, specs, surfaces, k, fit in work:
            outs = {}
            for side in order:
                m = sides[side]
                outs[side], c = stages(m, piece, specs, surfaces, k, back, fit)
                if rnd:
                    for stage, s in c.items():
                        cpu.setdefault((piece.name, stage, side), []).append(s)
            same[piece.name] = same.get(piece.name, True) and all(
                _same(outs["before"][x], outs["after"][x]) for x in outs["after"])
    say(f"{'piece':16s} {'stage':14s} {'before cpu_s':>13s} {'after cpu_s':>12s}  (best of {args.rounds})")
    total = {"before": 0.0, "after": 0.0}
    for piece, *_ in work:
        for stage in ("rasterize", "casters", "project_piece", "colour_piece"):
            b, a = min(cpu[(piece.name, stage, "before")]), min(cpu[(piece.name, stage, "after")])
            total = {"before": total["before"] + b, "after": total["after"] + a}
            say(f"{piece.name:16s} {stage:14s} {b:13.3f} {a:12.3f}")
        say(f"{piece.name:16s} {'same outputs':14s} {'yes' if same[piece.name] else 'NO'}")
    say(f"{'total':31s} {total['before']:13.3f} {total['after']:12.3f}")


if __name__ == "__main__":
    main()
