"""Split an unfolded piece that does not fit a page into few patches that do, by extra cuts along folds.

`split_to_fit` returns the piece itself when it fits the printable area in some rotation
(`rectfit.fits_page`, exact); otherwise `subtrees.partition` cuts its fold tree into few connected
sub-trees that fit (faces keep their places, so each stays overlap-free) and `subtrees.reattach` joins
patches across other shared edges where that still fits. A face whose own tabs make it larger than the
page raises `FaceTooBigError` with the largest scale at which it fits.

Output follows the split-piece convention of `finish.split_patches` (checked by `netcheck.check_split`):
patches `<name>.1 .. <name>.n` sharing `vertices_3d`, each with its faces, all cut edges it touches,
the tabs its faces carry, its folds and edge labels, in its own frame (y down, or y up like the input).
Each new cut edge has one tab: the safe tab reserved while partitioning, grown with `TabShaper`
(largest level first, either side) where it overlaps nothing in its patch and the patch still fits.
New cut edges are numbered after the piece's existing labels, so numbers stay unique within the piece.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np

from nestcraft.errors import UnfoldError
from nestcraft.net import Fold, Piece, Tab
from nestcraft.netcheck import PATCH_NAME, base_side, signed_areas_2d
from nestcraft.tasks.unfold.folds import fold_angles, fold_kind
from nestcraft.tasks.unfold.meshgraph import mesh_graph
from nestcraft.tasks.unfold.overlap import as_quads, cross_overlaps, touch_depth
from nestcraft.tasks.unfold.rectfit import FIT_REL, convex_hull, extents, fit_scale, fits_page, poly_area
from nestcraft.tasks.unfold.subtrees import TRIALS, Patch, TreeState, fits, partition, reattach
from nestcraft.tasks.unfold.tabs import LEAF, TabShaper, TabSpec, output_polygon, tab_quads
from nestcraft.tolerances import TOL, Tolerances

SLACK_MM = 0.5  # split patches fit the printable area less this, so a layout's angle sweep finds the fit
LABEL = re.compile(r"^(?P<prefix>.*?)(?P<number>\d+)$")


class FaceTooBigError(UnfoldError):
    """A face with its tabs is larger than the printable area; `max_scale` is the largest scale
    (print mm per piece unit) at which it fits, so the caller can say "fits up to N mm"."""

    def __init__(self, problem: str, source: str | None, max_scale: float):
        super().__init__(problem, source)
        self.max_scale = max_scale


# -- the piece as a fold tree with blobs ----------------------------------------------------------------------
def piece_points(piece: Piece) -> np.ndarray:
    """All face and tab corners `(P, 2)` of a piece, in its own frame."""
    return np.vstack([np.asarray(piece.faces_2d, float).reshape(-1, 2)]
                     + [np.asarray(t.polygon, float).reshape(-1, 2) for t in piece.tabs])


def _quad(poly: np.ndarray) -> np.ndarray:
    poly = np.asarray(poly, float)
    return poly if len(poly) == 4 else np.vstack([poly, poly[:1]])


def _prepare(piece: Piece, tol: Tolerances) -> TreeState:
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
    total = float(np.abs(signed_areas_2d(xy)).sum() + sum(poly_area(q) for q in tab_quad))
    tree_edges = np.flatnonzero(fold)
    p = TreeState(piece, g, flip, xy, fold, tab_face_a, tab_quad, face_hull, tree_edges,
               _safe_tabs(g, xy, tree_edges), touch_depth(as_quads(g.face_local), tol), total)
    p.nbrs = [[] for _ in range(g.n_faces)]
    for e in tree_edges.tolist():
        a, b = int(g.edge_faces[e, 0]), int(g.edge_faces[e, 1])
        p.nbrs[a].append((b, e))
        p.nbrs[b].append((a, e))
    p.tab_edge = np.array(tab_edge, np.int64)
    p.removed = np.zeros(len(tab_edge), bool)
    p.blob_area = np.abs(signed_areas_2d(xy))
    np.add.at(p.blob_area, tab_face_a, [poly_area(q) for q in tab_quad])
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


def _read_labels(p: TreeState) -> None:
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


# -- tabs, labels and the output pieces -----------------------------------------------------------------------
def _grow(p: TreeState, shaper: TabShaper, caps: tuple, e: int, s0: int, patch_of: np.ndarray, polys: list[dict],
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
                if usable[i] and fits(convex_hull(np.vstack([others.reshape(-1, 2), cand[i]])), box):
                    del polys[home][("n", e)]
                    polys[k][("n", e)] = cand[i]
                    return


def _assemble(p: TreeState, patches: list[Patch], box: tuple[float, float]) -> list[Piece]:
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
    area = float(np.abs(signed_areas_2d(f2)).sum()) + sum(poly_area(np.asarray(t.polygon, float))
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
    return _split(piece, scale, usable_mm, seed, tol, None)


def split_group_to_fit(patches: list[Piece], scale: float, usable_mm: tuple[float, float], seed: int = 0,
                       tol: Tolerances = TOL) -> list[Piece]:
    """`split_to_fit` for the patches `<name>.1 .. <name>.n` of a piece the unfolder already split: each
    patch that does not fit is split, new cut numbers continue after the largest of the whole group, and
    the result is renumbered `<name>.1 .. <name>.m` (patches that fit come back unchanged but renamed)."""
    match = PATCH_NAME.match(patches[0].name) if patches else None
    if match is None:
        raise UnfoldError("expected the patches <name>.1 .. <name>.n of one split piece",
                          patches[0].name if patches else "split_group_to_fit")
    numbers = [int(m["number"]) for q in patches for t in q.tabs if (m := LABEL.match(str(t.label)))]
    next_label = max(numbers, default=0) + 1
    out: list[Piece] = []
    for q in patches:
        parts = _split(q, scale, usable_mm, seed, tol, next_label)
        used = [int(m["number"]) for r in parts for t in r.tabs if (m := LABEL.match(str(t.label)))]
        next_label = max([next_label - 1] + used) + 1
        out += parts
    return [dataclasses.replace(q, name=f"{match['base']}.{k + 1}") for k, q in enumerate(out)]


def _split(piece: Piece, scale: float, usable_mm: tuple[float, float], seed: int, tol: Tolerances,
           next_label: int | None) -> list[Piece]:
    source = f"piece {piece.name!r}"
    w, h = (float(x) for x in usable_mm)
    if not (np.isfinite(scale) and scale > 0):
        raise UnfoldError(f"scale={scale} must be a positive number", source)
    if not (np.isfinite(w) and np.isfinite(h) and w > SLACK_MM and h > SLACK_MM):
        raise UnfoldError(f"usable_mm={tuple(usable_mm)} must be a printable (w, h) above {SLACK_MM} mm", source)
    if fits_page(piece_points(piece) * scale, (w, h)):
        return [piece]
    p = _prepare(piece, tol)
    if next_label is not None:
        p.next_label = max(p.next_label, next_label)
    box = ((w - SLACK_MM) / scale, (h - SLACK_MM) / scale)
    face_fit = np.array([fit_scale(hull, box)[0] for hull in p.face_hull])
    worst = int(np.argmin(face_fit))
    if face_fit[worst] < 1.0 - FIT_REL:
        hull = p.face_hull[worst] * scale
        d = np.roll(hull, -1, axis=0) - hull
        ww, hh = extents(hull, -np.arctan2(d[:, 1], d[:, 0]))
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
