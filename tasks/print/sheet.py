"""What is drawn on one layout page, shared by the PDF and SVG writers: lines by kind and placed labels.

Everything is in the front frame of the page (mm, origin top-left, y down). Mountain and valley are as
seen from the front, i.e. from the outside of the model; a glue tab's hinge folds into the model, so it
is a mountain from the front. The back of a sheet shows the same plan mirrored (x' = width - x), where
mountain and valley swap.

Labels are placed to be readable: edge numbers sit inside the face along their cut edge, tab numbers on
their tab, each rotated parallel to the edge into (-90, 90] degrees so text is never upside down, and
sized from the DejaVu Sans metrics to fit the triangle or tab.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from nestcraft.net import Net, Piece
from nestcraft.netcheck import base_side, edge_copies_2d, mesh_edges
from nestcraft.tolerances import TOL, Tolerances

FONT_PATH = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"
PT_MM = 25.4 / 72.0
CAP_EM = 0.73  # DejaVu Sans height of digits and capitals, per em: the baseline sits half of it below centre
BOX_EM = 0.85  # label box height per em used for fitting (caps plus a little descender)
NUMBER_PT = (3.0, 7.0)  # smallest and largest size of edge and tab numbers
NAME_PT = (4.0, 11.0)  # smallest and largest size of a piece name on the front
EDGE_GAP_MM = 0.6  # space between a cut edge and its number
ROTATES_TO = str.maketrans("0123456789", "01xxxx9x86")  # digits read upside down ("x": not a digit)


@dataclass(frozen=True)
class Label:
    """A centred single-line text: centre (x, y) mm, angle counter-clockwise as seen, size in points."""

    text: str
    x: float
    y: float
    angle_deg: float
    size_pt: float


@dataclass(frozen=True)
class SheetPlan:
    """The drawing of one layout page in the front frame.

    faces : per piece on the page, (piece index, (F, 3, 2) float64 triangles).
    tabs : (P, 2) float64 tab outlines.
    cut, mountain, valley, flat : (N, 2, 2) float64 segments; mountain/valley as seen from the front,
        flat = folds under TOL.flat_fold_deg.
    names : piece names on the front; numbers : edge and tab numbers (drawn on the back, mirrored).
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


@lru_cache(maxsize=1)
def _measurer():
    from fpdf import FPDF

    pdf = FPDF(unit="mm")
    pdf.add_font("DejaVu", fname=FONT_PATH)
    pdf.set_font("DejaVu", size=10)
    return pdf


@lru_cache(maxsize=4096)
def text_width_mm(text: str, size_pt: float = 1.0) -> float:
    """Advance width of `text` in DejaVu Sans at `size_pt`, in mm."""
    return _measurer().get_string_width(text) * size_pt / 10.0


def readable_angle(angle_deg: float) -> float:
    """The same line direction turned into (-90, 90] so that text along it is never upside down."""
    a = (float(angle_deg) + 180.0) % 360.0 - 180.0  # [-180, 180)
    if a > 90.0:
        a -= 180.0
    elif a <= -90.0:
        a += 180.0
    return a


def mirrored(label: Label, width: float) -> Label:
    """The label as printed on the back of a long-edge duplex sheet: centre x' = width - x, still readable."""
    return Label(label.text, width - label.x, label.y, readable_angle(-label.angle_deg), label.size_pt)


def mark_number(label: str) -> str:
    """A trailing dot on numbers that read as another number upside down ("6." vs "9."; "18." vs "81.")."""
    if not label.isdigit():
        return label
    turned = label[::-1].translate(ROTATES_TO)
    ambiguous = "x" not in turned and turned != label and not (len(turned) > 1 and turned[0] == "0")
    return label + "." if ambiguous else label


def number_texts(piece_name: str, label: str) -> tuple[str, str]:
    """(full, short) text of an edge number: prefixed with the piece name, and the bare number."""
    number = mark_number(str(label))
    return (number if not piece_name else f"{piece_name} {number}"), number


def _fit(candidates: tuple[str, str], limit, lo: float, hi: float) -> tuple[str, float]:
    """The first text whose largest fitting size `limit(k_w, k_h)` reaches `lo`, clamped to [lo, hi]."""
    k_h = BOX_EM * PT_MM
    for text in candidates:
        size = limit(text_width_mm(text), k_h)
        if size >= lo:
            return text, min(size, hi)
    return candidates[-1], lo


def edge_label(tri: np.ndarray, k: int, texts: tuple[str, str]) -> Label:
    """A number inside triangle `tri : (3, 2)` along its side k -> k+1, as large as fits."""
    p, q, apex = tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]
    length = float(np.linalg.norm(q - p))
    d = (q - p) / length
    height = abs(float(np.cross(d, apex - p)))
    g = min(EDGE_GAP_MM, 0.25 * height)

    def limit(k_w, k_h):  # box of width k_w s and height k_h s at distance g: width at its top must fit
        return length * (1 - g / height) / (k_w + length * k_h / height)

    text, size = _fit(texts, limit, *NUMBER_PT)
    mid = 0.5 * (p + q)
    t_c = g + 0.5 * BOX_EM * PT_MM * size
    centre = mid + (apex - mid) * (t_c / height)  # the median bisects every cross-section
    return Label(text, float(centre[0]), float(centre[1]), readable_angle(np.degrees(np.arctan2(-d[1], d[0]))),
                 float(size))


