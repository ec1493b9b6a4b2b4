"""Unfolding engine: one overlap-free patch with tabs for every Takahashi benchmark mesh and small solids.

The nets are verified from their JSON export, independently of the unfolder's bookkeeping: edge lengths,
winding, shared fold edges, exact pairwise overlaps (shapely) of all faces and tabs, one tab per cut edge,
labels, fold kinds; and by `nestcraft.netcheck.check_net`.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely

from nestcraft.errors import MeshError
from nestcraft.net import Net
from nestcraft.netcheck import check_net, convex_overlap_area
from nestcraft.tasks.print.layout import layout
from nestcraft.tasks.unfold.cuttree import kruskal, tree_order
from nestcraft.tasks.unfold.folds import fold_angles
from nestcraft.tasks.unfold.leaves import LeafCounter, repair_leaves
from nestcraft.tasks.unfold.meshgraph import mesh_graph
from nestcraft.tasks.unfold.overlap import as_quads, depths, frames, touch_depth
from nestcraft.tasks.unfold.search import CutTreeSearch
from nestcraft.tasks.unfold.tabs import TabShaper, TabSpec, leaf_fit
from nestcraft.tasks.unfold.unfolder import SOLO_ITERATIONS, prefix_labels, unfold
from nestcraft.tolerances import TOL

DATA = Path(__file__).parent / "data" / "takahashi"
TAKAHASHI = sorted(p.stem for p in DATA.glob("*.off"))
SIZE_MM = 175.0  # largest dimension at print scale
MIN_TAB_MM = 2.0  # and at least half the edge on edges shorter than 4 mm


def read_off(path: Path) -> tuple[np.ndarray, np.ndarray]:
    tok = path.read_text().split()
    nv, nf = int(tok[1]), int(tok[2])
    v = np.array(tok[4:4 + 3 * nv], float).reshape(nv, 3)
    f = np.array(tok[4 + 3 * nv:4 + 3 * nv + 4 * nf], np.int64).reshape(nf, 4)
    assert (f[:, 0] == 3).all()
    return v, f[:, 1:]


def scaled(v: np.ndarray) -> np.ndarray:
    return (v - v.min(axis=0)) * (SIZE_MM / np.ptp(v, axis=0).max())


def tetrahedron():
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) * 60
    return v, np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])


def cube():
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float) * 80
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return v, np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])


def octahedron():
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float) * 70
    f = [(0, 2, 4), (2, 1, 4), (1, 3, 4), (3, 0, 4), (2, 0, 5), (1, 2, 5), (3, 1, 5), (0, 3, 5)]
    return v, np.array(f)


SOLIDS = {"tetrahedron": tetrahedron, "cube": cube, "octahedron": octahedron}


def mesh(name: str):
    if name in SOLIDS:
        return SOLIDS[name]()
    v, f = read_off(DATA / f"{name}.off")
    return scaled(v), f


def sorted_pair(e) -> tuple[int, int]:
    return (min(int(e[0]), int(e[1])), max(int(e[0]), int(e[1])))


def verify_piece(p, v3: np.ndarray, f3_all: np.ndarray, closed: bool = True) -> None:
    """Geometric facts of one piece, recomputed from its exported data only."""
    f3, f2 = np.asarray(p.faces_3d), np.asarray(p.faces_2d)
    assert f2.shape == (len(f3), 3, 2)
    nxt = [1, 2, 0]
    # edge lengths and winding
    len3 = np.linalg.norm(v3[f3[:, nxt]] - v3[f3], axis=2)
    len2 = np.linalg.norm(f2[:, nxt] - f2, axis=2)
    assert (np.abs(len2 - len3) <= TOL.congruence_rel * len3 + TOL.congruence_mm).all()
    a, b, c = f2[:, 0], f2[:, 1], f2[:, 2]
    area = 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
    assert (area < 0).all(), "every face must run counter-clockwise on the page (y down)"
    # edges: each mesh edge of the piece is exactly one of cut or fold; folds meet in 2D
    copies: dict[tuple[int, int], list] = {}
    for i, tri in enumerate(f3):
        for k in range(3):
            e = sorted_pair((tri[k], tri[nxt[k]]))
            lo_first = tri[k] == e[0]
            pts = (f2[i, k], f2[i, nxt[k]]) if lo_first else (f2[i, nxt[k]], f2[i, k])
            copies.setdefault(e, []).append((i, pts))
    cuts = [sorted_pair(e) for e in np.asarray(p.cuts).reshape(-1, 2)]
    folds = {sorted_pair(fd.edge): fd for fd in p.folds}
    assert len(set(cuts)) == len(cuts)
    assert not set(cuts) & set(folds)
    interior = {e for e, cs in copies.items() if len(cs) == 2}
    assert set(folds) <= interior
    if closed:
        assert set(cuts) | set(folds) == set(copies)
    for e in folds:
        (_, p0), (_, p1) = copies[e]
        assert max(np.linalg.norm(p0[0] - p1[0]), np.linalg.norm(p0[1] - p1[1])) <= TOL.edge_length_mm
    # one patch: the faces are connected through the folds
    parent = list(range(len(f3)))

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for e in folds:
        (i, _), (j, _) = copies[e]
        parent[find(i)] = find(j)
    assert len({find(i) for i in range(len(f3))}) == 1
    # fold kinds from the 3D dihedral (convex = mountain seen from outside)
    n = np.cross(v3[f3_all[:, 1]] - v3[f3_all[:, 0]], v3[f3_all[:, 2]] - v3[f3_all[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    face_of = {tuple(t): i for i, t in enumerate(f3_all.tolist())}
    for e, fd in folds.items():
        (i, _), (j, _) = copies[e]
        fi, fj = face_of[tuple(f3[i].tolist())], face_of[tuple(f3[j].tolist())]
        apex = v3[[x for x in f3_all[fj] if x not in e][0]]
        convex = float(np.dot(n[fi], apex - v3[e[0]])) <= 0
        angle = np.degrees(np.arccos(np.clip(np.dot(n[fi], n[fj]), -1, 1)))
        assert abs(fd.angle_deg - angle) < 1e-6
        if angle > TOL.flat_fold_deg:
            assert fd.kind == ("mountain" if convex else "valley")
    # tabs: attached to a copy of a cut edge, outside its face, at least the minimum height
    for t in p.tabs:
        e = sorted_pair(t.edge)
        poly = np.asarray(t.polygon)
        assert e in cuts
        attached = [pts for _, pts in copies[e]
                    if any(np.linalg.norm(poly[k] - pts[0]) < 1e-9 and np.linalg.norm(poly[k - 1] - pts[1]) < 1e-9
                           or np.linalg.norm(poly[k] - pts[1]) < 1e-9 and np.linalg.norm(poly[k - 1] - pts[0]) < 1e-9
                           for k in range(len(poly)))]
        assert attached, f"tab on {e} is not attached to a copy of its edge"
        q0, q1 = attached[0]
        d = (q1 - q0) / np.linalg.norm(q1 - q0)
        heights = np.abs((poly[:, 0] - q0[0]) * d[1] - (poly[:, 1] - q0[1]) * d[0])
        length = np.linalg.norm(q1 - q0)
        assert heights.max() >= min(MIN_TAB_MM, 0.5 * length) - 1e-6
        assert shapely.Polygon(poly).is_valid and shapely.Polygon(poly).area > 0.25 * length * heights.max()


def overlapping(polys: list[np.ndarray]) -> list[tuple[int, int, float]]:
    """All pairs of polygons whose interiors intersect by more than TOL.overlap_area_mm2 (shapely)."""
    shapes = np.array([shapely.Polygon(p) for p in polys], dtype=object)
    tree = shapely.STRtree(shapes)
    qi, ti = tree.query(shapes, predicate="intersects")
    keep = qi < ti
    area = shapely.area(shapely.intersection(shapes[qi[keep]], shapes[ti[keep]]))
    return [(int(i), int(j), float(a)) for i, j, a in zip(qi[keep], ti[keep], area, strict=True)
            if a > TOL.overlap_area_mm2]


def verify_net(pieces, v3, f3, closed: bool = True) -> Net:
    doc = Net([], pieces).to_json()
    net = Net.from_json(json.loads(json.dumps(doc)))
    tabs_all, cuts_all = [], set()
    for p_json, p in zip(net.pieces, pieces, strict=True):
        verify_piece(p_json, v3, f3, closed)
        polys = list(np.asarray(p_json.faces_2d)) + [np.asarray(t.polygon) for t in p_json.tabs]
        assert overlapping(polys) == []
        cuts_all |= {sorted_pair(e) for e in p_json.cuts}
        tabs_all += [(sorted_pair(t.edge), t.label) for t in p_json.tabs]
        # labels: a tab and the edge it glues to carry the same label (edge labels are not in the JSON)
        for t in p.tabs:
            assert p.edge_labels[sorted_pair(t.edge)] == t.label
    edges = [e for e, _ in tabs_all]
    assert sorted(edges) == sorted(cuts_all), "exactly one tab per cut edge"
    labels = [lab for _, lab in tabs_all]
    assert len(set(labels)) == len(labels) and all(lab.isdigit() for lab in labels)
    return net


SLOW = {"cat-702", "fish-950", "mannequin-1376", "seagull-462", "snail-574"}  # 178 to 1,299 iterations


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n
                                  for n in TAKAHASHI + list(SOLIDS)])
def test_unfolds_into_one_patch(name):
    v, f = mesh(name)
    result = unfold(v, f, name, seed=0, workers=2)  # the default iteration budget
    assert result.stats.n_patches == 1 and len(result.pieces) == 1
    assert result.stats.overlaps_final == 0
    piece = result.piece
    assert result.stats.n_cut_edges == len(piece.cuts) == len(piece.tabs)
    net = verify_net(result.pieces, v, f)
    assert check_net(net) == []


def canonical(result) -> str:
    """The net of an unfold as bytes to compare: the JSON export plus the edge labels (not exported)."""
    labels = [sorted((list(e), lab) for e, lab in p.edge_labels.items()) for p in result.pieces]
    return json.dumps([Net([], result.pieces).to_json(), labels])


@pytest.mark.slow  # three unfolds of a 216-face mesh, one with both cores busy: 30-60 s
def test_same_net_under_load_and_with_one_worker():
    """The net does not depend on the machine's load nor on the number of worker processes."""
    v, f = mesh("star-9split")  # needs more than SOLO_ITERATIONS, so the second stream runs
    a = unfold(v, f, "star", seed=0, workers=2)
    assert a.stats.iterations > SOLO_ITERATIONS and a.stats.n_patches == 1
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]  # both cores
    try:
        b = unfold(v, f, "star", seed=0, workers=2)
        assert all(h.poll() is None for h in hogs), "the busy loops ran during the whole unfold"
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    c = unfold(v, f, "star", seed=0, workers=1)
    assert canonical(a) == canonical(b) == canonical(c)
    assert (a.stats.iterations, a.stats.stream) == (b.stats.iterations, b.stats.stream) \
        == (c.stats.iterations, c.stats.stream)
    pre = prefix_labels(a.piece, "B")
    assert all(t.label == "B" + s.label for t, s in zip(pre.tabs, a.piece.tabs, strict=True))
    assert set(pre.edge_labels.values()) == {"B" + x for x in a.piece.edge_labels.values()}


