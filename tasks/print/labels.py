"""Printed labels: their ink boxes (DejaVu Sans glyph outlines) and placement without overlaps.

A label is a single line of text whose ink box (the union of its glyphs' bounding boxes) is centred on
(x, y) in the page frame (mm, y down), turned counter-clockwise by `angle_deg` as seen. Placement works on
requests: texts (preferred first, e.g. `H1 12` then `12`), sizes (largest first, none under the legible
floor `MIN_CAP_MM` of cap height) and convex regions (the home face or tab first, then nearby faces). A
label is placed where its box, grown by `CLEAR_MM`, lies inside a region and keeps `GAP_MM` from every
label placed before; a label that had to leave its home region gets a leader line to its anchor (the edge
or tab it names), which no other label box may touch. A number with no legible room in its patch goes to
the free sheet space beside its edge or tab (free_space.SheetSpace), then farther out, before any size under
the floor; the few numbers of a crowded corner left under it are placed again first (`place`). Everything is
deterministic and bounded in tries, never in seconds: candidates are tried in a fixed order, the first free one
wins, a label tries at most 1 + NEAR_FACES + FAR_FACES faces, and at most HOPELESS_MAX labels of a round
search the free sheet space in vain. `legibility_note` tells the user when numbers end under the floor.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import lru_cache
from itertools import chain
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from nestcraft.tasks.print.obstacles import boxes_hit, cell_key, same_boxes_hit, segment_boxes

if TYPE_CHECKING:
    from collections.abc import Sequence

    from nestcraft.tasks.print.free_space import SheetSpace
    from nestcraft.tasks.print.sheet import SheetPlan

FONT_PATH = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"
BOLD_PATH = "/usr/share/fonts/truetype/dejavu/DejaVuSans-Bold.ttf"
PT_MM = 25.4 / 72.0
MIN_CAP_MM = 2.0  # smallest cap height of any printed number or name (legible at arm's length)
CLEAR_MM = 0.3  # ink box to the lines around it (half a 0.25 mm line plus air)
GAP_MM = 0.35  # between two label boxes, and between a box and another label's leader
LEADER_GAP_MM = 0.2  # a leader starts this far outside its own label's box
NEAR_FACES = 24  # a label that does not fit its home moves to one of its this many nearest faces (legible)
FAR_FACES = 64  # then to one of the next this many faces (nearest first), never to every face of a big patch
PROMOTE_ROUNDS = 6  # placements run again with the labels left under the floor first, at most this often,
PROMOTE_MAX = 64  # and only while at most this many are (a page with more is hopelessly crowded)
HOPELESS_MAX = 64  # numbers of a round with no legible place that search the free sheet space and far faces
SMALL_PT = (7.0, 6.0, 5.0, 4.0)  # last resort, under the floor: sizes tried at home before any overlap


class _Boxes:
    """Glyph ink boxes (x0, y0, x1, y1) in font units, or None for an empty glyph, read on first use: decompiling
    all 6,253 glyphs of a DejaVu face up front cost ~1 s of every command's start-up (sheet.py measures caps at
    import)."""

    def __init__(self, glyf) -> None:
        self._glyf, self._seen = glyf, {}

    def get(self, name: str, default=None):
        if name not in self._seen:
            if name not in self._glyf:
                return default
            g = self._glyf[name]
            self._seen[name] = (g.xMin, g.yMin, g.xMax, g.yMax) if hasattr(g, "xMin") else None
        return self._seen[name]

    def __getitem__(self, name: str):
        if name not in self._glyf:
            raise KeyError(name)
        return self.get(name)


@lru_cache(maxsize=2)
def _font(bold: bool):
    """(cmap, advances, glyph boxes (x0, y0, x1, y1) or None, units per em) of DejaVu Sans (Bold)."""
    from fontTools.ttLib import TTFont

    # From memory: a lazy font reads its file on demand, and an open handle left to the garbage collector warns.
    font = TTFont(io.BytesIO(Path(BOLD_PATH if bold else FONT_PATH).read_bytes()), lazy=True)
    advances = {name: adv for name, (adv, _) in font["hmtx"].metrics.items()}
    return font.getBestCmap(), advances, _Boxes(font["glyf"]), float(font["head"].unitsPerEm)


def cap_em(bold: bool = False) -> float:
    """Cap height per em (the top of `H`): 0.729 for DejaVu Sans."""
    cmap, _, boxes, upm = _font(bold)
    return boxes[cmap[ord("H")]][3] / upm


def cap_mm(size_pt: float, bold: bool = False) -> float:
    """Printed cap height in mm of text at `size_pt`."""
    return cap_em(bold) * size_pt * PT_MM


def floor_pt(bold: bool = False) -> float:
    """The smallest size (a multiple of 0.1 pt) whose cap height reaches MIN_CAP_MM."""
    return float(np.ceil(MIN_CAP_MM / (cap_em(bold) * PT_MM) * 10.0 - 1e-9) / 10.0)


@lru_cache(maxsize=8192)
def ink_box(text: str, size_pt: float, bold: bool = False) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) mm of the glyph ink of `text` from its baseline origin, y up, no kerning (as fpdf2)."""
    cmap, advances, boxes, upm = _font(bold)
    pen, lo_x, lo_y, hi_x, hi_y = 0.0, np.inf, np.inf, -np.inf, -np.inf
    for ch in text:
        name = cmap.get(ord(ch), ".notdef")
        box = boxes.get(name)
        if box is not None:
            lo_x, lo_y = min(lo_x, pen + box[0]), min(lo_y, box[1])
            hi_x, hi_y = max(hi_x, pen + box[2]), max(hi_y, box[3])
        pen += advances[name]
    if not np.isfinite(lo_x):
        return 0.0, 0.0, 0.0, 0.0
    k = size_pt * PT_MM / upm
    return lo_x * k, lo_y * k, hi_x * k, hi_y * k


