"""Split an unfolded piece that does not fit a page into few patches that do, by extra cuts along folds.

A piece's patch is laid out along its fold tree (a spanning tree of the faces). Cutting tree edges splits
it into connected sub-trees whose faces keep their places, so each stays overlap-free. `split_to_fit`
looks for the fewest sub-trees that each fit the printable area in some rotation (`fit_scale` is exact:
the best rotation of a convex hull in a rectangle is at a hull-edge alignment or where both sides are
tight): bottom-up greedy over the tree (each face takes its children's open sub-trees, smallest first,
while they fit; the rest are closed as patches), then merges of neighbouring patches while the union
fits, over `TRIALS` seeded roots and orders; fewest patches win, then the smallest bounding rectangles.

Each new cut edge gets one tab. While partitioning, it is reserved as a *safe tab*: a trapezoid on one
face's copy of the edge whose base angles are half the other face's angles there, so it lies inside
the other face's old footprint (free in this patch), and two safe tabs in one footprint are separated
by its angle bisectors. The final tabs are then grown with `TabShaper` (largest level first, either
side) where they overlap nothing in their patch and the patch still fits; otherwise the safe tab stays.
New cut edges are numbered after the piece's existing labels, so numbers stay unique within the piece.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from nestcraft.errors import UnfoldError
from nestcraft.net import Fold, Piece, Tab
from nestcraft.netcheck import base_side, signed_areas_2d
from nestcraft.tasks.unfold.cuttree import hinge
from nestcraft.tasks.unfold.folds import fold_angles, fold_kind
from nestcraft.tasks.unfold.meshgraph import mesh_graph
from nestcraft.tasks.unfold.overlap import as_quads, cross_overlaps, touch_depth
from nestcraft.tasks.unfold.tabs import LEAF, TabShaper, TabSpec, output_polygon, tab_quads
from nestcraft.tolerances import TOL, Tolerances

TRIALS = 8  # seeded partitions tried (roots and child orders); the fewest patches win
SLACK_MM = 0.5  # split patches fit the printable area less this, so a layout's angle sweep finds the fit
FIT_REL = 1e-9  # relative round-off allowed when a patch just fits (fits_page)
LABEL = re.compile(r"^(?P<prefix>.*?)(?P<number>\d+)$")


class FaceTooBigError(UnfoldError):
    """A face with its tabs is larger than the printable area; `max_scale` is the largest scale
    (print mm per piece unit) at which it fits, so the caller can say "fits up to N mm"."""

    def __init__(self, problem: str, source: str | None, max_scale: float):
        super().__init__(problem, source)
        self.max_scale = max_scale


# -- fitting a point set into a rectangle ---------------------------------------------------------------------
def convex_hull(points: np.ndarray) -> np.ndarray:
    """Convex hull `(H, 2)` of `points (P, 2)`, counter-clockwise, collinear points dropped (monotone chain)."""
    p = np.asarray(points, float).reshape(-1, 2)
    p = p[np.lexsort((p[:, 1], p[:, 0]))]
    if len(p) > 1:
        p = p[np.concatenate([[True], (np.diff(p, axis=0) != 0).any(axis=1)])]
    if len(p) < 3:
        return p
    pts = p.tolist()

    def chain(seq):
        out: list = []
        for q in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (q[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(q)
        return out

    lower, upper = chain(pts), chain(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _extents(hull: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Width and height `(K,)` of `hull` rotated by each angle (p -> R(angle) p)."""
    c, s = np.cos(angles), np.sin(angles)
    x = hull[:, 0, None] * c - hull[:, 1, None] * s
    y = hull[:, 0, None] * s + hull[:, 1, None] * c
    return np.ptp(x, axis=0), np.ptp(y, axis=0)