def tab_label(poly: np.ndarray, base: np.ndarray, texts: tuple[str, str]) -> Label:
    """A number on a tab `poly : (P, 2)` hinged on `base : (2, 2)`, centred at half height."""
    p, q = base
    length = float(np.linalg.norm(q - p))
    d = (q - p) / length
    n = np.array([-d[1], d[0]])
    rel = poly - p
    up = rel @ n
    if np.abs(up).max() > 0 and up[np.argmax(np.abs(up))] < 0:
        n, up = -n, -up
    h = float(up.max())
    along = rel @ d
    top = along[up >= h * (1 - 1e-6)]
    t0, t1 = float(top.min()), float(top.max())
    shrink = t1 - t0 - length  # width change from base to top (<= 0 for a tapered tab)

    def limit(k_w, k_h):
        return min((length + shrink / 2) / max(k_w - shrink * k_h / (2 * h), 1e-12), 0.7 * h / k_h)

    text, size = _fit(texts, limit, *NUMBER_PT)
    centre = p + d * (0.5 * (t0 + t1 + length) / 2) + n * (h / 2)
    return Label(text, float(centre[0]), float(centre[1]), readable_angle(np.degrees(np.arctan2(-d[1], d[0]))),
                 float(size))


def name_label(piece: Piece) -> Label:
    """The piece name, level, in the face with the largest inscribed circle."""
    tri = np.asarray(piece.faces_2d, float)
    side = np.linalg.norm(tri[:, [1, 2, 0]] - tri[:, [2, 0, 1]], axis=2)  # side opposite each corner
    area = 0.5 * np.abs(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
    r = 2 * area / side.sum(axis=1)
    f = int(np.argmax(r))
    centre = (side[f, :, None] * tri[f]).sum(axis=0) / side[f].sum()
    text, size = _fit((piece.name,), lambda k_w, k_h: 2 * r[f] / np.hypot(k_w, k_h), *NAME_PT)
    return Label(text, float(centre[0]), float(centre[1]), 0.0, float(size))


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


def piece_drawing(piece: Piece, tol: Tolerances = TOL) -> dict:
    """Lines by kind and labels of one piece (see SheetPlan); tolerates incomplete nets."""
    f3 = np.asarray(piece.faces_3d, np.int64)
    f2 = np.asarray(piece.faces_2d, float)
    edges = mesh_edges(f3)
    copies = edge_copies_2d(piece, edges)
    index = {(int(a), int(b)): i for i, (a, b) in enumerate(edges.pairs)}
    cuts = {tuple(sorted((int(a), int(b)))) for a, b in np.asarray(piece.cuts, np.int64).reshape(-1, 2)}
    folds = {tuple(sorted((int(f.edge[0]), int(f.edge[1])))): f for f in piece.folds}
    out = {"cut": [], "mountain": [], "valley": [], "flat": [], "numbers": []}
    tab_of, tab_by_edge = {}, {}
    for t in piece.tabs:
        e = tuple(sorted((int(t.edge[0]), int(t.edge[1]))))
        poly = np.asarray(t.polygon, float)
        i = index.get(e)
        side, base = -1, -1
        if i is not None and edges.counts[i] == 2:
            for s in range(2):
                base = base_side(poly, copies[i, s], tol.edge_length_mm)
                if base >= 0:
                    side = s
                    break
        tab_of[e], tab_by_edge[e] = side, t
        nxt = np.roll(poly, -1, axis=0)
        for j in range(len(poly)):
            if j != base and np.linalg.norm(nxt[j] - poly[j]) > 0:
                out["cut"].append((poly[j], nxt[j]))
        texts = number_texts(piece.name, t.label)
        if side >= 0:
            out["mountain"].append(tuple(copies[i, side]))
            out["numbers"].append(tab_label(poly, copies[i, side], texts))
    for i, pair in enumerate(edges.pairs):
        e = (int(pair[0]), int(pair[1]))
        if e in cuts:
            for s in range(2):
                f = edges.faces[i, s]
                if f < 0 or tab_of.get(e, -1) == s:
                    continue
                out["cut"].append(tuple(copies[i, s]))
                tab = tab_by_edge.get(e)
                if tab is not None:
                    out["numbers"].append(edge_label(f2[f], int(edges.corners[i, s]),
                                                     number_texts(piece.name, tab.label)))
        elif edges.counts[i] == 2:
            fold = folds.get(e)
            flat = fold is None or abs(float(fold.angle_deg)) < tol.flat_fold_deg
            kind = "flat" if flat else ("mountain" if fold.kind == "mountain" else "valley")
            out[kind].append(tuple(copies[i, 0]))
    return out


def sheet_plan(net: Net, page: int, tol: Tolerances = TOL) -> SheetPlan:
    """The drawing of layout page `page` of `net`."""
    w, h = net.pages[page]
    on_page = [(k, p) for k, p in enumerate(net.pieces) if int(p.page) == page]
    parts = [piece_drawing(p, tol) for _, p in on_page]
    return SheetPlan(
        page=page, width=float(w), height=float(h),
        piece_names=tuple(p.name for _, p in on_page),
        faces=tuple((k, np.asarray(p.faces_2d, float)) for k, p in on_page),
        tabs=tuple(np.asarray(t.polygon, float) for _, p in on_page for t in p.tabs),
        cut=_segments([s for d in parts for s in d["cut"]]),
        mountain=_segments([s for d in parts for s in d["mountain"]]),
        valley=_segments([s for d in parts for s in d["valley"]]),
        flat=_segments([s for d in parts for s in d["flat"]]),
        names=tuple(name_label(p) for _, p in on_page),
        numbers=tuple(lab for d in parts for lab in d["numbers"]),
    )
