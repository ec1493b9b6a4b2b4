"""Hierarchy step (paper step c): which group encloses which, as a tree of any depth and width.

Containment is decided exactly on the dense structure surfaces with manifold3d booleans: A lies inside B
when the volume of A minus B is (numerically) zero; A and B are disjoint when A minus B keeps A's volume.

Layered anatomical surfaces often touch: an inner structure shares part of its parent's wall (zero thickness
there) or overlaps it by a few voxels of segmentation. The smaller of two solids still nests in the larger
when at most MAX_OUTSIDE_SHARE of its volume lies outside it; the fit step then pushes its papermesh in
where it is too close (tasks/nesting/local_push.py). The share: a wall shared by half of a ball of radius r
and crossed by an overlap of depth h puts about 1.5 h / r of the ball's volume outside, so 20 % allows a
2 mm (two-voxel) overlap on a 15 mm structure and a 4 mm one on a 30 mm brain region; two structures that
really cross (a sibling placed across its neighbour's wall, a misregistered label) leave 30-70 % outside.
More than that, short of disjoint, is an intersection a nested papercraft cannot represent: the error says
which structure pokes out of which (or that two overlap), by how much, and what to change.
"""

from __future__ import annotations

from dataclasses import dataclass

import manifold3d as m3d
import numpy as np

from nestcraft.caching import step_task
from nestcraft.errors import NestingError
from nestcraft.geometry.solids import to_manifold
from nestcraft.store import Store
from nestcraft.tasks.nesting.proximity import point_mesh_distance
from nestcraft.workers import run_logger

INSIDE_FRAC = 1e-4  # residual volume fraction below which A counts as inside B
DISJOINT_FRAC = 1e-4  # A minus B may lose at most this fraction of A for A and B to count as disjoint
MAX_OUTSIDE_SHARE = 0.2  # the smaller solid nests in the larger (touching) with at most this share outside
DEPTH_POINTS = 20_000  # vertices of the overlap measured for an error message's depth (a fixed stride)


@dataclass(frozen=True)
class Relation:
    """How solid A relates to solid B."""

    inside: bool  # A is inside B
    disjoint: bool  # A and B share no volume
    residual: float  # volume(A - B) / volume(A)


def relate(a: m3d.Manifold, b: m3d.Manifold) -> Relation:
    """Exact relation of A to B from the volume of A minus B."""
    va = a.volume()
    if va <= 0:
        return Relation(False, True, 1.0)
    residual = (a - b).volume() / va
    return Relation(residual <= INSIDE_FRAC, residual >= 1.0 - DISJOINT_FRAC, residual)


def _bbox_overlap(lo_a, hi_a, lo_b, hi_b) -> bool:
    return bool(np.all(lo_a <= hi_b) and np.all(lo_b <= hi_a))


def build_tree(solids: dict[str, m3d.Manifold], touching: dict[str, float] | None = None
               ) -> dict[str, str | None]:
    """Parent of each solid: the smallest solid that encloses it (None for roots).

    Inserting each solid under the deepest enclosing node is the same as picking its smallest-volume
    encloser, since enclosers of one solid are nested in one another. A smaller solid with at most
    MAX_OUTSIDE_SHARE of its volume outside a larger one is enclosed by it too (a touching nest; its share
    outside its parent goes into `touching` when given). Raises NestingError naming both solids when two
    intersect more than that.
    """
    names = list(solids)
    volume = {n: solids[n].volume() for n in names}
    boxes = {}
    for n in names:
        box = solids[n].bounding_box()
        boxes[n] = (np.array(box[:3]), np.array(box[3:]))
    parent: dict[str, str | None] = {}
    shares: dict[str, dict[str, float]] = {n: {} for n in names}
    for a in names:
        enclosers = []
        for b in names:
            # a larger solid's pair is judged from the smaller one's side only: its boolean is not computed
            # (it decides nothing; Colin27: the head and brain minus each smaller group were 3.6 of 4.3 CPU s)
            if a == b or volume[a] > volume[b] or not _bbox_overlap(*boxes[a], *boxes[b]):
                continue
            rel = relate(solids[a], solids[b])
            if rel.inside and volume[a] < volume[b]:
                enclosers.append(b)
            elif rel.disjoint or rel.inside:
                continue
            elif rel.residual <= MAX_OUTSIDE_SHARE:
                enclosers.append(b)
                shares[a][b] = rel.residual
            else:
                raise NestingError(intersection_problem(a, b, solids[a], solids[b], rel.residual), a)
        parent[a] = min(enclosers, key=lambda n: volume[n]) if enclosers else None
        if touching is not None and parent[a] in shares[a]:
            touching[a] = shares[a][parent[a]]
    return parent


