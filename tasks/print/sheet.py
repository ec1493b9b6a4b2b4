"""What is drawn on one layout page, shared by the PDF and SVG writers: lines by kind and placed labels.

Everything is in the front frame of the page (mm, origin top-left, y down). Mountain and valley are as
seen from the front, i.e. from the outside of the model; a glue tab's hinge folds into the model, so it
is a mountain from the front. The back of a sheet shows the same plan mirrored (x' = width - x), where
mountain and valley swap.

Labels are short and legible: every number is its piece's code and the edge number (`H1 12`, or just
`12` where the code does not fit), at least `labels.MIN_CAP_MM` high, placed by `labels.place` inside its
face along the cut edge or on its tab (parallel to the edge, turned into (-90, 90] degrees so it is never
upside down), elsewhere in the piece with a leader line when it does not fit there, or else in the free
sheet space next to its edge or tab (tasks/print/free_space.py) with a leader to that side, never over
another label or a line. The patches of a split piece carry the numbers of the edges between them on both sides:
the tab in one patch, the edge in the other. Each front names its patch: code and piece name.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.prepared import prep

from nestcraft.net import Net, Piece
from nestcraft.netcheck import base_side, edge_copies_2d, mesh_edges, split_groups
from nestcraft.tasks.print import labels as placement
from nestcraft.tasks.print.codes import PieceCode, piece_codes
from nestcraft.tasks.print.free_space import SheetSpace
from nestcraft.tasks.print.labels import (
    CLEAR_MM,
    FONT_PATH,
    PT_MM,
    Label,
    Request,
    box_corners,
    cap_em,
    direction_deg,
    floor_pt,
    ink_box,
    place,
    readable_angle,
)
from nestcraft.tasks.print.paper import PageFrame
from nestcraft.tolerances import TOL, Tolerances

__all__ = ["CAP_EM", "FONT_PATH", "PT_MM", "Label", "SheetPlan", "edge_label", "mirrored", "polylines",
           "sheet_plan", "text_width_mm"]

CAP_EM = cap_em()  # DejaVu Sans cap height per em (0.729)
NUMBER_PT = (10.0, 8.8, floor_pt())  # sizes tried for edge and tab numbers, largest first (floor: 2 mm caps)
NAME_PT = (14.0, 12.0, 10.0, 8.8, floor_pt(bold=True))  # sizes tried for the names on the fronts
ANCHOR_MM = 1.0  # a leader ends this far inside the face from the cut edge it names
ROTATES_TO = str.maketrans("0123456789", "01xxxx9x86")  # digits read upside down ("x": not a digit)


@dataclass(frozen=True)
class SheetPlan:
    """The drawing of one layout page in the front frame.

    faces : per piece on the page, (piece index, (F, 3, 2) float64 triangles).
    tabs : (P, 2) float64 tab outlines.
    cut, mountain, valley, flat : (N, 2, 2) float64 segments; mountain/valley as seen from the front,
        flat = folds under TOL.flat_fold_deg.
    names : patch names on the front; numbers : edge and tab numbers (drawn on the back, mirrored), a
        number that had to move carries its leader line.
    small : numbers set under the legible floor (MIN_CAP_MM), the only way they fitted without overlap.
    unfit : labels that found no free place even then (set at their smallest size at home all the same).
    """

    page: int
    width: float
    height: float
    piece_names: tuple[str, ...]
    faces: tuple[tuple[int, np.ndarray], ...]
    tabs: tuple[np.ndarray, ...]
    cut: np.ndarray
    mountain: np.ndarray
    valley: np.ndarray
    flat: np.ndarray
    names: tuple[Label, ...]
    numbers: tuple[Label, ...]
    small: int = 0
    unfit: int = 0
    codes: dict[str, PieceCode] | None = None  # net piece name -> printed code, for the whole net

    @property
    def leaders(self) -> np.ndarray:
        """(N, 2, 2) leader lines of the numbers that moved away from their edge or tab."""
        return np.asarray([lab.leader for lab in self.numbers if lab.leader is not None], float).reshape(-1, 2, 2)


def text_width_mm(text: str, size_pt: float = 1.0, bold: bool = False) -> float:
    """Width of the ink of `text` in DejaVu Sans at `size_pt`, in mm."""
    x0, _, x1, _ = ink_box(text, size_pt, bold)
    return x1 - x0


def mirrored(label: Label, width: float, height: float | None = None) -> Label:
    """The label as printed on the back of a long-edge duplex sheet, still readable: centre x' = width - x
    on a portrait sheet, y' = height - y on a landscape one (`height` given and smaller than `width`)."""
    if height is not None and height < width:
        leader = None if label.leader is None else tuple((x, height - y) for x, y in label.leader)
        return Label(label.text, label.x, height - label.y, readable_angle(-label.angle_deg), label.size_pt,
                     label.bold, leader)
    leader = None if label.leader is None else tuple((width - x, y) for x, y in label.leader)
    return Label(label.text, width - label.x, label.y, readable_angle(-label.angle_deg), label.size_pt,
                 label.bold, leader)