@lru_cache(maxsize=65536)
def frame(angle_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(u, up): unit vectors of the text direction and of 'up' in the y-down page frame (do not modify)."""
    a = np.radians(angle_deg)
    return np.array([np.cos(a), -np.sin(a)]), np.array([-np.sin(a), -np.cos(a)])


@dataclass(frozen=True)
class Label:
    """A single-line text: ink box centre (x, y) mm, angle counter-clockwise as seen, size in points.

    leader : ((x0, y0), (x1, y1)) line from just outside the box to what the label names, or None.
    """

    text: str
    x: float
    y: float
    angle_deg: float
    size_pt: float
    bold: bool = False
    leader: tuple[tuple[float, float], tuple[float, float]] | None = None

    def origin(self) -> tuple[float, float]:
        """Baseline start (mm, y down) that puts the ink box centre at (x, y)."""
        x0, y0, x1, y1 = ink_box(self.text, self.size_pt, self.bold)
        u, up = frame(self.angle_deg)
        o = np.array([self.x, self.y]) - 0.5 * (x0 + x1) * u - 0.5 * (y0 + y1) * up
        return float(o[0]), float(o[1])

    def corners(self, grow: float = 0.0) -> np.ndarray:
        """(4, 2) corners of the ink box grown by `grow` mm, counter-clockwise as seen."""
        x0, y0, x1, y1 = ink_box(self.text, self.size_pt, self.bold)
        return box_corners(np.array([self.x, self.y]), 0.5 * (x1 - x0) + grow, 0.5 * (y1 - y0) + grow,
                           self.angle_deg)


def box_corners(centre: np.ndarray, a: float, b: float, angle_deg: float) -> np.ndarray:
    """(4, 2) corners of a box of half extents a (along the text) and b (across) about `centre`."""
    u, up = frame(angle_deg)
    return np.array([centre + sx * a * u + sy * b * up for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])


@dataclass
class Request:
    """What a label needs: texts (preferred first), sizes (pt, largest first), angles (degrees, preferred
    first), convex regions ((K, 2) polygons, home first), `prefer` (centre wanted in the home region) and
    `anchor` (what the label names: a leader points there when it moved out of home)."""

    texts: tuple[str, ...]
    sizes: tuple[float, ...]
    angles: tuple[float, ...]
    regions: list[np.ndarray]
    prefer: np.ndarray
    anchor: np.ndarray
    bold: bool = False
    extra_angles: tuple[float, ...] = field(default_factory=tuple)  # also tried outside home
    outside: tuple[np.ndarray, ...] = ()  # (2, 2) sides of home on the patch outline: free sheet space beyond


def _inward(poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edge start points and inward unit normals of a convex polygon (either winding)."""
    nxt = np.roll(poly, -1, axis=0)
    d = nxt - poly
    length = np.hypot(d[:, 0], d[:, 1])
    keep = length > 1e-9
    d, p = d[keep] / length[keep, None], poly[keep]
    area = float(np.sum(poly[:, 0] * nxt[:, 1] - nxt[:, 0] * poly[:, 1]))
    n = np.column_stack([-d[:, 1], d[:, 0]]) * (1.0 if area > 0 else -1.0)
    return p, n


def _clip(poly: list, px: float, py: float, nx: float, ny: float, off: float) -> list:
    """The part of convex `poly` (list of (x, y)) with n . (x - p) >= off."""
    s = [(x - px) * nx + (y - py) * ny - off for x, y in poly]
    out = []
    for i in range(len(poly)):
        j = (i + 1) % len(poly)
        if s[i] >= 0:
            out.append(poly[i])
        if (s[i] >= 0) != (s[j] >= 0):
            t = s[i] / (s[i] - s[j])
            out.append((poly[i][0] + t * (poly[j][0] - poly[i][0]), poly[i][1] + t * (poly[j][1] - poly[i][1])))
    return out


def feasible_centres(region: np.ndarray, a: float, b: float, angle_deg: float, clear: float,
                     edges: list | None = None) -> np.ndarray:
    """(K, 2) convex polygon of the centres where a box (half extents a, b at `angle_deg`) grown by `clear`
    lies inside the convex `region`; empty when none. `edges`: the region's [(px, py, nx, ny)] edge starts and
    inward normals, when known."""
    poly = _feasible_list(region, a, b, angle_deg, clear, edges)
    return np.array(poly) if poly else np.zeros((0, 2))


def _feasible_list(region: np.ndarray, a: float, b: float, angle_deg: float, clear: float,
                   edges: list | None = None) -> list[tuple[float, float]]:
    """`feasible_centres` as a list of (x, y) (empty when none), on Python floats (the same float64
    operations as on numpy scalars, without their cost)."""
    u, up = frame(angle_deg)
    u0, u1, up0, up1 = float(u[0]), float(u[1]), float(up[0]), float(up[1])
    poly = [tuple(q) for q in np.asarray(region, float).tolist()]
    for px, py, nx, ny in edges or _edge_rows(region):
        poly = _clip(poly, px, py, nx, ny, clear + a * abs(nx * u0 + ny * u1) + b * abs(nx * up0 + ny * up1))
        if len(poly) < 3:
            return []
    return poly


def _region_rows(region: np.ndarray) -> tuple[float, list[tuple[float, float, float, float]]]:
    """(`inradius_bound`, `_edge_rows`) of a region, kept per region: the rounds of `place` try the same
    faces again and again."""
    region = np.asarray(region, float)
    return _region_rows_of(region.tobytes(), region.shape)


@lru_cache(maxsize=16384)
def _region_rows_of(data: bytes, shape: tuple[int, ...]) -> tuple[float, list[tuple[float, float, float, float]]]:
    region = np.frombuffer(data, float).reshape(shape)
    return inradius_bound(region), _edge_rows(region)


@lru_cache(maxsize=65536)
def _feasible_of(data: bytes, shape: tuple[int, ...], a: float, b: float, angle_deg: float) -> tuple:
    """`feasible_centres` of a region (by its bytes) at CLEAR_MM as `_fixed_candidates` (None when there are
    none), kept: neighbouring numbers try the same faces at the same sizes and angles."""
    poly = _feasible_list(np.frombuffer(data, float).reshape(shape), a, b, angle_deg, CLEAR_MM,
                          _region_rows_of(data, shape)[1])
    return _fixed_candidates(poly) if poly else None


def _edge_rows(region: np.ndarray) -> list[tuple[float, float, float, float]]:
    """[(px, py, nx, ny)]: `_inward` of a region as rows, the same float64 operations on Python floats (numpy's
    hypot and sum kept: a few-point polygon's setup in numpy cost more than its arithmetic)."""
    pts = np.asarray(region, float).tolist()
    nxt = pts[1:] + pts[:1]
    dx = [q[0] - p[0] for p, q in zip(pts, nxt, strict=True)]
    dy = [q[1] - p[1] for p, q in zip(pts, nxt, strict=True)]
    length = np.hypot(dx, dy).tolist()
    area = float(np.sum([p[0] * q[1] - q[0] * p[1] for p, q in zip(pts, nxt, strict=True)]))
    sign = 1.0 if area > 0 else -1.0
    return [(p[0], p[1], -(y / n) * sign, (x / n) * sign)
            for p, x, y, n in zip(pts, dx, dy, length, strict=True) if n > 1e-9]


def _nearest_in(poly: list[tuple[float, float]], qx: float, qy: float) -> tuple[float, float]:
    """The point of convex `poly` nearest to (qx, qy)."""
    n = len(poly)
    best, best_d, inside, sign = (qx, qy), np.inf, True, 0.0
    for i in range(n):
        (x0, y0), (x1, y1) = poly[i], poly[(i + 1) % n]
        dx, dy = x1 - x0, y1 - y0
        cross = dx * (qy - y0) - dy * (qx - x0)
        if cross != 0.0:
            if sign == 0.0:
                sign = cross
            elif (cross > 0) != (sign > 0):
                inside = False
        t = min(max(((qx - x0) * dx + (qy - y0) * dy) / max(dx * dx + dy * dy, 1e-18), 0.0), 1.0)
        cx, cy = x0 + t * dx, y0 + t * dy
        d = (cx - qx) ** 2 + (cy - qy) ** 2
        if d < best_d:
            best, best_d = (cx, cy), d
    return (qx, qy) if inside else best


def _candidates(poly: np.ndarray, target: np.ndarray) -> list[tuple[float, float]]:
    """Centres to try in a feasible polygon: nearest to target, then its centre, edge midpoints and corners,
    each ordered by distance to target."""
    return _ordered(_fixed_candidates([tuple(p) for p in np.asarray(poly, float).tolist()]), target)


def _fixed_candidates(pts: list[tuple[float, float]]) -> tuple:
    """(corners, [centre, edge midpoints, corners], their (M, 2) array): the candidates of a feasible polygon
    that do not depend on the target."""
    n = len(pts)
    mids = [(0.5 * (pts[i][0] + pts[(i + 1) % n][0]), 0.5 * (pts[i][1] + pts[(i + 1) % n][1])) for i in range(n)]
    centre = (sum(p[0] for p in pts) / n, sum(p[1] for p in pts) / n)
    rest = [centre, *mids, *pts]
    return pts, rest, np.array(rest)


def _ordered(fixed: tuple, target: np.ndarray) -> list[tuple[float, float]]:
    """`_candidates` from `_fixed_candidates`: the point nearest to the target first in the list, then all by
    distance to the target (rounded to 1e-6 mm; ties in list order). The distances are numpy's hypot on
    arrays, elementwise the same float64 as on scalars."""
    pts, rest, arr = fixed
    tx, ty = float(target[0]), float(target[1])
    near = _nearest_in(pts, tx, ty)
    cands = [near, *rest]
    dist = [round(float(np.hypot(near[0] - tx, near[1] - ty)), 6)]
    dist += [round(d, 6) for d in np.hypot(arr[:, 0] - tx, arr[:, 1] - ty).tolist()]
    order = sorted(range(len(cands)), key=lambda i: (dist[i], i))
    return [cands[i] for i in order]


CELL_MM = 8.0  # grid cell of the obstacle index


class Placer:
    """Places label requests one after the other; every placed box and leader is an obstacle for the next.

    Boxes and leaders are kept alike as oriented boxes (centre, unit axes u and v, half extents a and b; a
    leader is a box with b = 0) in a grid of CELL_MM cells, so one separating-axis test serves both.
    """

    def __init__(self) -> None:
        self.items: list[tuple] = []  # (cx, cy, ux, uy, vx, vy, a, b, is_leader)
        self.active: list[bool] = []
        self.grid: dict[tuple[int, int], list[int]] = {}
        self.cell_keys: list[int] = []  # the grid as (obstacles.cell_key, item) rows, for `free_many`
        self.cell_items: list[int] = []
        self.snapshot = None  # obstacles.Snapshot of the items, extended by the items `add`ed since when next used
        self.ranges: list[tuple[int, int, int, int]] = []  # per item, its first and last grid cell in x and y
        self.last_hit = -1  # the item `_hits` found last (tried first: neighbouring tries meet the same one)
        self.reaches: dict[tuple[float, ...], dict[int, tuple]] = {}  # `_box_hits`' per-item terms by box

    def _cells(self, cx: float, cy: float, r: float) -> list[tuple[int, int]]:
        cols = range(math.floor((cy - r) / CELL_MM), math.floor((cy + r) / CELL_MM) + 1)
        return [(i, j) for i in range(math.floor((cx - r) / CELL_MM), math.floor((cx + r) / CELL_MM) + 1)
                for j in cols]

    def _near(self, cx: float, cy: float, r: float, get) -> Iterator:
        """The item lists of the grid cells within `r` of (cx, cy) (`get`: the grid's `get`), the item that hit
        last first when it is in a cell they reach (neighbouring tries meet the same one)."""
        floor = math.floor
        i0, i1 = floor((cx - r) / CELL_MM), floor((cx + r) / CELL_MM)
        j0, j1 = floor((cy - r) / CELL_MM), floor((cy + r) / CELL_MM)
        hint = self.last_hit
        first = []
        if hint >= 0:
            h0, h1, g0, g1 = self.ranges[hint]
            if h0 <= i1 and i0 <= h1 and g0 <= j1 and j0 <= g1:
                first = [[hint]]
        return chain(first, (get((i, j), ()) for i in range(i0, i1 + 1) for j in range(j0, j1 + 1)))

    def _hits(self, c, u, v, a: float, b: float, leader: bool) -> bool:
        """Whether an oriented box comes within GAP_MM of a placed box or leader (a leader: of a box).

        A separating-axis test on the four axes (this box's, then the other's); the terms of this box on
        its own axes are the same for every other box, so they are summed once (in the same order)."""
        cx, cy = float(c[0]), float(c[1])
        ux, uy, vx, vy = float(u[0]), float(u[1]), float(v[0]), float(v[1])
        own_u = a * abs(ux * ux + uy * uy) + b * abs(ux * vx + uy * vy)  # reach of this box along u, v
        own_v = a * abs(vx * ux + vy * uy) + b * abs(vx * vx + vy * vy)
        items, active, get = self.items, self.active, self.grid.get
        ab = a + b
        r = ab + GAP_MM
        seen = set()
        for ks in self._near(cx, cy, r, get):
            for k in ks:
                if k in seen or not active[k]:
                    continue
                seen.add(k)
                ox, oy, oux, ouy, ovx, ovy, oa, ob, other_leader = items[k]
                if leader and other_leader:
                    continue  # leaders may cross each other, never a label
                dx, dy = ox - cx, oy - cy
                if dx * dx + dy * dy >= (ab + oa + ob + GAP_MM) ** 2:
                    continue
                if abs(dx * ux + dy * uy) >= (own_u + oa * abs(ux * oux + uy * ouy)
                                              + ob * abs(ux * ovx + uy * ovy)) + GAP_MM:
                    continue
                if abs(dx * vx + dy * vy) >= (own_v + oa * abs(vx * oux + vy * ouy)
                                              + ob * abs(vx * ovx + vy * ovy)) + GAP_MM:
                    continue
                if abs(dx * oux + dy * ouy) >= (a * abs(oux * ux + ouy * uy) + b * abs(oux * vx + ouy * vy)
                                                + oa * abs(oux * oux + ouy * ouy)
                                                + ob * abs(oux * ovx + ouy * ovy)) + GAP_MM:
                    continue
                if abs(dx * ovx + dy * ovy) >= (a * abs(ovx * ux + ovy * uy) + b * abs(ovx * vx + ovy * vy)
                                                + oa * abs(ovx * oux + ovy * ouy)
                                                + ob * abs(ovx * ovx + ovy * ovy)) + GAP_MM:
                    continue
                self.last_hit = k
                return True
        return False

    def _box_hits(self, u, v, a: float, b: float):
        """`_hits(c, u, v, a, b, leader=False)` as a function of the centre (cx, cy) alone, for the many
        centres `try_region` tries with one box: the right-hand sides of the five tests depend on the item
        and the box, not on the centre, so they are computed once per item (as `_hits` computes them) and kept
        for this box as long as the placer lives (items never change; `active` is read on every call)."""
        ux, uy, vx, vy = float(u[0]), float(u[1]), float(v[0]), float(v[1])
        own_u = a * abs(ux * ux + uy * uy) + b * abs(ux * vx + uy * vy)  # reach of this box along u, v
        own_v = a * abs(vx * ux + vy * uy) + b * abs(vx * vx + vy * vy)
        ab = a + b
        r = ab + GAP_MM
        items, active, get, near_cells = self.items, self.active, self.grid.get, self._near
        near = self.reaches.setdefault((ux, uy, vx, vy, a, b), {})  # item -> (ox, oy, squared reach)
        full: dict[int, tuple] = self.reaches.setdefault((ux, uy, vx, vy, a, b, 1), {})  # item -> axes' terms

        def hits(cx: float, cy: float) -> bool:
            seen = set()
            for ks in near_cells(cx, cy, r, get):
                for k in ks:
                    if k in seen or not active[k]:
                        continue
                    seen.add(k)
                    row = near.get(k)
                    if row is None:
                        ox, oy, _, _, _, _, oa, ob, _ = items[k]
                        row = near[k] = (ox, oy, (ab + oa + ob + GAP_MM) ** 2)
                    dx, dy = row[0] - cx, row[1] - cy
                    if dx * dx + dy * dy >= row[2]:
                        continue
                    terms = full.get(k)
                    if terms is None:
                        _, _, oux, ouy, ovx, ovy, oa, ob, _ = items[k]
                        terms = full[k] = (
                            (own_u + oa * abs(ux * oux + uy * ouy) + ob * abs(ux * ovx + uy * ovy)) + GAP_MM,
                            (own_v + oa * abs(vx * oux + vy * ouy) + ob * abs(vx * ovx + vy * ovy)) + GAP_MM,
                            oux, ouy,
                            (a * abs(oux * ux + ouy * uy) + b * abs(oux * vx + ouy * vy)
                             + oa * abs(oux * oux + ouy * ouy) + ob * abs(oux * ovx + ouy * ovy)) + GAP_MM,
                            ovx, ovy,
                            (a * abs(ovx * ux + ovy * uy) + b * abs(ovx * vx + ovy * vy)
                             + oa * abs(ovx * oux + ovy * ouy) + ob * abs(ovx * ovx + ovy * ovy)) + GAP_MM)
                    r_u, r_v, oux, ouy, r_ou, ovx, ovy, r_ov = terms
                    if abs(dx * ux + dy * uy) >= r_u or abs(dx * vx + dy * vy) >= r_v:
                        continue
                    if abs(dx * oux + dy * ouy) >= r_ou or abs(dx * ovx + dy * ovy) >= r_ov:
                        continue
                    self.last_hit = k
                    return True
            return False

        return hits

    def free(self, c, a: float, b: float, angle_deg: float, leader: np.ndarray | None = None) -> bool:
        """Whether the box (and its `leader`) keeps GAP_MM from every placed box (and leader)."""
        u, v = frame(angle_deg)
        if self._hits(c, u, v, a, b, leader=False):
            return False
        if leader is None:
            return True
        lc, lu, la = _segment_box(leader)
        return not self._hits(lc, lu, np.array([-lu[1], lu[0]]), la, 0.0, leader=True)

    def add(self, label: Label) -> list[int]:
        """Make the label (and its leader) an obstacle; returns their rows (for `remove`)."""
        x0, y0, x1, y1 = ink_box(label.text, label.size_pt, label.bold)
        u, v = frame(label.angle_deg)
        rows = [((label.x, label.y), u, v, 0.5 * (x1 - x0), 0.5 * (y1 - y0), False)]
        if label.leader is not None:
            lc, lu, la = _segment_box(np.asarray(label.leader, float))
            rows.append((lc, lu, np.array([-lu[1], lu[0]]), la, 0.0, True))
        out = []
        for c, u, v, a, b, is_leader in rows:
            k = len(self.items)
            self.items.append((float(c[0]), float(c[1]), float(u[0]), float(u[1]), float(v[0]), float(v[1]),
                               float(a), float(b), is_leader))
            self.active.append(True)
            cells = self._cells(float(c[0]), float(c[1]), a + b)
            self.ranges.append((cells[0][0], cells[-1][0], cells[0][1], cells[-1][1]))
            for cell in cells:
                self.grid.setdefault(cell, []).append(k)
                self.cell_keys.append(cell_key(*cell))
                self.cell_items.append(k)
            out.append(k)
        return out

    def copy(self) -> Placer:
        """An independent placer with the same obstacles."""
        other = Placer()
        other.items, other.active = list(self.items), list(self.active)
        other.grid = {cell: list(ks) for cell, ks in self.grid.items()}
        other.cell_keys, other.cell_items = list(self.cell_keys), list(self.cell_items)
        other.ranges = list(self.ranges)
        return other

    def boxes_free(self, centres: np.ndarray, a: float, b: float, angles: np.ndarray) -> np.ndarray:
        """(N,) bool: `free` of each box (half extents a, b) at `centres : (N, 2)` and `angles : (N,)`
        degrees, its leader left out (obstacles.same_boxes_hit: the same answers, in one batch)."""
        centres = np.asarray(centres, float).reshape(-1, 2)
        listed = np.asarray(angles, float).reshape(-1).tolist()
        index = {angle: k for k, angle in enumerate(dict.fromkeys(listed))}
        which = np.array([index[angle] for angle in listed], np.int64)
        axes = [frame(angle) for angle in index]
        return ~same_boxes_hit(self, centres[:, 0], centres[:, 1], axes, which, a, b, GAP_MM, CELL_MM)

    def leaders_free(self, lines: np.ndarray) -> np.ndarray:
        """(N,) bool: whether each leader `lines : (N, 2, 2)` keeps GAP_MM from every placed box (the leader
        half of `free`, in one batch)."""
        lines = np.asarray(lines, float).reshape(-1, 2, 2)
        c, u, half = segment_boxes(lines)
        return ~boxes_hit(self, c[:, 0], c[:, 1], u[:, 0], u[:, 1], -u[:, 1], u[:, 0], half,
                          np.zeros(len(half)), True, GAP_MM, CELL_MM, first=(lines[:, 1], lines[:, 0]))

    def remove(self, rows: list[int]) -> None:
        for k in rows:
            self.active[k] = False

    def try_region(self, req: Request, region: np.ndarray, target: np.ndarray, angles: tuple[float, ...],
                   leader: bool, sizes: tuple[float, ...] | None = None,
                   texts: tuple[str, ...] | None = None) -> Label | None:
        """The first free label of `req` inside `region` (centres nearest `target` first), or None."""
        texts, sizes = texts or req.texts, sizes or req.sizes
        region = np.asarray(region, float)
        data = region.tobytes()
        room = _region_rows_of(data, region.shape)[0]
        if all(half_side(t, s, req.bold) + CLEAR_MM > room + 1e-9 for t in texts for s in sizes):
            return None  # no box fits: grown by CLEAR_MM, it holds a disc of half its short side
        for text in texts:
            for size in sizes:
                x0, y0, x1, y1 = ink_box(text, size, req.bold)
                a, b = 0.5 * (x1 - x0), 0.5 * (y1 - y0)
                if min(a, b) + CLEAR_MM > room + 1e-9:
                    continue
                for angle in angles:
                    fixed = _feasible_of(data, region.shape, a, b, float(angle))
                    if fixed is None:
                        continue
                    u, v = frame(angle)
                    box_hits = self._box_hits(u, v, a, b)
                    for cx, cy in _ordered(fixed, target):
                        if box_hits(cx, cy):  # `free`, the leader drawn only when needed
                            continue
                        c = np.array((cx, cy))
                        line = leader_line(c, a, b, angle, req.anchor) if leader else None
                        if line is not None:
                            lc, lu, la = _segment_box(line)
                            if self._hits(lc, lu, np.array([-lu[1], lu[0]]), la, 0.0, leader=True):
                                continue
                        return Label(text, float(c[0]), float(c[1]), float(angle), float(size), req.bold,
                                     None if line is None else tuple(map(tuple, line.tolist())))
        return None


def half_side(text: str, size_pt: float, bold: bool = False) -> float:
    """Half the shorter side of the ink box of `text` (mm)."""
    x0, y0, x1, y1 = ink_box(text, size_pt, bold)
    return 0.5 * min(x1 - x0, y1 - y0)


def inradius_bound(region: np.ndarray) -> float:
    """2 * area / perimeter of a convex polygon: no disc of a larger radius fits inside it (the triangles from
    the disc's centre to the sides, each at least the radius high, make up the area). Exact for a triangle."""
    pts = region.tolist()
    area = perimeter = 0.0
    for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1], strict=True):
        area += x0 * y1 - x1 * y0
        perimeter += ((x1 - x0) ** 2 + (y1 - y0) ** 2) ** 0.5
    return abs(area) / perimeter if perimeter > 0.0 else 0.0


