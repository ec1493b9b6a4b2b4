"""Time `cut_level` on a 150-face outer papermesh (~150 mm) with 1-3 child papermeshes, over many planes.

The outer is `approximate` of a bumpy ellipsoid; the children are approximations of smaller bumpy
ellipsoids inside it (checked: inside with the clearance). Each level is cut by planes through the
children's area centroid with seeded random normals, keeping those that cross every child (the others
fail at once with a NestingError). Reports per level: valid cuts, wall seconds per cut (median, max),
piece face counts, the volume error against the manifold3d envelope, the Hausdorff distance (mm)
between the uncut outer (cavity) surface and the pieces' faces cut from it, and the failure reasons.
The machine is shared: allow +-30 %.

Run: `nice .venv/bin/python bench/cut.py [n_planes]`
"""

from __future__ import annotations

import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nestcraft import shapes
from nestcraft.errors import NestcraftError  # noqa: E402
from nestcraft.tasks.cut.envelope import cut_level  # noqa: E402
from nestcraft.tasks.nesting.fit import inside, min_distance  # noqa: E402
from nestcraft.tasks.papermesh.approximate import approximate, surface_distance  # noqa: E402
from nestcraft.tasks.viewpoint.entropy import area_centroid  # noqa: E402

MM_PER_UNIT = 75.0  # the outer spans ~150 mm
BUDGET = 150


def bumpy(scale, centre=(0.0, 0.0, 0.0), seed=0, level=4):
    return shapes.bumpy(level, seed, bumps=8, max_freq=5.0, scale=scale, centre=centre)


def papermesh(V, F, budget):
    a = approximate(V, F, budget, MM_PER_UNIT)
    return a.vertices, a.faces


def levels():
    outer = papermesh(*bumpy((1.0, 0.9, 1.1)), BUDGET)
    kids = {
        1: [((0.55, 0.5, 0.6), (0.0, 0.0, 0.05), 100, 1)],
        2: [((0.35, 0.4, 0.45), (-0.4, 0.0, 0.0), 100, 2), ((0.3, 0.35, 0.4), (0.42, 0.05, 0.0), 80, 3)],
        3: [((0.3, 0.3, 0.35), (-0.45, 0.0, 0.1), 80, 4), ((0.25, 0.28, 0.3), (0.42, 0.0, 0.2), 80, 5),
            ((0.25, 0.25, 0.3), (0.0, 0.1, -0.55), 80, 6)],
    }
    out = {}
    for k, spec in kids.items():
        children = [papermesh(*bumpy(s, c, seed), b) for s, c, b, seed in spec]
        for V, F in children:
            assert inside(V, F, *outer) and min_distance(V, F, *outer) * MM_PER_UNIT >= 1.0
        out[k] = (outer, children)
    return out


def main(n_planes: int = 20) -> None:
    rng = np.random.default_rng(0)
    for k, ((OV, OF), children) in levels().items():
        point = area_centroid(np.concatenate([v for v, _ in children]),
                              np.concatenate([f + sum(len(v) for v, _ in children[:i])
                                              for i, (_, f) in enumerate(children)]))
        times, faces, vol, haus, cav, fails = [], [], [], [], [], Counter()
        normals, drawn = [], 0
        while len(normals) < n_planes:  # planes that cross every child (the others fail at once)
            n = rng.standard_normal(3)
            drawn += 1
            if all(np.ptp(np.sign(v @ n - n @ point)) == 2 for v, _ in children):
                normals.append(n)
        for n in normals:
            t0 = time.perf_counter()
            try:
                r = cut_level(OV, OF, children, n, point, MM_PER_UNIT, BUDGET)
            except NestcraftError as exc:
                times.append(time.perf_counter() - t0)
                fails[f"{type(exc).__name__}: {exc}"[:150]] += 1
                continue
            times.append(time.perf_counter() - t0)
            faces += [p.report.n_faces for p in r.pieces]
            vol.append(100 * abs(sum(p.report.volume for p in r.pieces) / r.envelope_volume - 1))
            haus.append(_deviation(r.pieces, 0, OV, OF) * MM_PER_UNIT)
            cav.append(max(_deviation(r.pieces, j + 1, *c) for j, c in enumerate(r.cavities)) * MM_PER_UNIT)
        ok = n_planes - sum(fails.values())
        out(f"{k} child(ren), outer {len(OF)} faces, children {[len(f) for _, f in children]} faces; "
            f"{n_planes} of {drawn} random planes cross every child: {ok} valid cuts; {np.median(times):.2f} s "
            f"median, {max(times):.2f} s max per cut")
        if ok:
            out(f"  piece faces {min(faces)}-{max(faces)} (median {int(np.median(faces))}); volume error "
                f"median {np.median(vol):.3f} %, max {max(vol):.3f} %; outer-surface Hausdorff median "
                f"{np.median(haus):.2f} mm, max {max(haus):.2f} mm; cavity {np.median(cav):.2f} / {max(cav):.2f} mm")
        for reason, count in fails.most_common():
            out(f"  {count}x {reason}")


def out(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def _deviation(pieces, source, V, F) -> float:
    """Hausdorff distance between the uncut surface and the union of the pieces' faces cut from it."""
    parts = [(p.vertices, p.faces[p.source == source]) for p in pieces]
    offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
    PV = np.concatenate([v for v, _ in parts])
    PF = np.concatenate([f + o for (_, f), o in zip(parts, offsets, strict=True)])
    return surface_distance(PV, PF, V, F, n_samples=20_000)[1]


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
