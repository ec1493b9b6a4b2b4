"""Hierarchy step (paper step c): which group encloses which, as a tree of any depth and width.

Containment is decided exactly on the dense structure surfaces with manifold3d booleans: A lies inside B
when the volume of A minus B is (numerically) zero; A and B are disjoint when A minus B keeps A's volume.
Anything in between means the two surfaces intersect, which a nested papercraft cannot represent.
"""

from __future__ import annotations

from dataclasses import dataclass

import manifold3d as m3d
import numpy as np
from prefect import get_run_logger

from nestcraft.caching import step_task
from nestcraft.errors import NestingError
from nestcraft.geometry.solids import to_manifold
from nestcraft.store import Store

INSIDE_FRAC = 1e-4  # residual volume fraction below which A counts as inside B
DISJOINT_FRAC = 1e-4  # A minus B may lose at most this fraction of A for A and B to count as disjoint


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


def build_tree(solids: dict[str, m3d.Manifold]) -> dict[str, str | None]:
    """Parent of each solid: the smallest solid that encloses it (None for roots).

    Inserting each solid under the deepest enclosing node is the same as picking its smallest-volume
    encloser, since enclosers of one solid are nested in one another. Raises NestingError naming both
    solids when two intersect.
    """
    names = list(solids)
    volume = {n: solids[n].volume() for n in names}
    boxes = {}
    for n in names:
        box = solids[n].bounding_box()
        boxes[n] = (np.array(box[:3]), np.array(box[3:]))
    parent: dict[str, str | None] = {}
    for a in names:
        enclosers = []
        for b in names:
            if a == b or not _bbox_overlap(*boxes[a], *boxes[b]):
                continue
            rel = relate(solids[a], solids[b])
            if rel.inside and volume[a] < volume[b]:
                enclosers.append(b)
            elif not rel.disjoint and not rel.inside:
                back = relate(solids[b], solids[a])
                if not back.inside:
                    raise NestingError(f"structures {a!r} and {b!r} intersect ({rel.residual:.1%} of {a!r} "
                                       f"lies outside {b!r}); nest them or separate them", a)
        parent[a] = min(enclosers, key=lambda n: volume[n]) if enclosers else None
    return parent


def depths(parent: dict[str, str | None]) -> dict[str, int]:
    """Depth of each node in the tree (roots are 0)."""
    out = {}
    for n in parent:
        d, p = 0, parent[n]
        while p is not None:
            d, p = d + 1, parent[p]
        out[n] = d
    return out


def depth_order(parent: dict[str, str | None]) -> list[str]:
    """Names ordered top-down (parents before children), ties in input order."""
    d = depths(parent)
    return sorted(parent, key=lambda n: (d[n], list(parent).index(n)))


# -- Prefect task ---------------------------------------------------------------------------------------------


@step_task("hierarchy", version="1")
def detect_hierarchy(group_refs: dict[str, list[str]], store_url: str) -> dict:
    """Tree of groups (each the union of its shell structures) from exact containment, plus model extent."""
    logger = get_run_logger()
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
    parent = build_tree(solids)
    extent = float(np.max(np.max(hi, axis=0) - np.min(lo, axis=0)))
    for g in depth_order(parent):
        logger.info("%s inside %s", g, parent[g] or "(root)")
    return {"parents": parent, "order": depth_order(parent), "extent": extent,
            "volumes": {g: float(s.volume()) for g, s in solids.items()}}
