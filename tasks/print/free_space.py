"""The free sheet space around the patches of one page: where a number that found no legible room inside its
patch may sit instead, with a leader to the side it names.

A place is free when the label's ink box, grown by `labels.CLEAR_MM`, lies inside the printable rectangle and
touches no face and no tab of the page (so no cut line, fold line or tab outline either: they all run along
face and tab sides), and its leader crosses no face or tab before it reaches the side it names. Candidates
are tried in a fixed order (nearest to the side's midpoint first), so placement stays deterministic.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely

from nestcraft.tasks.print.labels import (
    CLEAR_MM,
    LEADER_GAP_MM,
    Label,
    Placer,
    Request,
    direction_deg,
    frame,
    ink_box,
)

OFFSETS_MM = (0.8, 1.5, 2.5, 4.0, 6.0, 8.5, 12.0)  # box to the side it names, across the side
SHIFTS_MM = (0.0, 1.5, -1.5, 3.0, -3.0, 5.0, -5.0, 8.0, -8.0)  # box centre along the side, from its midpoint
RING_MM = (2.0, 3.0, 4.5, 6.0, 8.0, 10.5, 13.5, 17.0, 21.0, 26.0, 32.0)  # then around a side's midpoint, box centres at
RING_STEPS = 24  # these distances in this many directions
FAR_RING_MM = (36.0, 41.0, 47.0, 54.0, 62.0, 71.0, 81.0, 92.0)  # a last try farther out (a crowded corner),
FAR_STEP_MM = 3.0  # box centres this far apart along each circle
FREE_TRIES = 1000  # places (clear of faces and tabs) tried against the labels per pass, nearest first
OFF_MIDDLE = (0.3, 0.7)  # last: leaders to these points of a side (fractions from its start)
TOUCH_MM = 0.05  # the last stretch of a leader, where it meets the side it names (not a crossing)


class SheetSpace:
    """The faces and tabs of a page as obstacles, and the rectangle labels must stay in (mm, y down).

    polygons : (K, 2) outlines of every face and tab on the page; rect : (x0, y0, x1, y1) printable area.
    """

    def __init__(self, polygons: Sequence[np.ndarray], rect: tuple[float, float, float, float]) -> None:
        self.rect = tuple(map(float, rect))
        self.tree = shapely.STRtree([shapely.Polygon(np.asarray(p, float)) for p in polygons if len(p) >= 3])

    def holds(self, centres: np.ndarray, a: float, b: float, angles: np.ndarray) -> np.ndarray:
        """(N,) bool: whether boxes (half extents a along the text, b across) at `centres : (N, 2)` and
        `angles : (N,)` degrees, grown by CLEAR_MM, lie inside the rectangle, clear of every face and tab."""
        centres = np.asarray(centres, float).reshape(-1, 2)
        u, v = _axes(angles)
        ga, gb = a + CLEAR_MM, b + CLEAR_MM
        corners = np.stack([centres + sx * ga * u + sy * gb * v for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))],
                           axis=1)
        x0, y0, x1, y1 = self.rect
        ok = ((corners[..., 0] >= x0) & (corners[..., 0] <= x1) & (corners[..., 1] >= y0)
              & (corners[..., 1] <= y1)).all(axis=1)
        if ok.any():  # a centre on a face or tab: that box meets it (a cheap point query rules most out)
            idx = np.flatnonzero(ok)
            hit = self.tree.query(shapely.points(centres[idx]), predicate="intersects")[0]
            ok[idx[np.unique(hit)]] = False
        if ok.any():
            idx = np.flatnonzero(ok)
            hit = self.tree.query(shapely.polygons(corners[idx]), predicate="intersects")[0]
            ok[idx[np.unique(hit)]] = False
        return ok

    def clear_lines(self, segments: np.ndarray) -> np.ndarray:
        """(N,) bool: whether leaders `segments : (N, 2, 2)` (start, end on the side they name) cross no face
        or tab before their end (the last TOUCH_MM, where a leader meets its side, does not count)."""
        seg = np.asarray(segments, float).reshape(-1, 2, 2)
        p, q = seg[:, 0], seg[:, 1]
        length = np.hypot(*(q - p).T)
        end = q + (p - q) * (TOUCH_MM / np.maximum(length, 1e-12))[:, None]
        ok = length <= TOUCH_MM
        idx = np.flatnonzero(~ok)
        if len(idx):
            hit = self.tree.query(shapely.linestrings(np.stack([p[idx], end[idx]], axis=1)),
                                  predicate="intersects")[0]
            ok[idx] = True
            ok[idx[np.unique(hit)]] = False
        return ok

    def place(self, placer: Placer, req: Request, far: bool = False) -> Label | None:
        """The first free place of `req`'s bare number at its smallest size near one of its `outside` sides
        (at the side's direction, then level), with a leader to that side's midpoint; or None.

        Places just across a side come first, then places around its midpoint (RING_MM), nearest first, then
        around the OFF_MIDDLE points of the side with a leader to that point; a leader that crosses no face
        or tab on its way is preferred over one that does (it never crosses a label); each of these two passes
        tries at most FREE_TRIES places against the labels. `far`: only places around the side's midpoint
        FAR_RING_MM away (where the near ones are all taken)."""
        text, size = req.texts[-1], req.sizes[-1]
        x0, y0, x1, y1 = ink_box(text, size, req.bold)
        a, b = 0.5 * (x1 - x0), 0.5 * (y1 - y0)
        inner = np.asarray(req.regions[0], float).mean(axis=0)
        groups = []  # (kind, side, angle, (M, 2) centres, (2,) anchor), in the order tried when equally near
        for k, side in enumerate(req.outside):
            side = np.asarray(side, float)
            mid = 0.5 * (side[0] + side[1])
            d = side[1] - side[0]
            n = np.array([-d[1], d[0]]) / max(float(np.hypot(*d)), 1e-12)
            n = n if float(n @ (mid - inner)) >= 0.0 else -n
            for angle in dict.fromkeys((side_deg(side), 0.0)):
                if far:
                    groups.append((1, k, angle, far_centres(mid), mid))
                    continue
                groups.append((0, k, angle, outside_centres(side, n, a, b, angle), mid))
                groups.append((1, k, angle, ring_centres(mid, a, b), mid))
                for t in OFF_MIDDLE:  # a leader to a point off the middle may pass where one to it cannot
                    end = side[0] + t * d
                    groups.append((2, k, angle, ring_centres(end, a, b), end))
        if not groups:
            return None
        centres = np.concatenate([g[3] for g in groups])
        anchors = np.concatenate([np.broadcast_to(g[4], g[3].shape) for g in groups])
        angles = np.concatenate([np.full(len(g[3]), g[2]) for g in groups])
        kind = np.concatenate([np.full(len(g[3]), g[0]) for g in groups])
        sides = np.concatenate([np.full(len(g[3]), g[1]) for g in groups])
        dist = np.round(np.hypot(*(centres - anchors).T), 6)
        order = np.lexsort((np.arange(len(centres)), sides, dist, kind))  # nearest first within each kind
        found = self._first_free(placer, centres[order], a, b, angles[order], anchors[order])
        if found is None:
            return None
        c, angle, line = found
        return Label(text, float(c[0]), float(c[1]), float(angle), float(size), req.bold,
                     tuple(map(tuple, line.tolist())))

    def _first_free(self, placer: Placer, centres: np.ndarray, a: float, b: float, angles: np.ndarray,
                    anchors: np.ndarray) -> tuple[np.ndarray, float, np.ndarray] | None:
        """The first of the ordered places (centre, angle, leader) that `holds`, whose leader is clear
        (`clear_lines`) and that is `placer.free`, among the first FREE_TRIES that hold and are clear; else the
        first such among the first FREE_TRIES that hold and are not clear; None when there is none.

        Every test is a pure function of one place, so the places are taken in order in growing batches,
        and in a batch the tests run cheapest first on the places still in question: the label boxes
        (`Placer.boxes_free`), `holds` on the free ones, their leaders (`Placer.leaders_free`), then
        `clear_lines`. The other places are tested only where a count of the places before the answer is
        needed (an answer past FREE_TRIES)."""
        n = len(centres)
        held = np.full(n, -1, np.int8)  # -1: not tested yet
        clear = np.full(n, -1, np.int8)
        lines = np.zeros((n, 2, 2))
        firsts: dict[bool, int] = {}  # clear or not -> the first free place of that kind

        def scan(start: int, step: int, until: bool) -> tuple[int, int]:
            while until not in firsts and start < n:
                idx = np.arange(start, min(start + step, n))
                idx = idx[placer.boxes_free(centres[idx], a, b, angles[idx])]
                ok = self.holds(centres[idx], a, b, angles[idx])
                held[idx] = ok
                idx = idx[ok]
                lines[idx] = leader_lines(centres[idx], a, b, angles[idx], anchors[idx])
                idx = idx[placer.leaders_free(lines[idx])]
                clear[idx] = self.clear_lines(lines[idx])
                for p in idx.tolist():
                    firsts.setdefault(bool(clear[p]), p)
                start, step = start + step, 2 * step
            return start, step

        def rank(p: int, kind: bool) -> int:
            """How many places before p hold and are (not) clear: all of them tested."""
            todo = np.flatnonzero(held[:p] < 0)
            held[todo] = self.holds(centres[todo], a, b, angles[todo])
            todo = np.flatnonzero((held[:p] == 1) & (clear[:p] < 0))
            lines[todo] = leader_lines(centres[todo], a, b, angles[todo], anchors[todo])
            clear[todo] = self.clear_lines(lines[todo])
            return int(np.sum((held[:p] == 1) & (clear[:p] == int(kind))))

        at = (0, 256)
        for strict in (True, False):
            at = scan(*at, strict)
            p = firsts.get(strict)
            if p is not None and (p < FREE_TRIES or rank(p, strict) < FREE_TRIES):
                return centres[p], float(angles[p]), lines[p]
        return None


def side_deg(side: np.ndarray) -> float:
    """Readable direction (degrees, in (-90, 90]) of a side (2, 2) in the y-down page frame."""
    return direction_deg(side[1] - side[0])


def outside_centres(side: np.ndarray, outward: np.ndarray, a: float, b: float, angle_deg: float) -> np.ndarray:
    """(M, 2) centres of a box (half extents a, b at `angle_deg`) just outside `side : (2, 2)` (towards the
    unit `outward` normal), OFFSETS_MM from it and shifted along it by SHIFTS_MM."""
    p, q = np.asarray(side, float)
    mid = 0.5 * (p + q)
    d = (q - p) / max(float(np.hypot(*(q - p))), 1e-12)
    u, v = frame(angle_deg)
    reach = a * abs(float(u @ outward)) + b * abs(float(v @ outward)) + CLEAR_MM
    off, shift = np.meshgrid(np.asarray(OFFSETS_MM) + reach, np.asarray(SHIFTS_MM), indexing="ij")
    return mid + off.reshape(-1, 1) * outward + shift.reshape(-1, 1) * d


def ring_centres(mid: np.ndarray, a: float, b: float) -> np.ndarray:
    """(M, 2) centres around `mid`, RING_MM beyond the box's half diagonal, in RING_STEPS directions each."""
    phi = 2.0 * np.pi * np.arange(RING_STEPS) / RING_STEPS
    ring = np.column_stack([np.cos(phi), np.sin(phi)])
    r0 = float(np.hypot(a, b)) + CLEAR_MM
    radii = np.repeat(r0 + np.asarray(RING_MM), RING_STEPS)
    return np.asarray(mid, float) + radii[:, None] * np.tile(ring, (len(RING_MM), 1))


def far_centres(mid: np.ndarray) -> np.ndarray:
    """(M, 2) centres on circles of FAR_RING_MM about `mid`, FAR_STEP_MM apart along each, nearest first."""
    out = []
    for r in FAR_RING_MM:
        steps = int(np.ceil(2.0 * np.pi * r / FAR_STEP_MM))
        phi = 2.0 * np.pi * np.arange(steps) / steps
        out.append(np.asarray(mid, float) + r * np.column_stack([np.cos(phi), np.sin(phi)]))
    return np.concatenate(out)


def _axes(angles_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) text directions and 'up' vectors in the y-down page frame (as labels.frame)."""
    phi = np.radians(np.asarray(angles_deg, float))
    return np.column_stack([np.cos(phi), -np.sin(phi)]), np.column_stack([-np.sin(phi), -np.cos(phi)])


def leader_lines(centres: np.ndarray, a: float, b: float, angles_deg: np.ndarray,
                 anchors: np.ndarray) -> np.ndarray:
    """(N, 2, 2) leaders from LEADER_GAP_MM outside each box (as labels.leader_line) to its anchor."""
    u, v = _axes(angles_deg)
    d = anchors - centres
    dist = np.hypot(d[:, 0], d[:, 1])
    d = d / np.maximum(dist, 1e-12)[:, None]
    du, dv = np.abs((d * u).sum(axis=1)), np.abs((d * v).sum(axis=1))
    with np.errstate(divide="ignore"):
        t = np.minimum(np.where(du > 1e-12, a / du, np.inf), np.where(dv > 1e-12, b / dv, np.inf))
    start = centres + d * np.minimum(t + LEADER_GAP_MM, dist)[:, None]
    return np.stack([start, anchors], axis=1)