def fit_scale(points: np.ndarray, usable_mm: tuple[float, float], is_hull: bool = False) -> tuple[float, float]:
    """Largest factor the points can be scaled by and still fit a `(w, h)` rectangle, and the rotation.

    Width and height of the rotated hull are sinusoids between *breakpoints* (angles where a hull edge
    is horizontal or vertical), concave where positive, so `min(w / W, h / H)` peaks at a breakpoint or
    where `h W = w H`; both are enumerated (period pi). Rotation by `angle` is `p -> R(angle) p`.
    `is_hull` says the points already are a counter-clockwise convex hull.
    """
    w, h = float(usable_mm[0]), float(usable_mm[1])
    hull = np.asarray(points, float) if is_hull else convex_hull(points)
    if len(hull) < 2:
        return np.inf, 0.0
    d = np.roll(hull, -1, axis=0) - hull
    base = np.mod(-np.arctan2(d[:, 1], d[:, 0]), np.pi / 2)
    bp = np.unique(np.mod(np.concatenate([base, base + np.pi / 2]), np.pi))
    t0, t1 = bp, np.append(bp[1:], bp[0] + np.pi)
    mid = 0.5 * (t0 + t1)
    c, s = np.cos(mid), np.sin(mid)
    x = hull[:, 0, None] * c - hull[:, 1, None] * s
    y = hull[:, 0, None] * s + hull[:, 1, None] * c
    d1 = hull[x.argmax(axis=0)] - hull[x.argmin(axis=0)]  # W = d1x cos - d1y sin on the interval
    d2 = hull[y.argmax(axis=0)] - hull[y.argmin(axis=0)]  # H = d2x sin + d2y cos
    cc, ss = h * d1[:, 0] - w * d2[:, 1], -h * d1[:, 1] - w * d2[:, 0]  # h W - w H = cc cos + ss sin
    root = t0 + np.mod(np.arctan2(-cc, ss) - t0, np.pi)
    cand = np.concatenate([bp, root[root <= t1]])
    ww, hh = _extents(hull, cand)
    with np.errstate(divide="ignore"):
        fit = np.minimum(np.where(ww > 0, w / ww, np.inf), np.where(hh > 0, h / hh, np.inf))
    k = int(np.argmax(fit))
    return float(fit[k]), float(cand[k])


def fits_page(points_2d: np.ndarray, usable_mm: tuple[float, float]) -> bool:
    """Whether `points_2d (P, 2)` (mm) fit the printable `(w, h)` in some rotation (mirror images not used)."""
    return fit_scale(points_2d, usable_mm)[0] >= 1.0 - FIT_REL


def rect_area(hull: np.ndarray) -> float:
    """Area of the smallest enclosing rectangle of a convex hull `(H, 2)` (at a hull-edge alignment)."""
    if len(hull) < 3:
        return 0.0
    d = np.roll(hull, -1, axis=0) - hull
    ww, hh = _extents(hull, -np.arctan2(d[:, 1], d[:, 0]))
    return float((ww * hh).min())


# -- the piece as a fold tree with blobs ----------------------------------------------------------------------
def piece_points(piece: Piece) -> np.ndarray:
    """All face and tab corners `(P, 2)` of a piece, in its own frame."""
    return np.vstack([np.asarray(piece.faces_2d, float).reshape(-1, 2)]
                     + [np.asarray(t.polygon, float).reshape(-1, 2) for t in piece.tabs])


def _quad(poly: np.ndarray) -> np.ndarray:
    poly = np.asarray(poly, float)
    return poly if len(poly) == 4 else np.vstack([poly, poly[:1]])


def _poly_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


@dataclass
class _Piece:
    """The piece in a y-up frame: its mesh graph, fold tree, tabs per face and safe tabs per fold side."""

    piece: Piece
    g: object
    flip: float  # 1.0 for a y-up input frame, -1.0 for y-down (internal y = flip * input y)
    xy: np.ndarray  # (F, 3, 2) y-up, counter-clockwise
    fold: np.ndarray  # (E,) bool
    tab_face: np.ndarray  # (T,) face owning each existing tab
    tab_quad: np.ndarray  # (T, 4, 2) y-up
    face_hull: list  # per face: hull of its corners and own tabs
    tree_edges: np.ndarray  # (K,) fold edge ids
    safe: np.ndarray  # (E, 2, 4, 2) safe tab on each side of each fold edge (NaN elsewhere)
    eps: float
    area: float  # faces + existing tabs, piece units^2
    nbrs: list = field(default_factory=list)  # per face: (neighbour, fold edge) in the tree
    tab_edge: np.ndarray = None  # (T,) edge of each existing tab
    removed: np.ndarray = None  # (T,) existing tabs dropped (their edge became a fold by `reattach`)
    joined: set = field(default_factory=set)  # cut edges `reattach` made folds
    blob_area: np.ndarray = None  # (F,) area of each face and its own tabs
    next_label: int = 1
    prefix: str = ""
    labels: dict = field(default_factory=dict)  # cut edge (sorted pair) -> label text