def test_forced_fallback_gives_valid_patches():
    """A tiny iteration budget forces the split: overlap-free patches, one tab per cut edge, congruent
    faces, and the net (alone and laid out on pages) passes the independent check."""
    v, f = mesh("snail-574")  # needs well over a hundred iterations
    result = unfold(v, f, "snail", seed=0, workers=2, max_iterations=8)
    pieces = result.pieces
    assert result.stats.n_patches == len(pieces) > 1
    assert [p.name for p in pieces] == [f"snail.{i + 1}" for i in range(len(pieces))]
    assert sorted(map(tuple, np.concatenate([p.faces_3d for p in pieces]).tolist())) \
        == sorted(map(tuple, f.tolist())), "every face in exactly one patch"
    nxt = [1, 2, 0]
    for p in pieces:
        f3, f2 = np.asarray(p.faces_3d), np.asarray(p.faces_2d)
        sides3 = np.linalg.norm(v[f3[:, nxt]] - v[f3], axis=2)
        sides2 = np.linalg.norm(f2[:, nxt] - f2, axis=2)
        assert (np.abs(sides2 - sides3) <= TOL.congruence_rel * sides3 + TOL.congruence_mm).all(), "2D faces congruent"
        polys = list(f2) + [t.polygon for t in p.tabs]
        assert overlapping(polys) == [], f"{p.name} overlaps itself"
    net = verify_net(pieces, v, f, closed=False)  # each patch connected, tabs attached, one tab per cut edge
    patch_of = {tuple(t): k for k, p in enumerate(pieces) for t in np.asarray(p.faces_3d).tolist()}
    edge_patches: dict[tuple[int, int], set] = {}
    for t, k in patch_of.items():
        for i in range(3):
            edge_patches.setdefault(sorted_pair((t[i], t[nxt[i]])), set()).add(k)
    between = {e for e, ks in edge_patches.items() if len(ks) == 2}
    assert between, "the patches share edges"
    for p in pieces:  # an edge between two patches is a cut in both
        own = {e for t in np.asarray(p.faces_3d).tolist() for e in (sorted_pair((t[i], t[nxt[i]])) for i in range(3))}
        assert own & between <= {sorted_pair(e) for e in p.cuts}
    assert check_net(net) == []
    laid = layout(pieces, "A4", None, SIZE_MM, seed=0)
    assert check_net(laid) == []
    again = unfold(v, f, "snail", seed=0, workers=1, max_iterations=8)
    assert canonical(again) == canonical(result), "the fallback does not depend on the workers either"
    # the checker sees the patches as one piece: a lost tab, or a patch missing, is reported
    broken = [dataclasses.replace(p) for p in pieces]
    k = next(i for i, p in enumerate(broken) if p.tabs)
    lost = broken[k].tabs[0]
    broken[k] = dataclasses.replace(broken[k], tabs=broken[k].tabs[1:])
    assert any(f"cut edges without a tab: {_pair(lost.edge)}" in m for m in check_net(Net([], broken)))
    assert any("not shared by exactly two faces" in m for m in check_net(Net([], pieces[:-1])))