def mark_number(label: str) -> str:
    """A trailing dot on numbers that read as another number upside down ("6." vs "9."; "18." vs "81.")."""
    if not label.isdigit():
        return label
    turned = label[::-1].translate(ROTATES_TO)
    ambiguous = "x" not in turned and turned != label and not (len(turned) > 1 and turned[0] == "0")
    return label + "." if ambiguous else label


def number_texts(code: str, label: str) -> tuple[str, str]:
    """(coded, bare) text of an edge number: `H1 12` and `12`."""
    number = mark_number(str(label))
    return (f"{code} {number}" if code else number), number


def _direction_deg(p: np.ndarray, q: np.ndarray) -> float:
    return direction_deg(np.asarray(q) - np.asarray(p))


def edge_label(tri: np.ndarray, k: int, texts: tuple[str, ...], sizes: tuple[float, ...] = NUMBER_PT) -> Label:
    """A number inside triangle `tri : (3, 2)` along its side k -> k+1, as large as fits (alone)."""
    labels, _, _ = place([_edge_request(tri, k, texts, [], sizes)])
    return labels[0]


def _edge_request(tri: np.ndarray, k: int, texts: tuple[str, ...], near: list[np.ndarray],
                  sizes: tuple[float, ...] = NUMBER_PT) -> Request:
    p, q, apex = tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]
    mid = 0.5 * (p + q)
    height = abs(float(np.cross((q - p) / np.linalg.norm(q - p), apex - p)))
    anchor = mid + (apex - mid) * min(0.3, ANCHOR_MM / max(height, 1e-9))
    return Request(texts, sizes, (_direction_deg(p, q),), [tri, *near], mid, anchor,
                   extra_angles=(0.0, _direction_deg(q, apex), _direction_deg(apex, p)),
                   outside=(tri[[k, (k + 1) % 3]],))


def _tab_request(poly: np.ndarray, base: np.ndarray, texts: tuple[str, ...], near: list[np.ndarray],
                 base_side: int = -1) -> Request:
    """A tab number: on the tab, else a nearby face, else outside the tab's free sides (the side across from
    the hinge first)."""
    centre = poly.mean(axis=0)
    hinge = near[0]
    sides = tuple(_direction_deg(hinge[j], hinge[(j + 1) % 3]) for j in range(3))
    free = [poly[[j, (j + 1) % len(poly)]] for j in range(len(poly)) if j != base_side]
    free = [f for f in free if np.linalg.norm(f[1] - f[0]) > 1e-9]
    line = base[1] - base[0]
    normal = np.array([-line[1], line[0]]) / max(float(np.linalg.norm(line)), 1e-12)
    free.sort(key=lambda f: -abs(float((0.5 * (f[0] + f[1]) - base[0]) @ normal)))  # stable: farthest first
    return Request(texts, NUMBER_PT, (_direction_deg(base[0], base[1]),), [poly, *near], centre, centre,
                   extra_angles=(0.0, *sides), outside=tuple(free))


