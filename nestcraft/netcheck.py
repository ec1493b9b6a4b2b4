"""Independent verification of an unfolded net: geometry, topology, tabs, overlaps and pages.

Nothing here trusts an unfolder's bookkeeping: every fact is recomputed from `vertices_3d`, `faces_3d`,
`faces_2d`, `cuts`, `tabs` and `folds`. `check_net` returns human-readable violations; empty means valid.

Conventions checked (one word per concept, as in the README glossary):

- `faces_3d` of a piece is a closed, consistently oriented papermesh with outward normals.
- The printed front shows the outside of the model, so every face appears counter-clockwise on the page:
  its signed area in the page frame (origin top-left, y down) is negative. An unfolder's local frame may
  be mathematical (y up, counter-clockwise = positive area): check it with `y_down=False`.
- Mountain and valley are as seen from the front (the outside): a convex edge is a mountain fold.
- A split piece is given as its patches, pieces named `<name>.1` .. `<name>.<n>` (n >= 2) with the same
  `vertices_3d` (and, in `nestcraft-net/2`, the same `base` and a `split` reason). Each patch is checked as a
  piece except that it may be open: an edge it shares with another patch must be one of its cuts. Together
  the patches must form the closed papermesh, and every cut edge has exactly one tab among them, with
  labels unique among them and equal to the edge's label on every patch that has the edge.
- Several patches are accepted only where needed: a split by the unfolder ("unfold", or a `/1` name
  convention) is taken as given; a split to fit the page ("page") must not be re-joinable into one
  overlap-free patch that fits the printable area (nestcraft.rejoin).
- Every face and tab lies inside its page's printable area when the net records it, else inside the page.
"""

from __future__ import annotations

import re
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from nestcraft.net import Net, Piece
from nestcraft.rejoin import check_page_splits
from nestcraft.tolerances import TOL, Tolerances

MAX_LISTED = 8  # items named per kind of violation before "... and N more" (readability, not a tolerance)
PATCH_NAME = re.compile(r"^(?P<base>.+)\.(?P<k>[1-9][0-9]*)$")  # `<piece>.<k>`: patch k of a split piece


@dataclass(frozen=True)
class MeshEdges:
    """The undirected edges of a triangle mesh and the two face corners that use each one.

    pairs : (E, 2) int64, sorted vertex pairs (lo, hi), lexicographic order.
    faces : (E, 2) int64, the faces using the edge (-1 when fewer than two).
    corners : (E, 2) int64, k such that the edge runs from corner k to corner k+1 of that face.
    counts : (E,) int64, how many face sides use the edge (2 for a closed 2-manifold).
    """

    pairs: np.ndarray
    faces: np.ndarray
    corners: np.ndarray
    counts: np.ndarray