def _key(region: np.ndarray) -> bytes:
    region = np.asarray(region, float)
    return _key_of(region.tobytes(), region.shape)


@lru_cache(maxsize=65536)
def _key_of(data: bytes, shape: tuple[int, ...]) -> bytes:
    return np.round(np.frombuffer(data, float).reshape(shape), 4).tobytes()


def readable_angle(angle_deg: float) -> float:
    """The same line direction turned into (-90, 90] so that text along it is never upside down."""
    a = (float(angle_deg) + 180.0) % 360.0 - 180.0  # [-180, 180)
    if a > 90.0:
        a -= 180.0
    elif a <= -90.0:
        a += 180.0
    return a


def direction_deg(d: np.ndarray) -> float:
    """Readable direction (degrees) of the vector `d : (2,)` in the y-down page frame."""
    return readable_angle(np.degrees(np.arctan2(-d[1], d[0])))


def _long_side_deg(poly: np.ndarray) -> float:
    """Readable direction (degrees) of the longest side of a polygon (the first of equally long ones)."""
    poly = np.asarray(poly, float)
    return _long_side_of(poly.tobytes(), poly.shape)


@lru_cache(maxsize=65536)
def _long_side_of(data: bytes, shape: tuple[int, ...]) -> float:
    pts = np.frombuffer(data, float).reshape(shape).tolist()
    best, dx, dy = -1.0, 0.0, 0.0
    for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1], strict=True):
        length = float(np.hypot(x1 - x0, y1 - y0))
        if length > best:
            best, dx, dy = length, x1 - x0, y1 - y0
    return direction_deg(np.array([dx, dy]))