def _pair(e) -> str:
    a, b = sorted_pair(e)
    return f"({a}, {b})"


def test_budget_zero_splits_the_initial_tree():
    v, f = mesh("bunny-348")
    result = unfold(v, f, "bunny", seed=0, workers=1, max_iterations=0)
    assert result.stats.n_patches == len(result.pieces) > 1 and result.stats.iterations == 0
    verify_net(result.pieces, v, f, closed=False)
    assert check_net(Net([], result.pieces)) == []


def test_open_mesh_is_rejected_with_its_holes_unless_allowed():
    v, f = cube()
    with pytest.raises(MeshError, match="2 holes"):
        mesh_graph(v, f[4:])  # two opposite squares removed
    with pytest.raises(MeshError, match="1 hole "):
        unfold(v, f[1:], "open")
    r = unfold(v, f[1:], "open", allow_open=True, workers=1)
    assert len(r.pieces) == 1
    verify_piece(Net.from_json(Net([], r.pieces).to_json()).pieces[0], v, f[1:], closed=False)


def test_non_manifold_and_degenerate_faces_are_named():
    v, f = tetrahedron()
    v2 = np.vstack([v, [[0.0, 0.0, 90.0]]])
    with pytest.raises(MeshError, match=r"non-manifold.*faces 0, 1, 4"):
        mesh_graph(v2, np.vstack([f, [[0, 1, 4]]]))
    v3 = np.vstack([v, (v[0] + v[1]) / 2])
    with pytest.raises(MeshError, match=r"degenerate.*: 4"):
        mesh_graph(v3, np.vstack([f, [[0, 1, 4]]]))
    with pytest.raises(MeshError, match="inward"):
        mesh_graph(v, f[:, ::-1])