def _prepare(piece: Piece, tol: Tolerances) -> _Piece:
    g = mesh_graph(piece.vertices_3d, piece.faces_3d, piece.name, allow_open=True)
    f2 = np.asarray(piece.faces_2d, float)
    area = signed_areas_2d(f2)
    if (area > tol.overlap_area_mm2).all():
        flip = 1.0
    elif (area < -tol.overlap_area_mm2).all():
        flip = -1.0
    else:
        raise UnfoldError("faces_2d mixes windings (mirrored or degenerate faces)", f"piece {piece.name!r}")
    xy = f2 * np.array([1.0, flip])
    index = {(int(a), int(b)): i for i, (a, b) in enumerate(g.edges)}
    fold = np.zeros(g.n_edges, bool)
    for f in piece.folds:
        fold[index[tuple(sorted((int(f.edge[0]), int(f.edge[1]))))]] = True
    if int(fold.sum()) != g.n_faces - 1:
        raise UnfoldError(f"{int(fold.sum())} folds for {g.n_faces} faces: not one patch's fold tree",
                          f"piece {piece.name!r}")
    tab_face, quads, tab_edge = [], [], []
    for t in piece.tabs:
        e = index[tuple(sorted((int(t.edge[0]), int(t.edge[1]))))]
        tab_edge.append(e)
        poly = np.asarray(t.polygon, float) * np.array([1.0, flip])
        owner = -1
        for s in range(2):
            f = g.edge_faces[e, s]
            if f >= 0:
                k = g.edge_corners[e, s]
                if base_side(poly, xy[f, [k, (k + 1) % 3]], tol.edge_length_mm) >= 0:
                    owner = int(f)
        if owner < 0:
            raise UnfoldError(f"tab on {tuple(t.edge)} is attached to neither copy of its edge",
                              f"piece {piece.name!r}")
        tab_face.append(owner)
        quads.append(_quad(poly))
    tab_face_a = np.array(tab_face, np.int64)
    tab_quad = np.array(quads).reshape(-1, 4, 2)
    own: list[list[np.ndarray]] = [[xy[f]] for f in range(g.n_faces)]
    for f, q in zip(tab_face_a.tolist(), tab_quad, strict=True):
        own[f].append(q)
    face_hull = [convex_hull(np.vstack(p)) for p in own]
    total = float(np.abs(signed_areas_2d(xy)).sum() + sum(_poly_area(q) for q in tab_quad))
    tree_edges = np.flatnonzero(fold)
    p = _Piece(piece, g, flip, xy, fold, tab_face_a, tab_quad, face_hull, tree_edges,
               _safe_tabs(g, xy, tree_edges), touch_depth(as_quads(g.face_local), tol), total)
    p.nbrs = [[] for _ in range(g.n_faces)]
    for e in tree_edges.tolist():
        a, b = int(g.edge_faces[e, 0]), int(g.edge_faces[e, 1])
        p.nbrs[a].append((b, e))
        p.nbrs[b].append((a, e))
    p.tab_edge = np.array(tab_edge, np.int64)
    p.removed = np.zeros(len(tab_edge), bool)
    p.blob_area = np.abs(signed_areas_2d(xy))
    np.add.at(p.blob_area, tab_face_a, [_poly_area(q) for q in tab_quad])
    _read_labels(p)
    return p