def intersection_problem(a: str, b: str, solid_a: m3d.Manifold, solid_b: m3d.Manifold, residual: float) -> str:
    """One line for smaller solid A crossing larger B: A pokes out of B (under half of A outside) or the two
    overlap (more than half outside), with the share of A's volume and the depth in mm, and what to try."""
    pokes = residual < 0.5
    region = (solid_a - solid_b) if pokes else (solid_a ^ solid_b)
    depth = _depth(region, solid_b)
    by = np.ceil(depth) + 1
    grow = f"its `grow_mm` lowered by {by:.0f}: `grow_mm: -{by:.0f}` if it has none"
    if pokes:
        return (f"structure {a!r} pokes out of {b!r}: {residual:.1%} of its volume lies outside {b!r}, up to "
                f"{depth:.1f} mm (a nested structure may stick out by at most {MAX_OUTSIDE_SHARE:.0%}, as a shared "
                f"wall does): shrink the source of {a!r} ({grow}) or correct the surfaces")
    return (f"structures {a!r} and {b!r} overlap: {1 - residual:.1%} of {a!r} lies inside {b!r}, up to {depth:.1f} "
            f"mm deep; they are neither nested (at most {MAX_OUTSIDE_SHARE:.0%} outside) nor apart: shrink one of "
            f"them ({grow}) or move them apart")


def _depth(region: m3d.Manifold, solid_b: m3d.Manifold) -> float:
    """Largest distance from a vertex of `region` to the surface of B (how far A pokes out of or into B)."""
    points = np.asarray(region.to_mesh64().vert_properties, float)[:, :3]
    if not len(points):
        return 0.0
    mb = solid_b.to_mesh64()
    VB, FB = np.asarray(mb.vert_properties, float)[:, :3], np.asarray(mb.tri_verts, np.int64)
    points = points[:: max(1, len(points) // DEPTH_POINTS)]
    return float(point_mesh_distance(points, VB, FB)[0].max())


def depths(parent: dict[str, str | None]) -> dict[str, int]:
    """Depth of each node in the tree (roots are 0)."""
    out = {}
    for n in parent:
        d, p = 0, parent[n]
        while p is not None:
            d, p = d + 1, parent[p]
        out[n] = d
    return out


def several_roots(parent: dict[str, str | None]) -> tuple[str, str] | None:
    """(problem, source) when more than one group encloses all the others' trees: a nested papercraft opens
    one outermost shell, so structures side by side need a structure around them (or entries of their own)."""
    roots = [g for g, p in parent.items() if p is None]
    if len(roots) < 2:
        return None
    names = ", ".join(repr(g) for g in roots)
    return (f"{len(roots)} outermost groups: none of them lies inside another (is a structure meant to be "
            f"inside another outside it?), but a nested papercraft has one outermost papermesh: add a structure "
            f"that encloses them all, or build them as separate entries", names)


def depth_order(parent: dict[str, str | None]) -> list[str]:
    """Names ordered top-down (parents before children), ties in input order."""
    d = depths(parent)
    return sorted(parent, key=lambda n: (d[n], list(parent).index(n)))


def model_extent(lo: list, hi: list) -> float:
    """The model's largest dimension from its parts' lowest and highest corners (one (3,) each): the
    print scale is the size asked over this. The flow computes it from the loads' bounds too, so that the
    approximations can start beside the hierarchy."""
    return float(np.max(np.max(np.asarray(hi, float), axis=0) - np.min(np.asarray(lo, float), axis=0)))


# -- Prefect task ---------------------------------------------------------------------------------------------


@step_task("hierarchy", version="1")
def detect_hierarchy(group_refs: dict[str, list[str]], store_url: str) -> dict:
    """Tree of groups (each the union of its shell structures) from exact containment, plus model extent."""
    logger = run_logger()
    store = Store(store_url)
    solids, lo, hi = {}, [], []
    for group, refs in group_refs.items():
        parts = []
        for ref in refs:
            ds = store.get(ref)
            v, f = ds["vertices"].values, ds["faces"].values
            parts.append(to_manifold(v, f, ds.attrs.get("name", ref)))
            lo.append(v.min(axis=0))
            hi.append(v.max(axis=0))
        solids[group] = m3d.Manifold.batch_boolean(parts, m3d.OpType.Add) if len(parts) > 1 else parts[0]
    touching: dict[str, float] = {}
    failure: tuple[str, str | None] | None = None
    try:
        parent = build_tree(solids, touching)
    except NestingError as exc:
        failure = (exc.problem, exc.source)
    else:
        failure = several_roots(parent)
    if failure is not None:  # raised afresh, outside the handler: no traceback keeps a Manifold alive past the
        del solids, parts  # build (nanobind reports each such instance as leaked at exit)
        raise NestingError(*failure)
    extent = model_extent(lo, hi)
    for g in depth_order(parent):
        logger.info("%s inside %s%s", g, parent[g] or "(root)",
                    f" (touching: {touching[g]:.1%} of its volume outside)" if g in touching else "")
    return {"parents": parent, "order": depth_order(parent), "extent": extent,
            "volumes": {g: float(s.volume()) for g, s in solids.items()}, "touching": touching}
