"""Many label boxes at once against a `labels.Placer`'s obstacles: the same answers as `Placer.free`, one by one.

The free sheet space tries up to thousands of places per number (free_space.SheetSpace.place); asking the
placer about each in turn was most of a crowded page's plan (mannequin-1376: ~80 % of 33 CPU s). Here the
boxes of a batch are paired with the obstacles of the grid cells they reach (the cells `Placer._hits`
visits) and the separating-axis test runs on all pairs as numpy arrays, with the same operations in the same
order as the scalar test, so every comparison sees the same float64 numbers. The one exception is the
squared reach of the first test, which Python computes with C `pow` (not always `x * x`, to the last bit):
pairs whose squared distance lies within a few units in the last place of it are decided again with
Python's own `**`. So `boxes_hit` equals `[placer._hits(...) for each box]` exactly, not nearly.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from nestcraft.tasks.print.labels import Placer

OFFSET = 1 << 30  # cell indices are shifted by this into non-negative 31-bit halves of one int64 key
NEAR_POW = 1e-12  # relative band around the squared reach where Python's `**` decides (pow vs x * x)


def cell_key(i, j):
    """One int64 per grid cell (i, j) (as `Placer.grid`'s keys; |i|, |j| < 2**30): ints or int64 arrays."""
    return ((i + OFFSET) << 32) | (j + OFFSET)


class Snapshot:
    """The placer's items and grid as arrays, for one placer state (rebuilt after `add`).

    `earlier`: the snapshot of an earlier state of the same placer (items are only ever appended), whose arrays
    are extended by the new items instead of being rebuilt: the same arrays, with the grid merged in the order a
    stable sort of all cell keys gives (the reaches, kept per box, are not carried over: a page's boxes rarely
    repeat between its free-space searches)."""

    def __init__(self, placer: Placer, earlier: Snapshot | None = None) -> None:
        self.count = len(placer.items)
        start = earlier.count if earlier is not None else 0
        items = np.array([row[:8] for row in placer.items[start:]], float).reshape(-1, 8)
        leader = np.array([row[8] for row in placer.items[start:]], bool)
        keys = np.asarray(placer.cell_keys[earlier.cells if earlier is not None else 0:], np.int64)
        members = np.asarray(placer.cell_items[earlier.cells if earlier is not None else 0:], np.int64)
        self.cells = len(placer.cell_keys)
        new_cols = tuple(np.ascontiguousarray(items[:, k]) for k in range(8))
        if earlier is None:
            self.cols = new_cols  # ox oy oux ouy ovx ovy oa ob
            self.leader = leader
        else:
            self.cols = tuple(np.concatenate([old, new]) for old, new in zip(earlier.cols, new_cols, strict=True))
            self.leader = np.concatenate([earlier.leader, leader])
        self.extent = self.cols[6] + self.cols[7]  # a + b: no reach of an item along any axis is longer
        boxes = ~self.leader[members]
        self.grid = _merged(earlier.grid if earlier is not None else None, keys, members)  # every item's cells
        self.box_grid = _merged(earlier.box_grid if earlier is not None else None, keys[boxes],
                                members[boxes])  # the label boxes' cells only
        self.reaches: dict[tuple[float, ...], tuple[np.ndarray, ...]] = {}  # _item_reaches by box size and axes


def _merged(grid: tuple[np.ndarray, np.ndarray] | None, keys: np.ndarray, members: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """(sorted cell keys, their items): `grid` (already sorted) with the rows (keys, members) added after it, as
    a stable sort of all the rows in order orders them (a key's earlier rows first)."""
    order = np.argsort(keys, kind="stable")
    keys, members = keys[order], members[order]
    if grid is None:
        return keys, members
    at = np.searchsorted(grid[0], keys, "right")
    return np.insert(grid[0], at, keys), np.insert(grid[1], at, members)


def _snapshot(placer: Placer) -> Snapshot:
    snap = placer.snapshot
    if snap is None or snap.count != len(placer.items):
        snap = placer.snapshot = Snapshot(placer, snap)
    return snap


def _pairs(grid: tuple[np.ndarray, np.ndarray], cx: np.ndarray, cy: np.ndarray, r: np.ndarray,
           cell: float) -> tuple[np.ndarray, np.ndarray]:
    """(query, item) index pairs: every item of `grid` (sorted cell keys, their items) registered in a cell
    that query box i reaches (radius r[i], as `Placer._cells`)."""
    keys_sorted, members = grid
    if not r.any():  # one cell per query (the cell of its point): no cell ranges to expand
        keys = cell_key(np.floor(cx / cell).astype(np.int64), np.floor(cy / cell).astype(np.int64))
        lo = np.searchsorted(keys_sorted, keys, "left")
        n = np.searchsorted(keys_sorted, keys, "right") - lo
        pq = np.repeat(np.arange(len(cx)), n)
        at = np.repeat(lo - np.cumsum(n) + n, n) + np.arange(len(pq))
        return pq, members[at]
    i0 = np.floor((cx - r) / cell).astype(np.int64)
    i1 = np.floor((cx + r) / cell).astype(np.int64)
    j0 = np.floor((cy - r) / cell).astype(np.int64)
    j1 = np.floor((cy + r) / cell).astype(np.int64)
    ny = j1 - j0 + 1
    per = (i1 - i0 + 1) * ny
    q = np.repeat(np.arange(len(cx)), per)
    t = np.arange(len(q)) - np.repeat(np.cumsum(per) - per, per)
    keys = cell_key(i0[q] + t // ny[q], j0[q] + t % ny[q])
    lo = np.searchsorted(keys_sorted, keys, "left")
    n = np.searchsorted(keys_sorted, keys, "right") - lo
    pq = np.repeat(q, n)
    at = np.repeat(lo, n) + (np.arange(len(pq)) - np.repeat(np.cumsum(n) - n, n))
    return pq, members[at]


def _hit_pairs(snap: Snapshot, active: np.ndarray, pq: np.ndarray, pk: np.ndarray, query: tuple,
               gap: float) -> np.ndarray:
    """The queries `pq` of the (query, item) pairs that `Placer._hits` finds within `gap` (not apart).

    A pair whose distance along the query's v axis (a leader's normal) is past a bound on the reach there
    (the item's half extents summed, plus a relative 1e-9: more than rounding can add) is apart by that
    axis's test for sure; the other pairs take the five tests as `_hits` computes them."""
    keep = active[pk]
    pq, pk = pq[keep], pk[keep]
    cx, cy, ux, uy, vx, vy, a, b, ab = query
    own_v = a * np.abs(vx * ux + vy * uy) + b * np.abs(vx * vx + vy * vy)  # per query, as `_hits`
    dx, dy = snap.cols[0][pk] - cx[pq], snap.cols[1][pk] - cy[pq]
    across = np.abs(dx * vx[pq] + dy * vy[pq])
    near = across < (own_v[pq] + snap.extent[pk] + gap) * (1.0 + 1e-9)
    pq, pk, dx, dy, across = pq[near], pk[near], dx[near], dy[near], across[near]
    oux, ouy, ovx, ovy, oa, ob = (snap.cols[k][pk] for k in (2, 3, 4, 5, 6, 7))
    ux, uy, vx, vy, a, b, ab, own_v = (x[pq] for x in (ux, uy, vx, vy, a, b, ab, own_v))
    d2 = dx * dx + dy * dy
    reach = ab + oa + ob + gap
    sq = reach * reach
    apart = d2 >= sq
    for k in np.flatnonzero(np.abs(d2 - sq) <= NEAR_POW * sq).tolist():  # Python's float ** is C pow
        apart[k] = float(d2[k]) >= float(reach[k]) ** 2
    apart |= across >= (own_v + oa * np.abs(vx * oux + vy * ouy) + ob * np.abs(vx * ovx + vy * ovy)) + gap
    own_u = a * np.abs(ux * ux + uy * uy) + b * np.abs(ux * vx + uy * vy)
    apart |= np.abs(dx * ux + dy * uy) >= (own_u + oa * np.abs(ux * oux + uy * ouy)
                                           + ob * np.abs(ux * ovx + uy * ovy)) + gap
    apart |= np.abs(dx * oux + dy * ouy) >= (a * np.abs(oux * ux + ouy * uy) + b * np.abs(oux * vx + ouy * vy)
                                             + oa * np.abs(oux * oux + ouy * ouy)
                                             + ob * np.abs(oux * ovx + ouy * ovy)) + gap
    apart |= np.abs(dx * ovx + dy * ovy) >= (a * np.abs(ovx * ux + ovy * uy) + b * np.abs(ovx * vx + ovy * vy)
                                             + oa * np.abs(ovx * oux + ovy * ouy)
                                             + ob * np.abs(ovx * ovx + ovy * ovy)) + gap
    return pq[~apart]


def _start(placer: Placer, n: int) -> tuple[np.ndarray, Snapshot | None, np.ndarray | None]:
    """A batch test's start: N answers, all no hit yet, and the placer's snapshot and active flags (None,
    None when there is nothing to test: no box, or no placed item)."""
    hit = np.zeros(n, bool)
    if n == 0 or not placer.items:
        return hit, None, None
    return hit, _snapshot(placer), np.asarray(placer.active, bool)


def boxes_hit(placer: Placer, cx: np.ndarray, cy: np.ndarray, ux: np.ndarray, uy: np.ndarray, vx: np.ndarray,
              vy: np.ndarray, a: np.ndarray, b: np.ndarray, leader: bool, gap: float, cell: float,
              first: tuple[np.ndarray, ...] = ()) -> np.ndarray:
    """(N,) bool: `Placer._hits` of each box (centre cx, cy; unit axes u, v; half extents a, b; all (N,)
    float64), every box a leader (`leader`: other leaders do not count) or none.

    The boxes meet the obstacles of the cells of a few points of theirs first (`first`: (N, 2) points,
    default the centres; a leader's ends), where most boxes of a crowded page are taken, then the boxes
    still free meet all of their cells' obstacles: a hit in either is a hit of `_hits`, which visits those
    cells too."""
    hit, snap, active = _start(placer, len(cx))
    if snap is None:
        return hit
    query = (cx, cy, ux, uy, vx, vy, a, b, a + b)
    grid = snap.box_grid if leader else snap.grid
    for points in first or (np.column_stack([cx, cy]),):
        todo = np.flatnonzero(~hit)
        sub = tuple(x[todo] for x in query)
        pq, pk = _pairs(grid, points[todo, 0], points[todo, 1], np.zeros(len(todo)), cell)
        hit[todo[_hit_pairs(snap, active, pq, pk, sub, gap)]] = True
    todo = np.flatnonzero(~hit)
    if len(todo):
        sub = tuple(x[todo] for x in query)
        pq, pk = _pairs(grid, sub[0], sub[1], sub[8] + gap, cell)
        hit[todo[_hit_pairs(snap, active, pq, pk, sub, gap)]] = True
    return hit


def _item_reaches(snap: Snapshot, ux: float, uy: float, vx: float, vy: float, a: float, b: float,
                  gap: float) -> tuple[np.ndarray, ...]:
    """Per item, the right-hand sides of `Placer._hits`' five tests against a box of half extents a, b on
    axes u, v (the same for every box of a batch: these terms need no pair), computed as `_hits` does;
    kept in the snapshot."""
    key = (ux, uy, vx, vy, a, b, gap)
    if key not in snap.reaches:
        snap.reaches[key] = _reaches(snap.cols, ux, uy, vx, vy, a, b, gap)
    return snap.reaches[key]


def _reaches(cols: tuple[np.ndarray, ...], ux: float, uy: float, vx: float, vy: float, a: float, b: float,
             gap: float) -> tuple[np.ndarray, ...]:
    oux, ouy, ovx, ovy, oa, ob = (cols[k] for k in (2, 3, 4, 5, 6, 7))
    reach = a + b + oa + ob + gap
    sq = np.array([r ** 2 for r in reach.tolist()])  # Python's float ** (C pow), as `_hits`
    own_u = a * abs(ux * ux + uy * uy) + b * abs(ux * vx + uy * vy)
    own_v = a * abs(vx * ux + vy * uy) + b * abs(vx * vx + vy * vy)
    r_u = (own_u + oa * np.abs(ux * oux + uy * ouy) + ob * np.abs(ux * ovx + uy * ovy)) + gap
    r_v = (own_v + oa * np.abs(vx * oux + vy * ouy) + ob * np.abs(vx * ovx + vy * ovy)) + gap
    r_ou = (a * np.abs(oux * ux + ouy * uy) + b * np.abs(oux * vx + ouy * vy) + oa * np.abs(oux * oux + ouy * ouy)
            + ob * np.abs(oux * ovx + ouy * ovy)) + gap
    r_ov = (a * np.abs(ovx * ux + ovy * uy) + b * np.abs(ovx * vx + ovy * vy) + oa * np.abs(ovx * oux + ovy * ouy)
            + ob * np.abs(ovx * ovx + ovy * ovy)) + gap
    return sq, r_u, r_v, r_ou, r_ov


def same_boxes_hit(placer: Placer, cx: np.ndarray, cy: np.ndarray, axes: list[tuple[np.ndarray, np.ndarray]],
                   which: np.ndarray, a: float, b: float, gap: float, cell: float) -> np.ndarray:
    """(N,) bool: `Placer._hits` of label boxes of one size (half extents a, b) at centres cx, cy, box i on
    the axes `axes[which[i]]` ((u, v) unit vectors, as `labels.frame`). With one size and a few axes, the
    terms of each test that do not depend on the box's centre are found once per item and axes."""
    hit, snap, active = _start(placer, len(cx))
    if snap is None:
        return hit
    ox, oy, oux, ouy, ovx, ovy = snap.cols[:6]
    r = float(a) + float(b) + gap
    for k, (u, v) in enumerate(axes):
        ux, uy, vx, vy = float(u[0]), float(u[1]), float(v[0]), float(v[1])
        sq, r_u, r_v, r_ou, r_ov = _item_reaches(snap, ux, uy, vx, vy, float(a), float(b), gap)
        mine = np.flatnonzero(which == k)
        for radius in (0.0, r):  # the centre's cell first (most boxes are taken there), then all their cells
            todo = mine[~hit[mine]]
            if not len(todo):
                break
            pq, pk = _pairs(snap.grid, cx[todo], cy[todo], np.full(len(todo), radius), cell)
            keep = active[pk]
            pq, pk = pq[keep], pk[keep]
            dx, dy = ox[pk] - cx[todo][pq], oy[pk] - cy[todo][pq]
            near = ~(dx * dx + dy * dy >= sq[pk])
            near &= ~(np.abs(dx * vx + dy * vy) >= r_v[pk])
            near &= ~(np.abs(dx * ux + dy * uy) >= r_u[pk])
            near &= ~(np.abs(dx * oux[pk] + dy * ouy[pk]) >= r_ou[pk])
            near &= ~(np.abs(dx * ovx[pk] + dy * ovy[pk]) >= r_ov[pk])
            hit[todo[pq[near]]] = True
    return hit


def segment_boxes(lines: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centres (N, 2), unit directions (N, 2) and half lengths (N,) of segments (N, 2, 2), as
    `labels._segment_box` gives them one by one."""
    lines = np.asarray(lines, float).reshape(-1, 2, 2)
    d = lines[:, 1] - lines[:, 0]
    length = np.hypot(d[:, 0], d[:, 1])
    long = length > 1e-12
    u = np.tile(np.array([1.0, 0.0]), (len(lines), 1))
    u[long] = d[long] / length[long, None]
    return 0.5 * (lines[:, 0] + lines[:, 1]), u, 0.5 * length