def _safe_tabs(g, xy: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Safe tabs `(E, 2, 4, 2)` of fold `edges`: on side s, base angles half the other face's angles."""
    loc = g.face_local
    ang = np.zeros((g.n_faces, 3))
    for k in range(3):
        p, q = loc[:, (k + 1) % 3] - loc[:, k], loc[:, (k + 2) % 3] - loc[:, k]
        cos = np.einsum("ij,ij->i", p, q) / (np.linalg.norm(p, axis=1) * np.linalg.norm(q, axis=1))
        ang[:, k] = np.arccos(np.clip(cos, -1.0, 1.0))
    out = np.full((g.n_edges, 2, 4, 2), np.nan)
    spec = TabSpec()
    top = np.radians(spec.angles_deg[0])
    for s in range(2):
        a, b = g.edge_faces[edges, s], g.edge_faces[edges, 1 - s]
        ka, kb = g.edge_corners[edges, s], g.edge_corners[edges, 1 - s]
        start, end = xy[a, ka], xy[a, (ka + 1) % 3]  # b meets a's start at its corner kb + 1, a's end at kb
        cot_a = 1.0 / np.tan(np.minimum(0.5 * ang[b, (kb + 1) % 3], top))
        cot_b = 1.0 / np.tan(np.minimum(0.5 * ang[b, kb], top))
        out[edges, s] = tab_quads(start, end, np.full(len(edges), spec.heights_mm[0]), cot_a, cot_b)
    return out


def _read_labels(p: _Piece) -> None:
    """Existing cut labels (edge labels, else the tab's) and the number and prefix new cuts continue with."""
    labels = {tuple(sorted(map(int, e))): str(v) for e, v in p.piece.edge_labels.items()}
    for t in p.piece.tabs:
        labels.setdefault(tuple(sorted(map(int, t.edge))), str(t.label))
    numbers, prefixes = [0], []
    for text in labels.values():
        m = LABEL.match(text)
        if m:
            numbers.append(int(m["number"]))
            prefixes.append(m["prefix"])
    p.labels, p.next_label = labels, max(numbers) + 1
    p.prefix = max(set(prefixes), key=lambda x: (prefixes.count(x), x)) if prefixes else ""


# -- partitioning the fold tree -------------------------------------------------------------------------------
@dataclass
class _Patch:
    """A connected sub-tree of the fold tree: its faces, the safe tabs it holds `(edge, side)`, its hull."""

    faces: list
    tabs: list
    hull: np.ndarray


def _fits(hull: np.ndarray, box: tuple[float, float]) -> bool:
    """Whether a convex hull fits the box: cheap rejects (area, width) and accepts (upright) first."""
    if len(hull) >= 3 and _poly_area(hull) > box[0] * box[1]:
        return False
    lo, hi = hull.min(axis=0), hull.max(axis=0)
    size = hi - lo
    if (size[0] <= box[0] and size[1] <= box[1]) or (size[0] <= box[1] and size[1] <= box[0]):
        return True
    return fit_scale(hull, box, is_hull=True)[0] >= 1.0 - FIT_REL


def _hull_area(hull: np.ndarray) -> float:
    return _poly_area(hull) if len(hull) >= 3 else 0.0


def _rooted(p: _Piece, root: int, members: np.ndarray | None = None) -> tuple[list[int], np.ndarray, np.ndarray]:
    """Breadth-first order, parent and parent edge of the fold tree (restricted to `members`) from `root`."""
    g = p.g
    parent = np.full(g.n_faces, -1, np.int64)
    parent_edge = np.full(g.n_faces, -1, np.int64)
    seen = np.zeros(g.n_faces, bool) if members is None else ~members
    order = [root]
    seen[root] = True
    for v in order:
        for u, e in p.nbrs[v]:
            if not seen[u]:
                seen[u] = True
                parent[u], parent_edge[u] = v, e
                order.append(u)
    return order, parent, parent_edge


def _centroid(p: _Piece, members: np.ndarray | None = None, root: int = 0) -> int:
    """The face whose removal leaves the smallest largest sub-tree (of the tree or its `members`)."""
    order, parent, _ = _rooted(p, root, members)
    size = np.ones(p.g.n_faces, np.int64)
    biggest = np.zeros(p.g.n_faces, np.int64)
    for v in order[::-1]:
        if parent[v] >= 0:
            size[parent[v]] += size[v]
            biggest[parent[v]] = max(biggest[parent[v]], size[v])
    n = len(order)
    return min(order, key=lambda v: (max(biggest[v], n - size[v]), v))


def _greedy(p: _Piece, box: tuple[float, float], root: int, rng: np.random.Generator, noise: float,
            members: np.ndarray | None = None, extra: dict | None = None) -> list[_Patch] | None:
    """Bottom-up over the tree (or its connected `members`): each face takes its children's open sub-trees,
    smallest hull first, while the union fits; the others are closed as patches, their new cut's safe tab
    on the child's side if it still fits there, else on the parent's. `extra` maps faces to safe tabs
    `(edge, side)` they already hold. None if a tab fits neither side."""
    order, parent, parent_edge = _rooted(p, root, members)
    g = p.g
    children: dict[int, list[int]] = {v: [] for v in order}
    for v in order[1:]:
        children[int(parent[v])].append(v)
    open_: dict[int, _Patch] = {}
    done: list[_Patch] = []
    for v in order[::-1]:
        held = (extra or {}).get(v, [])
        hull = p.face_hull[v] if not held else convex_hull(np.vstack([p.face_hull[v]] + [p.safe[t] for t in held]))
        comp = _Patch([v], list(held), hull)
        kids = children[v]
        keys = [_hull_area(open_[c].hull) * (1.0 + noise * rng.random()) for c in kids]
        closed = []
        for c in [kids[i] for i in np.argsort(keys, kind="stable")]:
            oc = open_.pop(c)
            merged = convex_hull(np.vstack([comp.hull, oc.hull]))
            if _fits(merged, box):
                comp.faces += oc.faces
                comp.tabs += oc.tabs
                comp.hull = merged
            else:
                closed.append((c, oc))
        for c, oc in closed:
            e = int(parent_edge[c])
            sc = 0 if g.edge_faces[e, 0] == c else 1
            hull = convex_hull(np.vstack([oc.hull, p.safe[e, sc]]))
            if _fits(hull, box):
                oc.tabs.append((e, sc))
                oc.hull = hull
            else:
                hull = convex_hull(np.vstack([comp.hull, p.safe[e, 1 - sc]]))
                if not _fits(hull, box):
                    return None
                comp.tabs.append((e, 1 - sc))
                comp.hull = hull
            done.append(oc)
        open_[v] = comp
    return done + [open_[root]]


def _between(p: _Piece, patches: list[_Patch]) -> list[tuple[int, int, int]]:
    """Tree edges `(edge, i, j)`, i < j, joining two of `patches`."""
    patch_of = np.full(p.g.n_faces, -1, np.int64)
    for i, q in enumerate(patches):
        patch_of[q.faces] = i
    ends = patch_of[p.g.edge_faces[p.tree_edges]]
    keep = (ends[:, 0] >= 0) & (ends[:, 1] >= 0) & (ends[:, 0] != ends[:, 1])
    return [(int(e), int(min(a, b)), int(max(a, b))) for e, (a, b) in zip(p.tree_edges[keep], ends[keep],
                                                                             strict=True)]


def _merge(p: _Piece, patches: list[_Patch], box: tuple[float, float]) -> list[_Patch]:
    """Merge neighbouring patches while some union (less the tab of the cut between them) fits; each
    round takes the union with the smallest bounding rectangle."""
    limit = box[0] * box[1]
    while True:
        area = [p.blob_area[q.faces].sum() for q in patches]
        best = None
        for e, i, j in _between(p, patches):
            if area[i] + area[j] > limit:
                continue
            tabs = [t for t in patches[i].tabs + patches[j].tabs if t[0] != e]
            pts = [p.face_hull[f] for f in patches[i].faces + patches[j].faces] + [p.safe[t] for t in tabs]
            hull = convex_hull(np.vstack(pts))
            if _fits(hull, box):
                key = (rect_area(hull), e)
                if best is None or key < best[0]:
                    best = (key, i, j, _Patch(patches[i].faces + patches[j].faces, tabs, hull))
        if best is None:
            return patches
        _, i, j, union = best
        patches = [q for k, q in enumerate(patches) if k not in (i, j)] + [union]


def partition(p: _Piece, box: tuple[float, float], seed: int) -> list[_Patch] | None:
    """The best of `TRIALS` seeded partitions: fewest patches, then smallest rectangles, fewest new cuts."""
    best, best_key = None, None
    centroid = _centroid(p)
    for trial in range(TRIALS):
        rng = np.random.default_rng([seed, trial])
        root = 0 if trial == 0 else centroid if trial == 1 else int(rng.integers(p.g.n_faces))
        found = _greedy(p, box, root, rng, 0.0 if trial < 2 else 0.5)
        if found is None:
            continue
        found = _merge(p, found, box)
        key = (len(found), round(sum(rect_area(q.hull) for q in found), 6), sum(len(q.tabs) for q in found))
        if best_key is None or key < best_key:
            best, best_key = found, key
    return best


# -- re-attaching patches across other shared edges ----------------------------------------------------------
def _polys(p: _Piece, q: _Patch, skip: int = -1) -> np.ndarray:
    """Faces, existing tabs and safe tabs `(N, 4, 2)` of a patch, without the tabs of edge `skip`."""
    faces = np.array(q.faces, np.int64)
    tabs = np.flatnonzero(np.isin(p.tab_face, faces) & ~p.removed & (p.tab_edge != skip))
    new = [t for t in q.tabs if t[0] != skip]
    parts = [as_quads(p.xy[faces]), p.tab_quad[tabs]]
    if new:
        parts.append(p.safe[[e for e, _ in new], [s for _, s in new]])
    return np.concatenate(parts)


def _move(p: _Piece, faces: list, rot: np.ndarray, shift: np.ndarray) -> None:
    """Move faces rigidly with their tabs (existing and safe) and hulls: `p -> rot @ p + shift`."""
    faces_a = np.array(faces, np.int64)
    p.xy[faces_a] = p.xy[faces_a] @ rot.T + shift
    tabs = np.isin(p.tab_face, faces_a)
    p.tab_quad[tabs] = p.tab_quad[tabs] @ rot.T + shift
    for s in range(2):
        sides = p.tree_edges[np.isin(p.g.edge_faces[p.tree_edges, s], faces_a)]
        p.safe[sides, s] = p.safe[sides, s] @ rot.T + shift
    for f in faces:
        p.face_hull[f] = p.face_hull[f] @ rot.T + shift


def reattach(p: _Piece, patches: list[_Patch], box: tuple[float, float]) -> list[_Patch]:
    """Join patches across any edge they share: the smaller one is hinged rigidly onto the other along it
    (its faces keep their relative places), where the union fits and nothing overlaps exactly; the edge
    becomes a fold and loses its tab. Each round takes the join with the smallest bounding rectangle."""
    g = p.g
    limit = box[0] * box[1]
    while True:
        patch_of = np.empty(g.n_faces, np.int64)
        for i, q in enumerate(patches):
            patch_of[q.faces] = i
        ends = patch_of[g.edge_faces[g.interior]]
        edges = np.flatnonzero(g.interior)[ends[:, 0] != ends[:, 1]]
        if not len(edges):
            return patches
        size = np.array([len(q.faces) for q in patches])
        area = np.array([p.blob_area[q.faces].sum() for q in patches])
        fa, fb = g.edge_faces[edges, 0], g.edge_faces[edges, 1]
        a_first = (size[patch_of[fa]] > size[patch_of[fb]]) | (
            (size[patch_of[fa]] == size[patch_of[fb]]) & (patch_of[fa] < patch_of[fb]))
        anchor, mover = np.where(a_first, fa, fb), np.where(a_first, fb, fa)
        rot, shift = hinge(g, edges, mover, p.xy[mover], p.xy[anchor])
        options = []
        for k, e in enumerate(edges.tolist()):
            i, j = int(patch_of[anchor[k]]), int(patch_of[mover[k]])
            if area[i] + area[j] > limit:
                continue
            hull = convex_hull(np.vstack([patches[i].hull, patches[j].hull @ rot[k].T + shift[k]]))
            if _fits(hull, box):
                options.append((rect_area(hull), e, k, i, j, hull))
        for _, e, k, i, j, hull in sorted(options, key=lambda o: o[:2]):
            moved = _polys(p, patches[j], e) @ rot[k].T + shift[k]
            if len(cross_overlaps(_polys(p, patches[i], e), moved, p.eps)):
                continue
            _move(p, patches[j].faces, rot[k], shift[k])
            p.removed |= p.tab_edge == e
            if not p.fold[e]:
                p.joined.add(e)
            tabs = [t for t in patches[i].tabs + patches[j].tabs if t[0] != e]
            union = _Patch(patches[i].faces + patches[j].faces, tabs, hull)
            patches = [q for n, q in enumerate(patches) if n not in (i, j)] + [union]
            break
        else:
            return patches


# -- tabs, labels and the output pieces -----------------------------------------------------------------------
def _grow(p: _Piece, shaper: TabShaper, caps: tuple, e: int, s0: int, patch_of: np.ndarray, polys: list[dict],
          box: tuple[float, float]) -> None:
    """Replace the safe tab of new cut `e` (side `s0`) by the largest `TabShaper` tab, on either side, that
    overlaps nothing in its patch and keeps the patch fitting (`polys` updated in place)."""
    g = p.g
    levels = len(shaper.spec.heights_mm)
    home = int(patch_of[g.edge_faces[e, s0]])
    free = {}
    for s in (s0, 1 - s0):
        f, k = int(g.edge_faces[e, s]), int(patch_of[g.edge_faces[e, s]])
        cand = np.stack([shaper.quads([e], [s], p.xy[[f]], c[[e], s], lev, strict=True)[0]
                         for lev in range(levels) for c in caps])
        others = np.array([q for key, q in polys[k].items() if key != ("n", e)])
        ok = np.isfinite(cand).all(axis=(1, 2))
        hit = np.zeros(len(cand), bool)
        if ok.any():
            pairs = cross_overlaps(cand[ok], others, p.eps)
            hit[np.flatnonzero(ok)[pairs[:, 0]]] = True
        free[s] = (k, cand, ok & ~hit, others)
    for lev in range(levels):
        for s in (s0, 1 - s0):
            k, cand, usable, others = free[s]
            for c in range(len(caps)):
                i = lev * len(caps) + c
                if usable[i] and _fits(convex_hull(np.vstack([others.reshape(-1, 2), cand[i]])), box):
                    del polys[home][("n", e)]
                    polys[k][("n", e)] = cand[i]
                    return


def _assemble(p: _Piece, patches: list[_Patch], box: tuple[float, float]) -> list[Piece]:
    """Output pieces `<name>.1 ..` from a partition: grown tabs on new cuts, labels continued, own frames."""
    g, src = p.g, p.piece
    patches = sorted(patches, key=lambda q: min(q.faces))
    patch_of = np.empty(g.n_faces, np.int64)
    for i, q in enumerate(patches):
        patch_of[q.faces] = i
    reserved = {e: s for q in patches for e, s in q.tabs}
    new = np.array(sorted(reserved), np.int64)
    ends = np.sort(patch_of[g.edge_faces[new]], axis=1).reshape(-1, 2)
    new = new[np.lexsort((new, ends[:, 1], ends[:, 0]))]
    fold = p.fold.copy()
    fold[new] = False
    fold[list(p.joined)] = True
    shaper = TabShaper(g, TabSpec())
    caps = (shaper.all_caps(fold, share=LEAF), shaper.all_caps(fold))
    polys: list[dict] = [{} for _ in patches]
    for t, f in enumerate(p.tab_face.tolist()):
        if not p.removed[t]:
            polys[patch_of[f]][("t", t)] = p.tab_quad[t]
    for f in range(g.n_faces):
        polys[patch_of[f]][("f", f)] = as_quads(p.xy[f][None])[0]
    for e in new.tolist():
        s = reserved[e]
        polys[patch_of[g.edge_faces[e, s]]][("n", e)] = p.safe[e, s]
    for e in new.tolist():
        _grow(p, shaper, caps, e, reserved[e], patch_of, polys, box)
    pairs = [(int(a), int(b)) for a, b in g.edges]
    labels = dict(p.labels)
    for i, e in enumerate(new.tolist()):
        labels[pairs[e]] = f"{p.prefix}{p.next_label + i}"
    old_cuts = {tuple(sorted(map(int, c))) for c in np.asarray(src.cuts, np.int64).reshape(-1, 2)}
    folds = {tuple(sorted(map(int, f.edge))): f for f in src.folds}
    angle, convex = fold_angles(g)
    for e in p.joined:
        folds[pairs[e]] = Fold(pairs[e], fold_kind(bool(convex[e])), float(angle[e]))
    out = []
    for i, q in enumerate(patches):
        faces = np.sort(np.array(q.faces, np.int64))
        pts = p.xy[faces].reshape(-1, 2)
        lo, hi = pts.min(axis=0), pts.max(axis=0)

        def frame(a: np.ndarray, lo=lo, hi=hi) -> np.ndarray:
            a = np.asarray(a, float)
            y = hi[1] - a[..., 1] if p.flip < 0 else a[..., 1] - lo[1]
            return np.stack([a[..., 0] - lo[0], y], axis=-1)

        edges = np.unique(g.face_edges[faces]).tolist()
        cuts = [e for e in edges if not fold[e] and (g.interior[e] or pairs[e] in old_cuts)]
        tabs = [Tab(t.edge, frame(polys[i][("t", k)][:len(t.polygon)]), t.label)
                for k, t in enumerate(src.tabs) if ("t", k) in polys[i]]
        tabs += [Tab(pairs[e], output_polygon(frame(polys[i][("n", e)])), labels[pairs[e]])
                 for e in new.tolist() if ("n", e) in polys[i]]
        out.append(Piece(
            name=f"{src.name}.{i + 1}", page=src.page, vertices_3d=np.asarray(src.vertices_3d).copy(),
            faces_3d=np.asarray(src.faces_3d)[faces].copy(), faces_2d=frame(p.xy[faces]),
            cuts=np.array([pairs[e] for e in cuts], np.int64).reshape(-1, 2), tabs=tabs,
            folds=[folds[pairs[e]] for e in edges if fold[e]],
            edge_labels={pairs[e]: labels[pairs[e]] for e in cuts if pairs[e] in labels}))
    return out


def area_lower_bound(piece: Piece, scale: float, usable_mm: tuple[float, float]) -> int:
    """`ceil(area of faces and tabs / printable area)` at `scale`: no split can use fewer patches."""
    f2 = np.asarray(piece.faces_2d, float)
    area = float(np.abs(signed_areas_2d(f2)).sum()) + sum(_poly_area(np.asarray(t.polygon, float))
                                                          for t in piece.tabs)
    return int(np.ceil(area * scale**2 / (float(usable_mm[0]) * float(usable_mm[1])) - FIT_REL))


def split_to_fit(piece: Piece, scale: float, usable_mm: tuple[float, float], seed: int = 0,
                 tol: Tolerances = TOL) -> list[Piece]:
    """The piece itself if it fits the printable `usable_mm (w, h)` at `scale` (print mm per unit of its
    frame), else its split into few patches `<name>.1 .. <name>.n` that each fit (see the module doc).

    Raises
    ------
    FaceTooBigError (an UnfoldError)
        A face with its tabs does not fit; names the face and the largest scale at which it would.
    UnfoldError
        Bad `scale` or `usable_mm`, a piece that is not one patch, or no partition found in `TRIALS`.
    """
    source = f"piece {piece.name!r}"
    w, h = (float(x) for x in usable_mm)
    if not (np.isfinite(scale) and scale > 0):
        raise UnfoldError(f"scale={scale} must be a positive number", source)
    if not (np.isfinite(w) and np.isfinite(h) and w > SLACK_MM and h > SLACK_MM):
        raise UnfoldError(f"usable_mm={tuple(usable_mm)} must be a printable (w, h) above {SLACK_MM} mm", source)
    if fits_page(piece_points(piece) * scale, (w, h)):
        return [piece]
    p = _prepare(piece, tol)
    box = ((w - SLACK_MM) / scale, (h - SLACK_MM) / scale)
    face_fit = np.array([fit_scale(hull, box)[0] for hull in p.face_hull])
    worst = int(np.argmin(face_fit))
    if face_fit[worst] < 1.0 - FIT_REL:
        hull = p.face_hull[worst] * scale
        d = np.roll(hull, -1, axis=0) - hull
        ww, hh = _extents(hull, -np.arctan2(d[:, 1], d[:, 0]))
        k = int(np.argmin(ww * hh))
        raise FaceTooBigError(
            f"face {worst} with its tabs is {max(ww[k], hh[k]):.1f} x {min(ww[k], hh[k]):.1f} mm, larger than "
            f"the printable {w:g} x {h:g} mm; it fits up to {100.0 * face_fit[worst]:.1f} % of this size "
            f"(scale {scale * face_fit[worst]:.6g})", source, scale * float(face_fit[worst]))
    patches = partition(p, box, seed)
    if patches is None:
        raise UnfoldError(f"no split into patches that fit {w:g} x {h:g} mm found in {TRIALS} trials "
                          "(a new cut's tab fits on neither side)", source)
    return _assemble(p, reattach(p, patches, box), box)
