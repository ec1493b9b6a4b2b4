"""Time the stability check on nested heads of 2-6 pieces of 100-400 faces, slab vs V-HACD decomposition.

A head is an ellipsoid papermesh (200 x 180 x 230 mm, flat base) minus an ellipsoidal cavity, cut
into 1-2 pieces by horizontal planes; the inner level is a sphere or a cut spherical shell dropped onto
the cavity floor (and a sphere inside that). Reports wall and CPU seconds per `check_stability` and
per decomposition (cold caches), and the verdict. The machine is shared: compare CPU seconds.

Run: `nice .venv/bin/python bench/stability.py [--no-vhacd]`
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import manifold3d as m3d
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nestcraft.tasks.stability.assembly import (  # noqa: E402
    Body,
    check_stability,
    convex_parts,  # noqa: E402
)
from nestcraft.tasks.stability.physics import drop_distance  # noqa: E402

STRETCH = (1.0, 0.9, 1.15)


def _mesh(man):
    mm = man.to_mesh()
    return np.asarray(mm.vert_properties[:, :3], np.float64), np.asarray(mm.tri_verts, np.int64)


def _drop(V, F, support: Body) -> np.ndarray:
    return V - [0.0, 0.0, drop_distance(V, F, support.vertices, support.faces)]


def head(seg: int, cuts: tuple[float, ...], nested: bool) -> list[Body]:
    """Outer level cut at `cuts` (mm); inner level a sphere, or a cut shell holding a sphere if `nested`."""
    outer = m3d.Manifold.sphere(100.0, seg).scale(STRETCH).trim_by_plane((0, 0, 1), -90.0)
    rest = outer - m3d.Manifold.sphere(70.0, seg).scale(STRETCH)
    pieces = []
    for z in sorted(cuts, reverse=True):
        top, rest = rest.split_by_plane((0, 0, 1), z)
        pieces.append(top)
    bodies = [Body(f"head/{i}", *_mesh(p)) for i, p in enumerate(pieces + [rest])]
    bottom = bodies[-1]
    if not nested:
        V, F = _mesh(m3d.Manifold.sphere(62.0, max(seg - 4, 8)))
        return bodies + [Body("brain", _drop(V, F, bottom), F)]
    shell = m3d.Manifold.sphere(62.0, seg) - m3d.Manifold.sphere(45.0, seg)
    top, low = shell.split_by_plane((0, 0, 1), 5.0)
    (VL, FL), (VT, FT) = _mesh(low), _mesh(top)
    dz = drop_distance(VL, FL, bottom.vertices, bottom.faces)
    low_body = Body("brain/bottom", VL - [0, 0, dz], FL)
    V, F = _mesh(m3d.Manifold.sphere(40.0, max(seg - 8, 8)))
    core = Body("core", _drop(V, F, low_body), F)
    return bodies + [low_body, Body("brain/top", VT - [0, 0, dz], FT), core]


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def _clear_caches() -> None:
    convex_parts._SLAB_CACHE.clear()
    convex_parts._VHACD_CACHE.clear()


def run(label: str, bodies: list[Body], vhacd: bool) -> None:
    faces = "+".join(str(len(b.faces)) for b in bodies)
    _clear_caches()
    parts, wd, cd = _timed(lambda: [convex_parts.slab_parts(b.vertices, b.faces) for b in bodies])
    r, w, c = _timed(lambda: check_stability(bodies))
    moves = max(b.max_move_mm for b in r.bodies)
    turns = max(b.max_turn_deg for b in r.bodies)
    sys.stdout.write(
        f"{label:28s} faces {faces:22s} slab: {sum(map(len, parts)):4d} hulls, decompose {wd:5.2f} s "
        f"(cpu {cd:5.2f}), check {w:5.2f} s (cpu {c:5.2f}); stable={r.stable} max {moves:.2f} mm {turns:.2f} deg\n"
    )
    if vhacd:
        parts, wd, cd = _timed(lambda: [convex_parts.vhacd_parts(b.vertices, b.faces) for b in bodies])
        r, w, c = _timed(lambda: check_stability(bodies, decomposition="vhacd"))
        moves = max(b.max_move_mm for b in r.bodies)
        turns = max(b.max_turn_deg for b in r.bodies)
        sys.stdout.write(
            f"{'':28s} {'':28s} vhacd: {sum(map(len, parts)):3d} hulls, decompose {wd:5.2f} s "
            f"(cpu {cd:5.2f}), check {w:5.2f} s (cpu {c:5.2f}); stable={r.stable} max {moves:.2f} mm {turns:.2f} deg\n"
        )
    sys.stdout.flush()


def main() -> None:
    vhacd = "--no-vhacd" not in sys.argv
    cases = [
        ("2 pieces (top, bottom)", 16, (0.0,), None),
        ("2 pieces (top, bottom)", 24, (0.0,), None),
        ("3 = 2 pieces + sphere", 16, (0.0,), False),
        ("3 = 2 pieces + sphere", 24, (0.0,), False),
        ("4 = 3 pieces + sphere", 20, (40.0, -20.0), False),
        ("6 = 3 + 2 pieces + sphere", 20, (40.0, -20.0), True),
    ]
    for label, seg, cuts, nested in cases:
        bodies = head(seg, cuts, bool(nested))
        if nested is None:
            bodies = bodies[:-1]
        run(f"{label} seg {seg}", bodies, vhacd and len(bodies) <= 3)


if __name__ == "__main__":
    main()