def _near_faces(f2: np.ndarray, point: np.ndarray, skip: int) -> list[np.ndarray]:
    """The triangles of the patch but `skip`, nearest to `point` first: as many as placement ever tries
    (labels.NEAR_FACES + labels.FAR_FACES: a big patch's other faces are never reached)."""
    d = np.linalg.norm(f2.mean(axis=1) - point, axis=1)
    order = np.argsort(d, kind="stable")[:placement.NEAR_FACES + placement.FAR_FACES + 1].tolist()
    return [f2[i] for i in order if i != skip][:placement.NEAR_FACES + placement.FAR_FACES]


def name_label(piece: Piece, texts: tuple[str, ...] | None = None) -> tuple[Label, bool]:
    """The patch's name on its front, inside its faces (never over a cut line), as large as fits.

    Returns the label and whether it fitted (else it sits at the smallest size in the roomiest face).
    """
    tri = np.asarray(piece.faces_2d, float)
    texts = texts or (piece.name,)
    side = np.linalg.norm(tri[:, [1, 2, 0]] - tri[:, [2, 0, 1]], axis=2)  # side opposite each corner
    area = 0.5 * np.abs(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
    r = 2 * area / np.maximum(side.sum(axis=1), 1e-12)
    centres = (side[:, :, None] * tri).sum(axis=1) / np.maximum(side.sum(axis=1), 1e-12)[:, None]
    order = np.argsort(-r, kind="stable")[:40]
    room = prep(shapely.union_all([shapely.Polygon(t) for t in tri]).buffer(-CLEAR_MM))
    rect = shapely.minimum_rotated_rectangle(shapely.MultiPoint(tri.reshape(-1, 2)))
    ring = np.asarray(rect.exterior.coords)[:3] if rect.geom_type == "Polygon" else np.zeros((3, 2))
    first, second = ring[1] - ring[0], ring[2] - ring[1]
    long_side = first if np.linalg.norm(first) >= np.linalg.norm(second) else second
    angles = (0.0, readable_angle(np.degrees(np.arctan2(-long_side[1], long_side[0]))))
    for text in texts:
        for size in NAME_PT:
            x0, y0, x1, y1 = ink_box(text, size, True)
            for angle in angles:
                for f in order:
                    c = centres[f]
                    if room.contains(shapely.Polygon(box_corners(c, 0.5 * (x1 - x0), 0.5 * (y1 - y0), angle))):
                        return Label(text, float(c[0]), float(c[1]), float(angle), float(size), True), True
    found = _name_anywhere(room, tri, texts[-1])
    if found is not None:
        return found, True
    c = centres[order[0]]
    return Label(texts[-1], float(c[0]), float(c[1]), 0.0, NAME_PT[-1], True), False


NAME_GRID_MM = 0.5  # spacing of the centres tried for a name that fits no face's incentre
NAME_TURNS = 12  # and the directions tried there (every 15 degrees)


def _name_anywhere(room, tri: np.ndarray, text: str) -> Label | None:
    """The short name at its smallest legible size anywhere inside the patch (`room`: its faces less the
    clearance), centres on a NAME_GRID_MM grid over the patch and NAME_TURNS directions, nearest to the
    patch's centre first; None when it fits nowhere."""
    size = NAME_PT[-1]
    x0, y0, x1, y1 = ink_box(text, size, True)
    a, b = 0.5 * (x1 - x0), 0.5 * (y1 - y0)
    lo, hi = tri.reshape(-1, 2).min(axis=0), tri.reshape(-1, 2).max(axis=0)
    xs = np.arange(lo[0] + b, hi[0] - b + 1e-9, NAME_GRID_MM)
    ys = np.arange(lo[1] + b, hi[1] - b + 1e-9, NAME_GRID_MM)
    if len(xs) == 0 or len(ys) == 0:
        return None
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    grid = grid[shapely.contains_xy(room.context, grid[:, 0], grid[:, 1])]
    centre = tri.reshape(-1, 2).mean(axis=0)
    grid = grid[np.lexsort((np.arange(len(grid)), np.round(np.linalg.norm(grid - centre, axis=1), 6)))]
    for angle in (readable_angle(180.0 * k / NAME_TURNS) for k in range(NAME_TURNS)):
        boxes = shapely.polygons(np.array([box_corners(c, a, b, angle) for c in grid])) if len(grid) else []
        inside = np.flatnonzero(shapely.contains(room.context, boxes)) if len(grid) else []
        if len(inside):
            c = grid[inside[0]]
            return Label(text, float(c[0]), float(c[1]), float(angle), float(size), True)
    return None


def polylines(segments: np.ndarray, digits: int = 4) -> list[np.ndarray]:
    """Chain `segments : (N, 2, 2)` that share endpoints (rounded to `digits` mm decimals) into polylines.

    Fewer pen lifts for plotters and unbroken dash patterns; deterministic (segment order decides).
    Returns (K, 2) float64 arrays; a closed loop repeats its first point.
    """
    segments = np.asarray(segments, float).reshape(-1, 2, 2)
    keys = [tuple(np.round(p, digits)) for p in segments.reshape(-1, 2)]
    touching: dict[tuple, list[int]] = {}
    for j, key in enumerate(keys):  # j = 2 * segment + end
        touching.setdefault(key, []).append(j)
    used = np.zeros(len(segments), bool)

    def walk(j_end: int) -> list[int]:
        chain = []
        while True:
            nxt = next((j for j in touching[keys[j_end]] if not used[j // 2]), None)
            if nxt is None:
                return chain
            used[nxt // 2] = True
            j_end = nxt ^ 1  # the other end of that segment
            chain.append(j_end)

    out = []
    for i in range(len(segments)):
        if used[i]:
            continue
        used[i] = True
        ahead = walk(2 * i + 1)
        behind = walk(2 * i)
        ends = behind[::-1] + [2 * i, 2 * i + 1] + ahead
        out.append(segments.reshape(-1, 2)[ends])
    return out


def _segments(items: list) -> np.ndarray:
    return np.asarray(items, float).reshape(-1, 2, 2)


def piece_drawing(piece: Piece, tol: Tolerances = TOL, code: str = "",
                  group_labels: dict[tuple[int, int], str] | None = None) -> dict:
    """Lines by kind and label requests of one piece or patch (see SheetPlan); tolerates incomplete nets.

    group_labels : cut edge (sorted pair) -> tab label over all patches of a split piece, so that an edge
        whose tab is in another patch is numbered too.
    """
    f3 = np.asarray(piece.faces_3d, np.int64)
    f2 = np.asarray(piece.faces_2d, float)
    edges = mesh_edges(f3)
    copies = edge_copies_2d(piece, edges)
    index = {(int(a), int(b)): i for i, (a, b) in enumerate(edges.pairs)}
    cuts = {tuple(sorted((int(a), int(b)))) for a, b in np.asarray(piece.cuts, np.int64).reshape(-1, 2)}
    folds = {tuple(sorted((int(f.edge[0]), int(f.edge[1])))): f for f in piece.folds}
    out = {"cut": [], "mountain": [], "valley": [], "flat": [], "requests": []}
    labels = dict(group_labels or {})
    tab_of = {}
    for t in piece.tabs:
        e = tuple(sorted((int(t.edge[0]), int(t.edge[1]))))
        labels.setdefault(e, t.label)
        poly = np.asarray(t.polygon, float)
        i = index.get(e)
        side, base = -1, -1
        if i is not None:
            for s in range(int(min(edges.counts[i], 2))):
                base = base_side(poly, copies[i, s], tol.edge_length_mm)
                if base >= 0:
                    side = s
                    break
        tab_of[e] = side
        nxt = np.roll(poly, -1, axis=0)
        for j in range(len(poly)):
            if j != base and np.linalg.norm(nxt[j] - poly[j]) > 0:
                out["cut"].append((poly[j], nxt[j]))
        if side >= 0:
            hinge = copies[i, side]
            out["mountain"].append(tuple(hinge))
            face = int(edges.faces[i, side])
            near = [f2[face], *_near_faces(f2, poly.mean(axis=0), face)]
            out["requests"].append(_tab_request(poly, hinge, number_texts(code, t.label), near, base))
    for i, pair in enumerate(edges.pairs):
        e = (int(pair[0]), int(pair[1]))
        if e in cuts:
            for s in range(2):
                f = edges.faces[i, s]
                if f < 0 or tab_of.get(e, -1) == s:
                    continue
                out["cut"].append(tuple(copies[i, s]))
                if e in labels:
                    k = int(edges.corners[i, s])
                    near = _near_faces(f2, 0.5 * (f2[f, k] + f2[f, (k + 1) % 3]), int(f))
                    out["requests"].append(_edge_request(f2[f], k, number_texts(code, labels[e]), near))
        elif edges.counts[i] == 2:
            fold = folds.get(e)
            flat = fold is None or abs(float(fold.angle_deg)) < tol.flat_fold_deg
            kind = "flat" if flat else ("mountain" if fold.kind == "mountain" else "valley")
            out[kind].append(tuple(copies[i, 0]))
    return out


def _group_labels(net: Net) -> dict[str, dict[tuple[int, int], str]]:
    """Net piece name -> cut edge -> tab label over its split piece's patches (empty for whole pieces)."""
    out: dict[str, dict[tuple[int, int], str]] = {}
    for group in split_groups(net.pieces):
        labels = {tuple(sorted((int(t.edge[0]), int(t.edge[1])))): t.label for p in group for t in p.tabs}
        for p in group:
            out[p.name] = labels if len(group) > 1 else {}
    return out


def name_texts(pc: PieceCode) -> tuple[str, str]:
    """(full, short) front name of a patch: `H1.2 head/top` and `H1.2`."""
    return f"{pc.tag} {pc.piece}", pc.tag


def sheet_plan(net: Net, page: int, tol: Tolerances = TOL, labels: bool = True) -> SheetPlan:
    """The drawing of layout page `page` of `net`, planned from the net as saved (`Net.as_saved`): a label's
    place is decided by exact comparisons, so a plan from the unrounded net could differ from the file's.
    `labels=False`: the lines, faces and tabs only (no numbers or names placed: the costly part), for
    drawings that show no text."""
    return sheet_plans(net, [page], tol, labels)[0]


def sheet_plans(net: Net, pages: Sequence[int] | None = None, tol: Tolerances = TOL,
                labels: bool = True) -> list[SheetPlan]:
    """`sheet_plan` of each of `pages` (default: all), the net rounded as saved and its piece codes and
    split-group labels found once for all of them."""
    net = net.as_saved()
    codes = piece_codes(net.pieces)
    groups = _group_labels(net)
    return [_plan(net, k, tol, codes, groups, labels)
            for k in (range(len(net.pages)) if pages is None else pages)]


def _plan(net: Net, page: int, tol: Tolerances, codes: dict, groups: dict, labels: bool = True) -> SheetPlan:
    """The plan of one page of a net already as saved."""
    w, h = net.pages[page]
    on_page = [(k, p) for k, p in enumerate(net.pieces) if int(p.page) == page]
    parts = [piece_drawing(p, tol, codes[p.name].code, groups.get(p.name)) for _, p in on_page]
    numbers, small, unfit, names = [], 0, 0, []
    if labels:
        rect = net.usable(page) or PageFrame("", float(w), float(h), float(net.margin_mm)).usable
        space = SheetSpace([t for _, p in on_page for t in np.asarray(p.faces_2d, float)]
                           + [np.asarray(t.polygon, float) for _, p in on_page for t in p.tabs], rect)
        numbers, small, unfit = place([r for d in parts for r in d["requests"]], space=space)
        names = [name_label(p, name_texts(codes[p.name])) for _, p in on_page]
    return SheetPlan(
        page=page, width=float(w), height=float(h),
        piece_names=tuple(p.name for _, p in on_page),
        faces=tuple((k, np.asarray(p.faces_2d, float)) for k, p in on_page),
        tabs=tuple(np.asarray(t.polygon, float) for _, p in on_page for t in p.tabs),
        cut=_segments([s for d in parts for s in d["cut"]]),
        mountain=_segments([s for d in parts for s in d["mountain"]]),
        valley=_segments([s for d in parts for s in d["valley"]]),
        flat=_segments([s for d in parts for s in d["flat"]]),
        names=tuple(lab for lab, _ in names),
        numbers=tuple(numbers),
        small=small,
        unfit=unfit + sum(not ok for _, ok in names),
        codes=codes,
    )