def _segment_box(seg: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre, unit direction and half length of a segment (an oriented box of no width)."""
    d = seg[1] - seg[0]
    length = float(np.hypot(*d))
    return 0.5 * (seg[0] + seg[1]), (d / length if length > 1e-12 else np.array([1.0, 0.0])), 0.5 * length


def leader_line(c: np.ndarray, a: float, b: float, angle_deg: float, anchor: np.ndarray) -> np.ndarray:
    """(2, 2) line from LEADER_GAP_MM outside the box (centre c, half extents a, b) to `anchor`."""
    cx, cy, ax, ay = float(c[0]), float(c[1]), float(anchor[0]), float(anchor[1])
    dx, dy = ax - cx, ay - cy
    dist = (dx * dx + dy * dy) ** 0.5
    if dist < 1e-9:
        return np.array([[ax, ay], [ax, ay]])
    dx, dy = dx / dist, dy / dist
    u, v = frame(angle_deg)
    du, dv = abs(dx * u[0] + dy * u[1]), abs(dx * v[0] + dy * v[1])
    t = min(a / du if du > 1e-12 else np.inf, b / dv if dv > 1e-12 else np.inf)  # centre to the box boundary
    s = min(t + LEADER_GAP_MM, dist)
    return np.array([[cx + dx * s, cy + dy * s], [ax, ay]])


def place(requests: list[Request], placer: Placer | None = None,
          space: SheetSpace | None = None) -> tuple[list[Label], int, int]:
    """Labels for `requests` (same order), how many are under the legible floor and how many overlap.

    1. Every label takes the least room it can at home (bare number, smallest legible size), then, in turn,
       the largest size and the code where they fit in that home (so no label crowds out another's).
    2. The labels left over try their home at the other angles, then the other regions, at the smallest
       legible size with a leader.
    3. Still left over, with `space` (a free_space.SheetSpace of the page): the free sheet space just outside
       one of the request's `outside` sides, at the smallest legible size, with a leader to the side; then
       the next FAR_FACES faces of the patch, nearest first, likewise with a leader; then, where the patch
       has such farther faces, the free sheet space farther from its sides (free_space.FAR_RING_MM).
    4. Still left over: home, then the nearby faces with a leader, then the farther faces without (a
       leader would cross a label), at sizes under the floor (SMALL_PT), counted as `small`. Steps 2 to 4
       keep the homes of the labels left over by step 1 for them.
    5. Still left over: home at the smallest size regardless, counted as `unfit` (nothing is dropped).

    Once HOPELESS_MAX labels of a round found no legible place (reached step 4), the rest of that round skip
    the free sheet space and the farther faces (steps 3 and 4 keep only the home and NEAR_FACES faces): a page
    whose faces are far too small for its numbers costs a bounded number of tries, not one free-space search
    per number (the shipped models have at most a few tens of such numbers per page, never this many).

    Where a few labels (at most PROMOTE_MAX) end under the floor or unfit, steps 2 to 5 run again with those
    labels first (they were hemmed in by labels placed before them), up to PROMOTE_ROUNDS times; the round
    with the fewest unfit, then under the floor, wins (the earliest of equals). A page with more is hopelessly
    crowded for its size: it gets the first round only (bounded work).
    """
    base = placer or Placer()
    home = _place_home(requests, base)
    first: list[int] = []
    best = None
    for _ in range(PROMOTE_ROUNDS + 1):
        out, failed, unfit = _place_round(requests, base.copy(), space, list(home), first)
        if best is None or (unfit, len(failed)) < (best[2], len(best[1])):
            best = (out, failed, unfit)
        if not failed or len(failed) > PROMOTE_MAX or set(failed) <= set(first):
            break
        first = first + [i for i in failed if i not in first]
    out, failed, unfit = best
    for i, lab in enumerate(out):
        if home[i] is None:
            base.add(lab)
    return out, len(failed) - unfit, unfit


def _place_home(requests: list[Request], placer: Placer) -> list[Label | None]:
    """Step 1 of `place`: the labels that fit at home, added to `placer` (None for the others)."""
    out: list[Label | None] = [None] * len(requests)
    rows = {}
    for i, req in enumerate(requests):
        out[i] = placer.try_region(req, req.regions[0], req.prefer, req.angles, leader=False,
                                   sizes=req.sizes[-1:], texts=req.texts[-1:])
        if out[i] is not None:
            rows[i] = placer.add(out[i])
    for i, req in enumerate(requests):
        if out[i] is not None and (len(req.texts) > 1 or len(req.sizes) > 1):
            placer.remove(rows[i])
            out[i] = placer.try_region(req, req.regions[0], req.prefer, req.angles, leader=False) or out[i]
            placer.add(out[i])
    return out


def _place_round(requests: list[Request], placer: Placer, space: SheetSpace | None, out: list[Label | None],
                 first: list[int]) -> tuple[list[Label], list[int], int]:
    """Steps 2 to 5 of `place` on top of step 1's labels `out` (already in `placer`; filled in), the labels
    left over taken `first`, then in request order: the labels, the indices of those under the floor or unfit
    (in the order placed), and how many are unfit. The farther free sheet space is searched, in every round,
    for a number whose patch has farther faces."""
    failed, unfit, hopeless = [], 0, 0
    pending = {_key(req.regions[0]) for req, lab in zip(requests, out, strict=True) if lab is None}
    left = [i for i in first if out[i] is None]
    taken = set(left)
    left += [i for i in range(len(requests)) if out[i] is None and i not in taken]
    for i in left:
        req = requests[i]
        for k, region in enumerate(req.regions[:1 + NEAR_FACES]):
            if k > 0 and _key(region) in pending:  # keep the homes of labels still to place for them
                continue
            angles = req.angles + (req.extra_angles if k == 0 else (0.0, _long_side_deg(region)))
            out[i] = placer.try_region(req, region, req.anchor, angles, leader=True, sizes=req.sizes[-1:],
                                       texts=req.texts[-1:])
            if out[i] is not None:
                break
        search = hopeless < HOPELESS_MAX  # else the page is hopelessly crowded: no search beyond the near faces
        if out[i] is None and search and space is not None and req.outside:
            out[i] = space.place(placer, req)
        farther = req.regions[1 + NEAR_FACES:1 + NEAR_FACES + FAR_FACES] if search else []
        for region in farther if out[i] is None else ():  # farther faces, nearest first, with a leader
            if _key(region) not in pending:
                out[i] = placer.try_region(req, region, req.anchor, (0.0, _long_side_deg(region)), leader=True,
                                           sizes=req.sizes[-1:], texts=req.texts[-1:])
                if out[i] is not None:
                    break
        if out[i] is None and farther and search and space is not None and req.outside:
            out[i] = space.place(placer, req, far=True)
        if out[i] is None:
            hopeless += 1
            out[i] = placer.try_region(req, req.regions[0], req.prefer, req.angles + req.extra_angles,
                                       leader=False, sizes=SMALL_PT, texts=req.texts[-1:])
        for leader in (True, False):  # faces under the floor, nearby with a leader, else farther without
            near = req.regions[1:1 + NEAR_FACES + (0 if leader or not search else FAR_FACES)]
            for region in near if out[i] is None else ():
                if _key(region) in pending:
                    continue
                out[i] = placer.try_region(req, region, req.anchor, (0.0, _long_side_deg(region)), leader=leader,
                                           sizes=SMALL_PT, texts=req.texts[-1:])
                if out[i] is not None:
                    break
        if out[i] is None:
            unfit += 1
            out[i] = Label(req.texts[-1], float(req.prefer[0]), float(req.prefer[1]), float(req.angles[0]),
                           SMALL_PT[-1], req.bold)
        if out[i].size_pt < req.sizes[-1]:
            failed.append(i)
        placer.add(out[i])
    return out, failed, unfit



def legibility_note(plans: Sequence[SheetPlan], size_mm: float | None) -> str | None:
    """One line for the user when edge numbers of the sheet `plans` are printed under MIN_CAP_MM, else None: how
    many, and the model size at which the smallest of them would reach the floor: size * MIN_CAP_MM / smallest
    cap, rounded up to 5 mm (faces, free space and caps all scale with the model). That is a least size: the
    `unfit` labels found no place even at the smallest size, so they may need more."""
    caps = [cap_mm(lab.size_pt, lab.bold) for plan in plans for lab in plan.numbers]
    under = [c for c in caps if c < MIN_CAP_MM - 1e-9]
    if not under:
        return None
    line = f"{len(under)} of {len(caps)} edge numbers are under {MIN_CAP_MM:g} mm cap height"
    if size_mm is None:
        return f"{line} (smallest {min(under):.2f} mm)"
    least = float(np.ceil(size_mm * MIN_CAP_MM / min(under) / 5.0 - 1e-9) * 5.0)
    unfit = sum(plan.unfit for plan in plans)
    more = f"; {unfit} found no free place even at {min(under):.2f} mm, so more may be needed" if unfit else ""
    return (f"{line} at {size_mm:g} mm (smallest {min(under):.2f} mm); print at --size-mm {least:g} or larger "
            f"for legible numbers{more}")
