"""check_net on honest hand-made nets (valid) and on the same nets with one defect injected each.

The nets are built here from 3D geometry by a tiny reference unfolder (`unfold`): faces are laid flat
breadth-first across the given fold edges, each new apex placed from its two 3D side lengths on the far
side of the hinge, so edge lengths, winding and shared edges hold by construction. Other test files
import these builders.
"""

from __future__ import annotations

import copy
import re
from collections import deque

import numpy as np
import pytest
import shapely

import nestcraft.netcheck as netcheck
from nestcraft.net import Fold, Net, Piece, Tab
from nestcraft.netcheck import check_net

# ----------------------------------------------------------------------------- meshes


def box_mesh(size=(40.0, 40.0, 40.0), n=(1, 1, 1)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed box subdivided into an n grid per axis, outward-oriented.

    Returns vertices (V, 3), faces (F, 3) and the box side (0..5: -x +x -y +y -z +z) of each face.
    """
    n = np.asarray(n)
    index: dict[tuple[int, int, int], int] = {}
    faces, sides = [], []
    for axis in range(3):
        u, v = (axis + 1) % 3, (axis + 2) % 3  # u x v = +axis
        for sign, level in ((-1, 0), (1, n[axis])):
            for i in range(n[u]):
                for j in range(n[v]):
                    quad = []
                    for di, dj in ((0, 0), (1, 0), (1, 1), (0, 1)):
                        g = [0, 0, 0]
                        g[axis], g[u], g[v] = level, i + di, j + dj
                        quad.append(index.setdefault(tuple(g), len(index)))
                    tris = [(quad[0], quad[1], quad[2]), (quad[0], quad[2], quad[3])]
                    for t in tris:
                        faces.append(t if sign > 0 else t[::-1])
                        sides.append(2 * axis + (sign > 0))
    grid = np.array(sorted(index, key=index.get), float)
    vertices = grid / n * np.asarray(size, float)
    return vertices, np.array(faces, np.int64), np.array(sides)


def tetra_mesh(edge=60.0) -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) * edge / np.sqrt(8)
    return v, np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]], np.int64)


def crown_mesh() -> tuple[np.ndarray, np.ndarray]:
    """A closed double cone whose top apex is a saddle (627 degrees of face angle around it)."""
    ring = np.array([[np.cos(a), np.sin(a), (-1.0) ** k] for k, a in enumerate(np.arange(6) * np.pi / 3)])
    v = np.vstack([[0.0, 0.0, 0.0], ring, [0.0, 0.0, -3.0]]) * 30.0
    top = [(0, 1 + k, 1 + (k + 1) % 6) for k in range(6)]
    bottom = [(7, 1 + (k + 1) % 6, 1 + k) for k in range(6)]
    return v, np.array(top + bottom, np.int64)


# ----------------------------------------------------------------------------- reference unfolder


def _sides(faces):
    """Undirected edge -> list of (face, corner k) whose side k -> k+1 is that edge."""
    out: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for f, tri in enumerate(faces):
        for k in range(3):
            out.setdefault(tuple(sorted((int(tri[k]), int(tri[(k + 1) % 3])))), []).append((f, k))
    return out


def _apex(pu, pv, luw, lvw, away_from):
    """Third vertex of a triangle on segment pu-pv with side lengths |uw|, |vw|, opposite `away_from`."""
    d = np.linalg.norm(pv - pu)
    e = (pv - pu) / d
    nrm = np.array([-e[1], e[0]])
    x = (luw**2 - lvw**2 + d**2) / (2 * d)
    h = np.sqrt(max(luw**2 - x**2, 0.0))
    if away_from is not None and np.dot(away_from - pu, nrm) > 0:
        nrm = -nrm
    return pu + x * e + h * nrm


def unfold(vertices, faces, fold_edges, name="piece", tab_mm=6.0) -> Piece:
    """Lay `faces` flat breadth-first across `fold_edges`; one chamfered tab per cut edge."""
    vertices = np.asarray(vertices, float)
    faces = np.asarray(faces, np.int64)
    sides = _sides(faces)
    fold_edges = {tuple(sorted(map(int, e))) for e in fold_edges}
    f2 = np.full((len(faces), 3, 2), np.nan)
    a, b, c = vertices[faces[0]]
    lab = np.linalg.norm(b - a)
    f2[0, 0], f2[0, 1] = (0.0, 0.0), (lab, 0.0)
    # y points down on the page: putting the apex at negative y makes the outside face the viewer
    f2[0, 2] = _apex(f2[0, 0], f2[0, 1], np.linalg.norm(c - a), np.linalg.norm(c - b), np.array([0.0, 1.0]))
    queue, placed = deque([0]), {0}
    while queue:
        f = queue.popleft()
        for k in range(3):
            e = tuple(sorted((int(faces[f, k]), int(faces[f, (k + 1) % 3]))))
            if e not in fold_edges:
                continue
            for g, kg in sides[e]:
                if g in placed:
                    continue
                pos = {int(faces[f, i]): f2[f, i] for i in range(3)}
                u, w = int(faces[g, kg]), int(faces[g, (kg + 2) % 3])
                v = int(faces[g, (kg + 1) % 3])
                f2[g, kg], f2[g, (kg + 1) % 3] = pos[u], pos[v]
                f2[g, (kg + 2) % 3] = _apex(pos[u], pos[v], np.linalg.norm(vertices[w] - vertices[u]),
                                            np.linalg.norm(vertices[w] - vertices[v]), f2[f, (k + 2) % 3])
                placed.add(g)
                queue.append(g)
    assert len(placed) == len(faces), "fold edges do not connect all faces"
    cuts = sorted(set(sides) - fold_edges)
    folds = [_fold(vertices, faces, sides[e], e) for e in sorted(fold_edges)]
    polys = [shapely.Polygon(t) for t in f2]
    tabs = []
    for number, e in enumerate(cuts, start=1):
        options = [_tab(f2[f], k, tab_mm) for f, k in sides[e]]
        others = np.array(polys, dtype=object)
        free = [t for t in options
                if shapely.area(shapely.intersection(shapely.Polygon(t), others)).max() <= 1e-6]
        poly = (free or options)[0]
        polys.append(shapely.Polygon(poly))
        tabs.append(Tab(edge=e, polygon=poly, label=str(number)))
    return Piece(name=name, page=0, vertices_3d=vertices, faces_3d=faces, faces_2d=f2,
                 cuts=np.array(cuts, np.int64).reshape(-1, 2), tabs=tabs, folds=folds,
                 edge_labels={t.edge: t.label for t in tabs})


def _fold(vertices, faces, uses, e) -> Fold:
    (fa, _), (fb, kb) = uses
    na = np.cross(*(vertices[faces[fa, 1:]] - vertices[faces[fa, 0]]))
    nb = np.cross(*(vertices[faces[fb, 1:]] - vertices[faces[fb, 0]]))
    na, nb = na / np.linalg.norm(na), nb / np.linalg.norm(nb)
    angle = float(np.degrees(np.arccos(np.clip(na @ nb, -1, 1))))
    apex_b = vertices[faces[fb, (kb + 2) % 3]]
    convex = na @ (apex_b - vertices[e[0]]) < 0
    return Fold(edge=e, kind="mountain" if convex else "valley", angle_deg=angle)


def _tab(tri2d, k, tab_mm):
    pu, pv, apex = tri2d[k], tri2d[(k + 1) % 3], tri2d[(k + 2) % 3]
    d = np.linalg.norm(pv - pu)
    e = (pv - pu) / d
    out = np.array([-e[1], e[0]])
    if np.dot(apex - pu, out) > 0:
        out = -out
    h = min(tab_mm, 0.35 * d)
    return np.array([pu, pv, pv - h * e + h * out, pu + h * e + h * out])


# ----------------------------------------------------------------------------- nets


def box_net(size=(40.0, 40.0, 40.0), n=(1, 1, 1), name="cube") -> Piece:
    """Cross net: the bottom carries the four walls, the +y wall carries the top."""
    v, f, side = box_mesh(size, n)
    hinges = {(4, 0), (4, 1), (4, 2), (4, 3), (3, 5)}
    folds = []
    for e, uses in _sides(f).items():
        s = tuple(sorted((side[uses[0][0]], side[uses[1][0]])))
        if s[0] == s[1] or s in hinges or s[::-1] in hinges:
            folds.append(e)
    return unfold(v, f, folds, name=name)


def tetra_net(edge=60.0, name="tetra") -> Piece:
    v, f = tetra_mesh(edge)
    folds = [tuple(sorted((int(f[0, k]), int(f[0, (k + 1) % 3])))) for k in range(3)]
    return unfold(v, f, folds, name=name)


def crown_net() -> Piece:
    v, f = crown_mesh()
    folds = [(0, k) for k in range(1, 6)] + [(1, 2)] + [(k, 7) for k in range(2, 7)]
    return unfold(v, f, folds, name="crown")


def _net(*pieces) -> Net:
    return Net(pages=[], pieces=list(pieces))


def _has(problems: list[str], pattern: str) -> bool:
    return any(re.search(pattern, p) for p in problems)


# ----------------------------------------------------------------------------- valid nets


@pytest.mark.parametrize("piece", [box_net(), tetra_net(), box_net((30.0, 50.0, 20.0), (2, 3, 2), "box"),
                                   box_net((12.0, 80.0, 25.0), (1, 4, 1), "slab")],
                         ids=["cube", "tetra", "box", "slab"])
def test_honest_nets_are_valid(piece):
    assert check_net(_net(piece)) == []
    assert check_net(_net(Net.from_json(_net(piece).to_json()).pieces[0])) == []


def test_two_pieces_on_separate_pages_are_valid():
    a, b = box_net(), tetra_net()
    b.page = 1
    assert check_net(Net(pages=[(300.0, 300.0)] * 2, pieces=[_shift(a, 150, 150), _shift(b, 150, 150)])) == []


def _shift(piece: Piece, dx: float, dy: float) -> Piece:
    p = copy.deepcopy(piece)
    p.faces_2d = p.faces_2d + (dx, dy)
    for t in p.tabs:
        t.polygon = t.polygon + (dx, dy)
    return p


# ----------------------------------------------------------------------------- injected defects


def test_stretched_net_has_wrong_edge_lengths():
    p = box_net()
    p.faces_2d = p.faces_2d * (1.01, 1.0)
    for t in p.tabs:
        t.polygon = t.polygon * (1.01, 1.0)
    problems = check_net(_net(p))
    assert _has(problems, "edge lengths differ from 3D") and len(problems) == 1, problems


def test_mirrored_net_is_reported():
    p = box_net()
    p.faces_2d = p.faces_2d * (-1.0, 1.0)
    for t in p.tabs:
        t.polygon = t.polygon * (-1.0, 1.0)
    problems = check_net(_net(p))
    assert _has(problems, "all faces are mirrored") and len(problems) == 1, problems
    assert check_net(_net(p), y_down=False) == []  # the same patch is right in a y-up frame
    assert _has(check_net(_net(box_net()), y_down=False), "all faces are mirrored")


def test_one_mirrored_face_is_reported():
    p = tetra_net()
    tri = p.faces_2d[1]  # a leaf: flip its apex back across its hinge with face 0
    hinge = [k for k in range(3) if p.faces_3d[1, k] in p.faces_3d[0] and p.faces_3d[1, (k + 1) % 3]
             in p.faces_3d[0]][0]
    a, b = tri[hinge], tri[(hinge + 1) % 3]
    e = (b - a) / np.linalg.norm(b - a)
    c = tri[(hinge + 2) % 3] - a
    tri[(hinge + 2) % 3] = a + 2 * (c @ e) * e - c
    assert _has(check_net(_net(p)), r"faces wound clockwise .*face 1\b")


def test_cut_edge_missing_from_cuts_is_reported():
    p = box_net()
    e = tuple(p.cuts[0])
    p.cuts = p.cuts[1:]
    p.tabs = [t for t in p.tabs if tuple(sorted(t.edge)) != e]
    p.folds.append(Fold(edge=e, kind="mountain", angle_deg=90.0))
    problems = check_net(_net(p))
    assert _has(problems, rf"do not meet in 2D.*\({e[0]}, {e[1]}\) copies") and len(problems) == 1, problems


def test_patch_split_by_a_cut_is_reported():
    p = box_net()
    hinge = next(f for f in p.folds if f.angle_deg > 45)
    p.folds.remove(hinge)
    p.cuts = np.vstack([p.cuts, hinge.edge])
    p.tabs.append(Tab(edge=hinge.edge, polygon=np.array([[500.0, 500], [510, 500], [505, 505]]), label="99"))
    problems = check_net(_net(p))
    assert _has(problems, "form 2 patches through uncut edges"), problems
    assert _has(problems, "tabs not attached")


@pytest.mark.parametrize("defect, pattern", [
    ("drop", "cut edges without a tab"),
    ("double", "cut edges with more than one tab"),
    ("unlabelled", "tabs without a label"),
    ("same label", "tab labels used more than once"),
    ("detached", "tabs not attached to either 2D copy"),
    ("on fold", "tabs on edges that are not cut"),
    ("bow tie", "tab polygons that are not simple"),
])
def test_tab_defects_are_reported(defect, pattern):
    p = box_net()
    t = p.tabs[0]
    if defect == "drop":
        p.tabs = p.tabs[1:]
    elif defect == "double":
        p.tabs.append(Tab(edge=t.edge, polygon=t.polygon + 1000.0, label="extra"))
    elif defect == "unlabelled":
        t.label = " "
    elif defect == "same label":
        t.label = p.tabs[1].label
    elif defect == "detached":
        t.polygon = t.polygon + (0.0, 200.0)
    elif defect == "on fold":
        p.tabs.append(Tab(edge=p.folds[0].edge, polygon=t.polygon + 1000.0, label="extra"))
    elif defect == "bow tie":
        t.polygon = t.polygon[[0, 1, 3, 2]]
    assert _has(check_net(_net(p)), pattern)


def test_tab_folded_over_its_own_face_overlaps():
    p = tetra_net()
    t = p.tabs[0]
    a, b = t.polygon[0], t.polygon[1]
    e = (b - a) / np.linalg.norm(b - a)
    rel = t.polygon - a
    t.polygon = a + 2 * np.outer(rel @ e, e) - rel  # reflect across its hinge: lies on its own face
    problems = check_net(_net(p))
    assert _has(problems, r"overlapping polygons: tetra:face \d+ and tetra:tab on"), problems


def test_faces_sharing_only_a_vertex_overlap(monkeypatch):
    monkeypatch.setattr(netcheck, "MAX_LISTED", 10**6)
    p = crown_net()
    problems = check_net(_net(p))
    pairs = [tuple(map(int, m)) for msg in problems
             for m in re.findall(r"crown:face (\d+) and crown:face (\d+)", msg)]
    shares = [len(set(p.faces_3d[i]) & set(p.faces_3d[j])) for i, j in pairs]
    assert 1 in shares, (problems, shares)


def test_overlap_between_pieces_on_one_page():
    a, b = _shift(box_net(), 150, 150), _shift(box_net(name="other"), 170, 150)
    problems = check_net(Net(pages=[(300.0, 300.0)], pieces=[a, b]))
    assert _has(problems, "page 0: overlapping polygons: cube:.* and other:"), problems


def test_outside_page_and_missing_page():
    p = box_net()  # local frame has negative coordinates
    assert _has(check_net(Net(pages=[(300.0, 300.0)], pieces=[p])), "polygons outside page 0")
    p.page = 3
    assert _has(check_net(Net(pages=[(300.0, 300.0)], pieces=[p])), "page 3 does not exist")


def test_edge_sets_must_partition_the_mesh_edges():
    p = box_net()
    gone = p.folds.pop(0)
    assert _has(check_net(_net(p)), rf"neither cut nor fold: \({gone.edge[0]}, {gone.edge[1]}\)")
    p = box_net()
    p.folds.append(Fold(edge=(0, 10**4), kind="valley", angle_deg=0.0))
    assert _has(check_net(_net(p)), "folds that are not mesh edges")
    p = box_net()
    p.folds.append(Fold(edge=tuple(p.cuts[0]), kind="mountain", angle_deg=90.0))
    assert _has(check_net(_net(p)), "edges both cut and fold")
    p = box_net()
    p.cuts = np.vstack([p.cuts, p.cuts[:1]])
    assert _has(check_net(_net(p)), "edges listed twice in cuts")


def test_fold_kind_and_angle_are_checked_against_3d():
    p = box_net()
    hinge = next(f for f in p.folds if f.angle_deg > 45)
    hinge.kind = "valley"
    assert _has(check_net(_net(p)), "folds of the wrong kind.* is valley, 3D says mountain")
    hinge.kind, hinge.angle_deg = "mountain", 10.0
    assert _has(check_net(_net(p)), "fold angles differing from the 3D dihedral")
    hinge.kind = "ridge"
    assert _has(check_net(_net(p)), "folds of unknown kind")


def test_open_or_inward_mesh_is_reported():
    p = box_net()
    p.faces_3d = p.faces_3d[:, ::-1].copy()
    p.faces_2d = p.faces_2d[:, ::-1].copy()
    problems = check_net(_net(p))
    assert _has(problems, "faces_3d point inward"), problems
    p = tetra_net()
    p.faces_3d, p.faces_2d = p.faces_3d[:3], p.faces_2d[:3]
    assert _has(check_net(_net(p)), "not shared by exactly two faces")


def test_duplicate_piece_names():
    assert _has(check_net(_net(tetra_net(), tetra_net())), "piece name 'tetra' is used by 2 pieces")


# ----------------------------------------------------------------------------- page splits (nestcraft-net/2)

SMALL_PAPER = "100x130"  # printable 80 x 86 mm: the 60 mm tetrahedron's net (120 mm across) needs a split


@pytest.fixture(scope="module")
def page_split():
    """The tetrahedron laid out on a small custom sheet: split to fit the page, one patch per face group."""
    from nestcraft.tasks.print.layout import layout

    net = layout([tetra_net()], SMALL_PAPER, size_mm=60.0, model_extent=60.0)
    assert len(net.pieces) >= 2 and {p.split for p in net.pieces} == {"page"}
    return net


def _split_edge_tab(net: Net) -> tuple[int, Tab]:
    """A patch index and its tab on an edge shared with another patch."""
    edges = [{tuple(sorted((int(t[k]), int(t[(k + 1) % 3])))) for t in p.faces_3d for k in range(3)}
             for p in net.pieces]
    for i, p in enumerate(net.pieces):
        for t in p.tabs:
            e = tuple(sorted(map(int, t.edge)))
            if any(e in edges[j] for j in range(len(net.pieces)) if j != i):
                return i, t
    raise AssertionError("no tab on a split edge")


def test_needed_page_split_is_valid(page_split):
    assert check_net(page_split) == []
    assert [p.patch for p in page_split.pieces] == list(range(1, len(page_split.pieces) + 1))
    assert all(p.base == "tetra" and p.split_from == "tetra" for p in page_split.pieces)


def test_unneeded_page_split_is_reported(page_split):
    net = copy.deepcopy(page_split)
    net.paper, net.paper_size_mm = "A3", (297.0, 420.0)  # the same patches, as if the sheet were A3
    problems = check_net(net)
    assert _has(problems, r"piece 'tetra': the page split of 'tetra' into \d patches was not needed: "
                          r"re-joined it is [\d.]+ x [\d.]+ mm"), problems
    net.paper_size_mm = None
    assert _has(check_net(net), "split to fit the page, but the net records no paper")


def test_page_split_missing_tab_is_reported(page_split):
    net = copy.deepcopy(page_split)
    i, tab = _split_edge_tab(net)
    net.pieces[i].tabs = [t for t in net.pieces[i].tabs if t is not tab]
    a, b = sorted(map(int, tab.edge))
    assert _has(check_net(net), rf"split piece 'tetra': cut edges without a tab: \({a}, {b}\)")


def test_page_split_patches_overlapping_are_reported(page_split):
    net = copy.deepcopy(page_split)
    p, q = net.pieces[0], net.pieces[1]
    q.page = p.page
    shift = p.faces_2d.reshape(-1, 2).mean(axis=0) - q.faces_2d.reshape(-1, 2).mean(axis=0)
    q.faces_2d = q.faces_2d + shift
    for t in q.tabs:
        t.polygon = t.polygon + shift
    assert _has(check_net(net), rf"page {p.page}: overlapping polygons: tetra\.1:.* and tetra\.2:")


def test_page_split_patch_off_its_page_is_reported(page_split):
    net = copy.deepcopy(page_split)
    p = net.pieces[-1]
    p.faces_2d = p.faces_2d + (0.0, 8.0)  # into the footer band, still on the sheet
    for t in p.tabs:
        t.polygon = t.polygon + (0.0, 8.0)
    x1, y1 = net.usable(p.page)[2:]
    assert (np.vstack([p.faces_2d.reshape(-1, 2)] + [t.polygon for t in p.tabs]).max(axis=0) <= (100, 130)).all()
    assert _has(check_net(net), rf"piece '{p.name}': polygons outside the printable area "
                                rf"\(10, 22\)-\({x1:g}, {y1:g}\) of page {p.page}")


def test_page_split_label_mismatch_and_lone_patch_are_reported(page_split):
    net = copy.deepcopy(page_split)
    i, tab = _split_edge_tab(net)
    other = next(p for j, p in enumerate(net.pieces) if j != i
                 and tuple(sorted(map(int, tab.edge))) in p.edge_labels)
    other.edge_labels[tuple(sorted(map(int, tab.edge)))] = "99"
    assert _has(check_net(net), "edge labels that differ from their tab's label: .*says '99'")
    lone = copy.deepcopy(page_split)
    lone.pieces = lone.pieces[:1]
    problems = check_net(lone)
    assert _has(problems, r"piece 'tetra.1': split \(page\) but no other patch")
    assert _has(problems, r"'tetra' is split to fit the page into only one patch")


def test_rejoin_restores_the_piece(page_split):
    """Re-joined along the split edges, the patches have the 3D edge lengths and one connected outline."""
    from nestcraft.rejoin import rejoin

    joined = rejoin(page_split.pieces)
    assert joined.problems == [] and len(joined.joined_edges) == len(page_split.pieces) - 1
    assert set(joined.joined_edges) <= set(joined.shared_edges)
    whole = shapely.union_all([shapely.Polygon(t).buffer(1e-6) for t in joined.faces_2d])
    assert whole.geom_type == "Polygon"  # one patch, its faces meeting along the split edges
    v, f = tetra_mesh()
    assert np.isclose(whole.area, sum(0.5 * np.linalg.norm(np.cross(v[b] - v[a], v[c] - v[a])) for a, b, c in f),
                      rtol=1e-4)


@pytest.mark.parametrize("where", ["face", "tab", "vertex"])
def test_non_finite_coordinates_are_problems_not_crashes(where):
    piece = tetra_net()
    if where == "face":
        piece.faces_2d[0, 0, 0] = np.nan
    elif where == "tab":
        piece.tabs[0].polygon[0, 0] = np.inf
    else:
        piece.vertices_3d[1, 2] = np.nan
    problems = check_net(Net(pages=[(300.0, 300.0)], pieces=[piece, _shift(tetra_net(name="other"), 150, 150)]))
    assert _has(problems, "not finite"), problems