def mesh_edges(faces: np.ndarray) -> MeshEdges:
    """Undirected edges of `faces : (F, 3) int64` with the face corners on each side."""
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)  # side f*3+k runs corner k -> k+1
    pairs, inverse, counts = np.unique(np.sort(directed, axis=1), axis=0, return_inverse=True,
                                       return_counts=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(inverse, kind="stable")
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    side = np.full((len(pairs), 2), -1, np.int64)
    side[:, 0] = order[start]
    has_two = counts >= 2
    side[has_two, 1] = order[start[has_two] + 1]
    face_of = np.where(side >= 0, side // 3, -1)
    corner_of = np.where(side >= 0, side % 3, -1)
    return MeshEdges(pairs.astype(np.int64), face_of, corner_of, counts.astype(np.int64))


def edge_copies_2d(piece: Piece, edges: MeshEdges) -> np.ndarray:
    """2D copies of each two-sided edge: `(E, 2, 2, 2)` float64 indexed [edge, side, (lo, hi), xy].

    Sides with no face are NaN. Copies of the same edge coincide when the edge is a fold.
    """
    f2d = np.asarray(piece.faces_2d, float)
    out = np.full((len(edges.pairs), 2, 2, 2), np.nan)
    for s in range(2):
        ok = edges.faces[:, s] >= 0
        f, k = edges.faces[ok, s], edges.corners[ok, s]
        start_vertex = np.asarray(piece.faces_3d)[f, k]
        p, q = f2d[f, k], f2d[f, (k + 1) % 3]
        lo_first = (start_vertex == edges.pairs[ok, 0])[:, None]
        out[ok, s, 0] = np.where(lo_first, p, q)
        out[ok, s, 1] = np.where(lo_first, q, p)
    return out


def check_net(net: Net, tol: Tolerances = TOL, y_down: bool = True, allow_open: bool = False) -> list[str]:
    """All violations of a net (empty list = valid), each naming the piece, face, edge or tab at fault.

    `y_down` says whether the 2D frame's y axis points down (the page frame, the default) or up;
    `allow_open` accepts boundary edges (a mesh unfolded with `--allow-open`): they are neither cut nor fold.
    The patches of a split piece (see the module docstring) are checked together.
    """
    problems: list[str] = []
    names = [p.name for p in net.pieces]
    for name in sorted({n for n in names if names.count(n) > 1}):
        problems.append(f"piece name {name!r} is used by {names.count(name)} pieces")
    for group in split_groups(net.pieces):
        if len(group) == 1:
            piece = group[0]
            if piece.split:
                problems.append(f"piece {piece.name!r}: split ({piece.split}) but no other patch of "
                                f"{piece.base!r} completes it (patches {piece.base!r}.1 .. n, same vertices)")
            problems += [f"piece {piece.name!r}: {m}" for m in check_piece(piece, tol, y_down, allow_open)]
        else:
            problems += check_split(group, tol, y_down, allow_open)
    problems += check_page_splits(net, tol)
    problems += _check_pages(net, tol)
    problems += _check_overlaps(net, tol)
    return problems


def split_groups(pieces: list[Piece]) -> list[list[Piece]]:
    """The pieces grouped into split pieces (patches `<name>.1` .. `<name>.<n>`, n >= 2, all present, same
    `vertices_3d`, in patch order) and single pieces (groups of one), in the order of their first piece.
    A patch with a `split` reason is grouped by its `base`; one without by its name (`/1`, the unfolder)."""
    by_base: dict[tuple[bool, str], dict[int, Piece]] = defaultdict(dict)
    for p in pieces:
        m = PATCH_NAME.match(p.name)
        if p.split and m and m["base"] == p.base:
            by_base[True, p.base][int(m["k"])] = p
        elif not p.split and m:
            by_base[False, m["base"]][int(m["k"])] = p
    split: dict[int, list[Piece]] = {}
    for patches in by_base.values():
        n = len(patches)
        first = np.asarray(patches[min(patches)].vertices_3d)
        if n >= 2 and sorted(patches) == list(range(1, n + 1)) and all(
                np.array_equal(np.asarray(q.vertices_3d), first) for q in patches.values()):
            group = [patches[k] for k in range(1, n + 1)]
            for q in group:
                split[id(q)] = group
    out, seen = [], set()
    for p in pieces:
        group = split.get(id(p), [p])
        if id(group[0]) not in seen:
            seen.add(id(group[0]))
            out.append(group)
    return out


def check_piece(piece: Piece, tol: Tolerances = TOL, y_down: bool = True, allow_open: bool = False) -> list[str]:
    """Violations inside one piece, except overlaps and page bounds (see `check_net`)."""
    bad = _shape_problems(piece)
    if bad:
        return bad
    f3 = np.asarray(piece.faces_3d, np.int64)
    edges = mesh_edges(f3)
    out = _check_topology(np.asarray(piece.vertices_3d, float), f3, edges, allow_open)
    exempt = _pairs(edges, edges.counts == 1) if allow_open else set()
    inner, cut_set = _check_patch(piece, edges, exempt, tol, y_down)
    by_edge = _tabs_by_edge(piece.tabs)
    return (out + inner + _check_tab_counts(by_edge, cut_set) + _check_tab_labels(by_edge)
            + _check_edge_labels([piece], by_edge))


def check_split(patches: list[Piece], tol: Tolerances = TOL, y_down: bool = True,
                allow_open: bool = False) -> list[str]:
    """Violations of the patches of one split piece (see the module docstring), except overlaps and pages."""
    out: list[str] = []
    for p in patches:
        out += [f"piece {p.name!r}: {m}" for m in _shape_problems(p)]
    if out:
        return out
    name = PATCH_NAME.match(patches[0].name)["base"]
    whole = np.concatenate([np.asarray(p.faces_3d, np.int64) for p in patches])
    union = mesh_edges(whole)
    out += [f"split piece {name!r}: {m}"
            for m in _check_topology(np.asarray(patches[0].vertices_3d, float), whole, union, allow_open)]
    exempt = _pairs(union, union.counts == 1) if allow_open else set()
    cut_set: set = set()
    for p in patches:
        inner, cuts = _check_patch(p, mesh_edges(p.faces_3d), exempt, tol, y_down, patch=True)
        out += [f"piece {p.name!r}: {m}" for m in inner]
        cut_set |= cuts
    by_edge = _tabs_by_edge([t for p in patches for t in p.tabs])
    out += [f"split piece {name!r}: {m}" for m in _check_tab_counts(by_edge, cut_set)
            + _check_tab_labels(by_edge) + _check_edge_labels(patches, by_edge)]
    return out


def _shape_problems(piece: Piece) -> list[str]:
    v3 = np.asarray(piece.vertices_3d, float)
    f3 = np.asarray(piece.faces_3d, np.int64)
    f2 = np.asarray(piece.faces_2d, float)
    if f3.ndim != 2 or f3.shape[1] != 3 or len(f3) == 0:
        return [f"faces_3d has shape {f3.shape}, expected (F, 3) with F > 0"]
    if f2.shape != (len(f3), 3, 2):
        return [f"faces_2d has shape {f2.shape}, expected {(len(f3), 3, 2)}"]
    if f3.min() < 0 or f3.max() >= len(v3):
        return [f"faces_3d indexes vertices outside 0..{len(v3) - 1}"]
    bad = np.flatnonzero(~np.isfinite(f2).all(axis=(1, 2)))
    if len(bad) or not np.isfinite(v3).all():
        return _listed("coordinates that are not finite (NaN or infinite)",
                       [f"faces_2d face {f}" for f in bad] + ([] if np.isfinite(v3).all() else ["vertices_3d"]))
    return []


def _pairs(edges: MeshEdges, mask: np.ndarray) -> set:
    return {(int(a), int(b)) for a, b in edges.pairs[mask]}


def _check_patch(piece: Piece, edges: MeshEdges, exempt: set, tol: Tolerances, y_down: bool,
                 patch: bool = False) -> tuple[list[str], set]:
    """Violations of one connected patch and its cut set; `exempt` edges (mesh boundary) are neither cut
    nor fold. A `patch` of a split piece may be open: its one-sided edges that are not exempt must be cuts
    (its topology as a whole is checked on the union of the patches)."""
    v3 = np.asarray(piece.vertices_3d, float)
    f3 = np.asarray(piece.faces_3d, np.int64)
    f2 = np.asarray(piece.faces_2d, float)
    out: list[str] = []
    if patch:
        out += _listed("edges used by more than two faces", [f"{_e(p)} x{c}" for p, c in
                                                             zip(edges.pairs, edges.counts, strict=True) if c > 2])
    out += _check_lengths(v3, f3, f2, tol)
    out += _check_winding(f2, tol, y_down)
    cut_set, fold_map, set_problems = _edge_sets(piece, edges, exempt)
    out += set_problems
    if patch:
        out += _listed("folds on edges with one face in this patch (must be cut)",
                       [_e(e) for e in sorted(set(fold_map) & _pairs(edges, edges.counts == 1))])
    copies = edge_copies_2d(piece, edges)
    out += _check_shared_edges(edges, copies, cut_set, tol)
    out += _check_fold_kinds(v3, f3, edges, fold_map, tol)
    out += _check_connected(len(f3), edges, cut_set)
    out += _check_tabs(piece, edges, copies, cut_set, tol)
    return out, cut_set


def _listed(what: str, items: list[str]) -> list[str]:
    if not items:
        return []
    more = f" ... and {len(items) - MAX_LISTED} more" if len(items) > MAX_LISTED else ""
    return [f"{what}: " + "; ".join(items[:MAX_LISTED]) + more]


def _e(pair) -> str:
    return f"({int(pair[0])}, {int(pair[1])})"


def _check_topology(v3: np.ndarray, f3: np.ndarray, edges: MeshEdges, allow_open: bool = False) -> list[str]:
    out = _listed("edges not shared by exactly two faces (papermesh must be closed and 2-manifold)",
                  [f"{_e(p)} x{c}" for p, c in zip(edges.pairs, edges.counts, strict=True)
                   if c != 2 and not (allow_open and c == 1)])
    if allow_open and (edges.counts == 1).any():
        return out  # an open surface has no inside: orientation is checked by the shared edges only
    two = edges.counts == 2
    start_a = f3[edges.faces[two, 0], edges.corners[two, 0]]
    start_b = f3[edges.faces[two, 1], edges.corners[two, 1]]
    out += _listed("edges used twice in the same direction (inconsistent face orientation)",
                   [_e(p) for p in edges.pairs[two][start_a == start_b]])
    a, b, c = v3[f3[:, 0]], v3[f3[:, 1]], v3[f3[:, 2]]
    volume = float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)
    if not out and volume <= 0:
        out.append(f"faces_3d point inward (signed volume {volume:.6g} mm^3, expected > 0)")
    return out


def _check_lengths(v3: np.ndarray, f3: np.ndarray, f2: np.ndarray, tol: Tolerances) -> list[str]:
    nxt = [1, 2, 0]
    len3 = np.linalg.norm(v3[f3[:, nxt]] - v3[f3], axis=2)
    len2 = np.linalg.norm(f2[:, nxt] - f2, axis=2)
    bad = np.argwhere(np.abs(len2 - len3) > tol.congruence_rel * len3 + tol.congruence_mm)
    return _listed(f"2D edge lengths differ from 3D by more than {tol.congruence_rel:g} of their length + "
                   f"{tol.congruence_mm:g} mm",
                   [f"face {f} side {_e((f3[f, k], f3[f, nxt[k]]))}: {len2[f, k]:.4f} vs {len3[f, k]:.4f}"
                    for f, k in bad])


def signed_areas_2d(faces_2d: np.ndarray) -> np.ndarray:
    """Shoelace signed areas of `faces_2d : (F, 3, 2)` in its own frame; (F,) float64."""
    a, b, c = faces_2d[:, 0], faces_2d[:, 1], faces_2d[:, 2]
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def _check_winding(f2: np.ndarray, tol: Tolerances, y_down: bool) -> list[str]:
    area = signed_areas_2d(f2) * (1.0 if y_down else -1.0)  # negative = counter-clockwise as seen
    flat = np.flatnonzero(np.abs(area) <= tol.overlap_area_mm2)
    out = _listed("degenerate 2D faces (zero area)", [f"face {f}" for f in flat])
    pos, neg = np.flatnonzero(area > tol.overlap_area_mm2), np.flatnonzero(area < -tol.overlap_area_mm2)
    if len(pos) and len(neg):
        minority, word = (pos, "clockwise") if len(pos) <= len(neg) else (neg, "counter-clockwise")
        out += _listed(f"faces wound {word} as seen, unlike the other "
                       f"{len(area) - len(minority)} (mirrored faces)", [f"face {f}" for f in minority])
    elif len(pos):
        out.append(f"all faces are mirrored: they run clockwise as seen (y {'down' if y_down else 'up'}), "
                   "so the front would show the inside of the model")
    return out


def _edge_sets(piece: Piece, edges: MeshEdges, exempt: set) -> tuple[set, dict, list[str]]:
    """Cut set and fold map (sorted pairs), and violations of 'cuts + folds = mesh edges (less the
    `exempt` boundary edges), disjoint'."""
    mesh = _pairs(edges, np.ones(len(edges.pairs), bool)) - exempt
    cuts = [tuple(sorted((int(a), int(b)))) for a, b in np.asarray(piece.cuts, np.int64).reshape(-1, 2)]
    folds = [(tuple(sorted((int(f.edge[0]), int(f.edge[1])))), f) for f in piece.folds]
    cut_set, fold_map = set(cuts), {}
    out = _listed("edges listed twice in cuts", [_e(e) for e in sorted(cut_set) if cuts.count(e) > 1])
    dup_folds = []
    for e, f in folds:
        if e in fold_map:
            dup_folds.append(_e(e))
        fold_map[e] = f
    out += _listed("edges listed twice in folds", sorted(set(dup_folds)))
    out += _listed("cuts that are not mesh edges", [_e(e) for e in sorted(cut_set - mesh)])
    out += _listed("folds that are not mesh edges", [_e(e) for e in sorted(set(fold_map) - mesh)])
    out += _listed("edges both cut and fold", [_e(e) for e in sorted(cut_set & set(fold_map))])
    out += _listed("mesh edges neither cut nor fold", [_e(e) for e in sorted(mesh - cut_set - set(fold_map))])
    out += _listed("folds of unknown kind (expected mountain or valley)",
                   [f"{_e(e)} {f.kind!r}" for e, f in sorted(fold_map.items())
                    if f.kind not in ("mountain", "valley")])
    return cut_set, fold_map, out


def _check_shared_edges(edges: MeshEdges, copies: np.ndarray, cut_set: set, tol: Tolerances) -> list[str]:
    gap = np.linalg.norm(copies[:, 0] - copies[:, 1], axis=2).max(axis=1)  # NaN for one-sided edges
    bad = [f"{_e(p)} copies {g:.4f} mm apart" for p, g in zip(edges.pairs, gap, strict=True)
           if (int(p[0]), int(p[1])) not in cut_set and g > tol.edge_length_mm]
    return _listed("uncut edges whose two faces do not meet in 2D (missing from cuts?)", bad)


def dihedral_folds(v3: np.ndarray, f3: np.ndarray, edges: MeshEdges) -> tuple[np.ndarray, np.ndarray]:
    """Fold angle (degrees between face normals, 0 = flat) and convexity per two-sided edge.

    Returns `angle : (E,) float64` (NaN for one-sided edges) and `convex : (E,) bool`; a convex edge
    is a mountain fold seen from the outside.
    """
    n = np.cross(v3[f3[:, 1]] - v3[f3[:, 0]], v3[f3[:, 2]] - v3[f3[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), np.finfo(float).tiny)
    angle = np.full(len(edges.pairs), np.nan)
    convex = np.zeros(len(edges.pairs), bool)
    ok = edges.counts == 2
    fa, fb, kb = edges.faces[ok, 0], edges.faces[ok, 1], edges.corners[ok, 1]
    angle[ok] = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", n[fa], n[fb]), -1.0, 1.0)))
    apex_b = v3[f3[fb, (kb + 2) % 3]]
    convex[ok] = np.einsum("ij,ij->i", n[fa], apex_b - v3[edges.pairs[ok, 0]]) < 0
    return angle, convex


def _check_fold_kinds(v3, f3, edges: MeshEdges, fold_map: dict, tol: Tolerances) -> list[str]:
    angle, convex = dihedral_folds(v3, f3, edges)
    wrong_kind, wrong_angle = [], []
    for i, p in enumerate(edges.pairs):
        fold = fold_map.get((int(p[0]), int(p[1])))
        if fold is None or np.isnan(angle[i]):
            continue
        if abs(abs(float(fold.angle_deg)) - angle[i]) > tol.flat_fold_deg:
            wrong_angle.append(f"{_e(p)} {float(fold.angle_deg):.2f} vs {angle[i]:.2f} deg")
        expected = "mountain" if convex[i] else "valley"
        if angle[i] > tol.flat_fold_deg and fold.kind in ("mountain", "valley") and fold.kind != expected:
            wrong_kind.append(f"{_e(p)} is {fold.kind}, 3D says {expected}")
    return (_listed("fold angles differing from the 3D dihedral", wrong_angle)
            + _listed("folds of the wrong kind (seen from the outside, convex = mountain)", wrong_kind))


def _check_connected(n_faces: int, edges: MeshEdges, cut_set: set) -> list[str]:
    uncut = np.array([(int(a), int(b)) not in cut_set for a, b in edges.pairs], bool) & (edges.counts == 2)
    fa, fb = edges.faces[uncut, 0], edges.faces[uncut, 1]
    graph = coo_matrix((np.ones(len(fa)), (fa, fb)), shape=(n_faces, n_faces))
    n_comp, comp = connected_components(graph, directed=False)
    if n_comp == 1:
        return []
    sizes = np.bincount(comp)
    return [f"faces form {n_comp} patches through uncut edges, expected one (sizes {sorted(sizes.tolist())})"]


def base_side(poly: np.ndarray, seg: np.ndarray, tol: float) -> int:
    """Index i of the side poly[i] -> poly[i+1] of `poly : (P, 2)` lying on `seg : (2, 2)`
    (either direction, endpoints within tol), or -1."""
    p, q = poly, np.roll(poly, -1, axis=0)
    fwd = (np.linalg.norm(p - seg[0], axis=1) <= tol) & (np.linalg.norm(q - seg[1], axis=1) <= tol)
    bwd = (np.linalg.norm(p - seg[1], axis=1) <= tol) & (np.linalg.norm(q - seg[0], axis=1) <= tol)
    hit = np.flatnonzero(fwd | bwd)
    return int(hit[0]) if len(hit) else -1


def _attached(poly: np.ndarray, seg: np.ndarray, tol: float) -> bool:
    return base_side(poly, seg, tol) >= 0


def _tabs_by_edge(tabs) -> dict[tuple[int, int], list]:
    by_edge: dict[tuple[int, int], list] = defaultdict(list)
    for t in tabs:
        by_edge[tuple(sorted((int(t.edge[0]), int(t.edge[1]))))].append(t)
    return by_edge


def _check_tab_counts(by_edge: dict, cut_set: set) -> list[str]:
    out = _listed("cut edges without a tab", [_e(e) for e in sorted(cut_set) if not by_edge.get(e)])
    return out + _listed("cut edges with more than one tab",
                         [f"{_e(e)} x{len(ts)}" for e, ts in sorted(by_edge.items()) if len(ts) > 1])


def _check_tab_labels(by_edge: dict) -> list[str]:
    labels = defaultdict(list)
    for e, ts in sorted(by_edge.items()):
        for t in ts:
            if str(t.label).strip():
                labels[str(t.label)].append(_e(e))
    return _listed("tab labels used more than once",
                   [f"{lab!r} on {', '.join(es)}" for lab, es in sorted(labels.items()) if len(es) > 1])


def _check_edge_labels(patches: list[Piece], by_edge: dict) -> list[str]:
    """The number printed beside a cut edge (`edge_labels`, on every patch that has the edge) is its tab's."""
    wrong = []
    for p in patches:
        for e, label in sorted(p.edge_labels.items()):
            ts = by_edge.get(tuple(sorted((int(e[0]), int(e[1])))), [])
            if len(ts) == 1 and str(ts[0].label) != str(label):
                wrong.append(f"{p.name!r} {_e(sorted(e))} says {label!r}, its tab {ts[0].label!r}")
    return _listed("edge labels that differ from their tab's label", wrong)


def _check_tabs(piece: Piece, edges: MeshEdges, copies: np.ndarray, cut_set: set,
                tol: Tolerances) -> list[str]:
    """Each tab of the piece: on one of its cut edges, labelled, a simple polygon, attached to a 2D copy
    of its edge in this piece (tab counts and label uniqueness are checked by the caller)."""
    index = {(int(a), int(b)): i for i, (a, b) in enumerate(edges.pairs)}
    by_edge = _tabs_by_edge(piece.tabs)
    out = _listed("tabs on edges that are not cut", [_e(e) for e in sorted(set(by_edge) - cut_set)])
    no_label, bad_poly, loose = [], [], []
    for e, ts in sorted(by_edge.items()):
        for t in ts:
            if not str(t.label).strip():
                no_label.append(_e(e))
            poly = np.asarray(t.polygon, float)
            if poly.ndim != 2 or poly.shape[0] < 3 or poly.shape[1] != 2:
                bad_poly.append(f"{_e(e)} shape {poly.shape}")
                continue
            if not np.isfinite(poly).all():
                bad_poly.append(f"{_e(e)} has coordinates that are not finite (NaN or infinite)")
                continue
            shape = shapely.Polygon(poly)
            if not shape.is_valid or shape.area <= tol.overlap_area_mm2:
                bad_poly.append(f"{_e(e)} {shapely.is_valid_reason(shape)}, area {shape.area:.3g}")
            i = index.get(e)
            if i is not None and not any(
                _attached(poly, copies[i, s], tol.edge_length_mm) for s in range(2) if edges.faces[i, s] >= 0
            ):
                loose.append(_e(e))
    out += _listed("tabs without a label", no_label)
    out += _listed("tab polygons that are not simple polygons", bad_poly)
    out += _listed("tabs not attached to either 2D copy of their edge", loose)
    return out


def _check_pages(net: Net, tol: Tolerances) -> list[str]:
    if not net.pages:
        return []
    out = []
    for piece in net.pieces:
        if not 0 <= int(piece.page) < len(net.pages):
            out.append(f"piece {piece.name!r}: page {piece.page} does not exist ({len(net.pages)} pages)")
            continue
        w, h = net.pages[int(piece.page)]
        box = net.usable(int(piece.page))
        x0, y0, x1, y1 = (0.0, 0.0, float(w), float(h)) if box is None else box
        where = "page" if box is None else f"the printable area ({x0:g}, {y0:g})-({x1:g}, {y1:g}) of page"
        eps = tol.geometric_eps * float(np.hypot(w, h))
        lo, hi = np.array([x0, y0]) - eps, np.array([x1, y1]) + eps
        outside = [label for label, poly in _polygons(piece)
                   if poly.size and ((poly.min(axis=0) < lo).any() or (poly.max(axis=0) > hi).any())]
        out += _listed(f"piece {piece.name!r}: polygons outside {where} {piece.page} ({w:g} x {h:g} mm)",
                       outside)
    return out


def _polygons(piece: Piece) -> list[tuple[str, np.ndarray]]:
    f2 = np.asarray(piece.faces_2d, float)
    polys = [(f"face {i}", f2[i]) for i in range(len(f2))]
    for t in piece.tabs:
        poly = np.asarray(t.polygon, float)
        if poly.ndim == 2 and poly.shape[1] == 2:
            polys.append((f"tab on {_e(sorted(t.edge))}", poly))
    return polys


def _check_overlaps(net: Net, tol: Tolerances) -> list[str]:
    """Exact interior intersections between all faces and tabs sharing a frame (a page, or a piece)."""
    groups: dict = defaultdict(list)
    for piece in net.pieces:
        key = ("page", int(piece.page)) if net.pages else ("piece", piece.name)
        groups[key] += [(piece.name, label, poly) for label, poly in _polygons(piece)]
    out = []
    for key in sorted(groups, key=str):
        items = [it for it in groups[key] if len(it[2]) >= 3 and np.isfinite(it[2]).all()]
        shapes = np.array([shapely.Polygon(poly) for _, _, poly in items], dtype=object)
        usable = shapely.is_valid(shapes) & (shapely.area(shapes) > tol.overlap_area_mm2)
        idx = np.flatnonzero(usable)
        if len(idx) < 2:
            continue
        tree = shapely.STRtree(shapes[idx])
        qi, ti = tree.query(shapes[idx], predicate="intersects")
        keep = qi < ti
        a, b = idx[qi[keep]], idx[ti[keep]]
        area = shapely.area(shapely.intersection(shapes[a], shapes[b]))
        for k in np.flatnonzero(area > tol.overlap_area_mm2):  # second opinion on convex pairs (GEOS slip)
            pa, pb = (np.asarray(items[i][2], float) for i in (a[k], b[k]))
            if _convex(pa) and _convex(pb):
                area[k] = convex_overlap_area(pa, pb)
        bad = [f"{_who(items[i])} and {_who(items[j])} by {ar:.4g} mm^2"
               for i, j, ar in zip(a, b, area, strict=True) if ar > tol.overlap_area_mm2]
        where = f"page {key[1]}" if key[0] == "page" else f"piece {key[1]!r}"
        out += _listed(f"{where}: overlapping polygons", bad)
    return out


def _convex(poly: np.ndarray) -> bool:
    """Whether `poly : (P, 2)` is convex (turns all one way; repeated points allowed)."""
    d = np.roll(poly, -1, axis=0) - poly
    turn = d[:, 0] * np.roll(d[:, 1], -1) - d[:, 1] * np.roll(d[:, 0], -1)
    return bool((turn >= 0).all() or (turn <= 0).all())


def _shoelace(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def convex_overlap_area(p: np.ndarray, q: np.ndarray) -> float:
    """Area of the intersection of two convex polygons `(P, 2)`, `(Q, 2)` (q clipped by each side of p).

    Used to confirm the overlaps GEOS reports: two faces that meet along a fold, their shared corners
    a rounding apart, once came back from `shapely.intersection` as overlapping by a whole face.
    """
    if _shoelace(p) < 0:
        p = p[::-1]
    out = [np.asarray(x, float) for x in q]
    for a, b in zip(p, np.roll(p, -1, axis=0), strict=True):
        if len(out) < 3:
            return 0.0
        n = b - a
        if not n.any():
            continue
        side = [float(n[0] * (x[1] - a[1]) - n[1] * (x[0] - a[0])) for x in out]  # > 0: inside (left)
        clipped = []
        for i, x in enumerate(out):
            j = (i + 1) % len(out)
            if side[i] >= 0:
                clipped.append(x)
            if (side[i] >= 0) != (side[j] >= 0):
                t = side[i] / (side[i] - side[j])
                clipped.append(x + t * (out[j] - x))
        out = clipped
    return abs(_shoelace(np.array(out))) if len(out) >= 3 else 0.0


def _who(item) -> str:
    return f"{item[0]}:{item[1]}"
