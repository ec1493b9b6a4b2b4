"""One cavity for siblings too close for a wall between their cavities (issue 12).

Two cavities side by side are parted by the parent piece's paper: two sheets, one on each cavity. Cavities
grown by the paper's gap that come closer than that leave no room for the wall (and the cap strip between
their rims cannot be triangulated within the limits: pebbles 1.5 mm apart gave cap angles of 2.5 degrees,
the cut halved the gaps below the paper's to part them). Such children share one cavity: the convex hull of
all their vertices grown by the largest of their gaps, each child at least its own gap inside it. Groups are
closed under closeness: a shared cavity that comes too close to another cavity takes that one's children in.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from nestcraft.errors import NestingError
from nestcraft.tasks.nesting.fit import min_distance

Mesh = tuple[np.ndarray, np.ndarray]


def close_groups(cavities: list[Mesh], reach: float) -> list[list[int]]:
    """Children whose cavities come closer than `reach` (transitively), each group in index order; a child
    alone is a group of one. Groups are ordered by their first child."""
    n = len(cavities)
    pairs = [(j, k) for k in range(n) for j in range(k) if min_distance(*cavities[k], *cavities[j]) < reach]
    rows, cols = (np.array(x, np.int64) for x in zip(*pairs, strict=True)) if pairs else (np.zeros(0, np.int64),) * 2
    _, label = connected_components(sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)), directed=False)
    groups = [np.flatnonzero(label == c).tolist() for c in range(label.max() + 1 if n else 0)]
    return sorted(groups, key=lambda g: g[0])


def share_cavities(outer: Mesh, kids: list[Mesh], gaps: list[float], cavities: list[Mesh],
                   hull: Callable[[np.ndarray, float], Mesh | None], reach: float, growths: tuple[float, ...] = (1.0,)
                   ) -> tuple[list[list[int]], list[Mesh]]:
    """The level's cavity surfaces: (groups of children, one surface per group), for cavities closer than `reach`
    (model units: the parent's two walls, `paper.walls_mm`) to each other sharing one. A group of one keeps its own
    cavity; a larger group gets `hull(points, growth x gap)` (the grown convex hull of its children's vertices,
    its largest gap), the first of `growths` whose hull holds each of its children at least that child's gap
    inside (a hull's quality repair may move it towards them) and clears the outer. The smallest growth comes
    first: a child rattles in a wider cavity (pebbles 12 mm thick tilted 8.6 degrees in a hull grown by twice
    the paper's gap, and stood in one grown by the gap).

    Raises
    ------
    NestingError
        a group's shared cavity cannot be built (no valid hull, or it meets a child or the outer).
    """
    surfaces = list(cavities)
    members = [[k] for k in range(len(kids))]
    while True:
        groups = close_groups(surfaces, reach)
        if all(len(g) == 1 for g in groups):
            return [members[g[0]] for g in groups], [surfaces[g[0]] for g in groups]
        merged_members, merged = [], []
        for g in groups:
            children = sorted(k for i in g for k in members[i])
            if len(g) == 1:
                merged_members.append(children)
                merged.append(surfaces[g[0]])
                continue
            gap = max(gaps[k] for k in children)
            points = np.vstack([kids[k][0] for k in children])
            names = ", ".join(map(str, children))
            shared = next((h for h in (hull(points, f * gap) for f in growths) if h is not None
                           and all(min_distance(*h, *kids[k]) >= gaps[k] * (1 - 1e-9) for k in children)), None)
            if shared is None:
                raise NestingError(f"children {names} are too close for a wall between their cavities, and no "
                                   f"shared convex cavity meets the limits with their gaps", "cut")
            if min_distance(*shared, *outer) == 0.0:
                raise NestingError(f"the shared cavity of children {names} meets the outer", "cut")
            merged_members.append(children)
            merged.append(shared)
        surfaces, members = merged, merged_members