def test_overlap_test_is_exact_against_shapely():
    """Separating-axis depths agree with shapely's intersection areas, touching pairs do not count."""
    rng = np.random.default_rng(7)
    tri = rng.random((3000, 3, 2)) * 10
    d1, d2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    clockwise = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0] < 0
    tri[clockwise] = tri[clockwise][:, ::-1]
    q = as_quads(tri)
    a, b = q[0::2], q[1::2]
    eps = touch_depth(q)
    ours = depths(a, frames(a), b, frames(b)) > eps
    area = shapely.area(shapely.intersection(shapely.polygons(a[:, :3]), shapely.polygons(b[:, :3])))
    clear = (area > 1e-3) | (area == 0)
    assert (ours[clear] == (area[clear] > 0)).all()
    # touching along an edge or at a corner is not an overlap; a fan folding over itself is
    base = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 8.0]])
    below = np.array([[10.0, 0.0], [0.0, 0.0], [5.0, -8.0]])
    corner = np.array([[10.0, 0.0], [20.0, 0.0], [15.0, 8.0]])
    over = np.array([[0.0, 0.0], [9.0, 2.0], [2.0, 9.0]])  # shares only vertex 0 with base, overlaps it
    for other, expect in ((below, False), (corner, False), (over, True)):
        pa, pb = as_quads(base[None]), as_quads(other[None])
        assert bool(depths(pa, frames(pa), pb, frames(pb))[0] > eps) is expect


def test_net_check_overlap_area_of_convex_pairs():
    """The check's second opinion on GEOS: two faces of a fallback patch of mannequin-1376 that meet along a
    fold, their shared corner a rounding apart (GEOS 3.14 said they overlap by 53.9 mm^2), touch only."""
    a = np.array([[33.97317469456061, 11.693353868234738], [47.02745084662138, 13.144387535648121],
                  [40.66467721071058, 0.5825170626226139]])
    b = np.array([[40.66467721071058, 0.582517062622621], [47.02745084662138, 13.144387535648121],
                  [48.945728040005406, 0.0]])
    assert convex_overlap_area(a, b) <= TOL.overlap_area_mm2
    rng = np.random.default_rng(3)
    for _ in range(200):
        p, q = rng.random((3, 2)) * 10, rng.random((4, 2)) * 10
        q = np.array(shapely.convex_hull(shapely.MultiPoint(q)).exterior.coords)[:-1]
        assert abs(convex_overlap_area(p, q) - shapely.Polygon(p).intersection(shapely.Polygon(q)).area) < 1e-9


def test_fold_kinds_of_a_cube_are_mountains():
    v, f = cube()
    angle, convex = fold_angles(mesh_graph(v, f))
    assert np.allclose(np.sort(angle)[:6], 0.0) and np.allclose(np.sort(angle)[6:], 90.0)
    assert convex[angle > 45].all() and (angle > 45).sum() == 12


def _search(name: str, seed: int = 0):
    """Mesh topology, leaf counter, a minimum spanning fold tree and a search factory for a mesh."""
    v, f = mesh(name)
    g = mesh_graph(v, f, name)
    shaper = TabShaper(g, TabSpec())
    leaves = LeafCounter(g, leaf_fit(shaper))
    rng = np.random.default_rng(seed)
    fold = kruskal(g, -g.lengths + rng.random(g.n_edges))
    return g, leaves, fold, lambda fold: CutTreeSearch(g, shaper, touch_depth(as_quads(g.face_local)), fold,
                                                       rng, leaves=leaves)


def test_leaf_repair_removes_bad_leaves_and_keeps_a_spanning_tree():
    g, leaves, fold, _ = _search("sphere-162")
    assert leaves.count(fold) > 0  # a smooth sphere's minimum spanning tree has slits too thin for tabs
    fixed = repair_leaves(g, fold, leaves, np.random.default_rng(0))
    assert leaves.count(fixed) == 0
    assert fixed.sum() == g.n_faces - 1
    tree_order(g, fixed)  # raises unless the folds span the faces


def test_incremental_search_state_matches_a_full_recount():
    g, _, fold, make = _search("horse-312")
    search = make(fold)
    for _ in range(25):
        if not search.energy:
            break
        search.step()
        pairs, blocked = {tuple(sorted(p)) for p in search.pairs.tolist()}, search.blocked.copy()
        search.rebuild()
        assert {tuple(sorted(p)) for p in search.pairs.tolist()} == pairs
        assert (search.blocked == blocked).all()
