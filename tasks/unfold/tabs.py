"""Glue tabs: trapezoids on one 2D copy of each cut edge that shrink (and flip side) to fit.

A tab lies outside the face side it is glued to: its base is that side, its top is parallel to it at
height `h`, and its base angles are at most the level's angle. Near each end it must also stay inside
the free wedge between the side and the next cut edge around that corner (the wedge's exterior angle
`phi` is a property of the cut set alone: 360 degrees minus the face angles between the two cuts). A
wedge bounded by two cut edges is shared by up to two tabs, each taking at most `SHARE` of it; at a
leaf of the cut tree (one cut edge at the vertex) the wedge is a slit of the vertex's angle deficit and
the single tab may take `LEAF` of it. When the capped angles make the tab pointed, it becomes a
triangle; it is never lower than the smallest level's height, except on edges shorter than 4 mm (with
the default 2 mm), where it is at least half the edge. Where the caps do not allow that height,
the search uses a steep uncapped tab, which usually overlaps a neighbour until the tree changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nestcraft.tasks.unfold.meshgraph import MeshGraph
from nestcraft.tasks.unfold.overlap import boxes, cross_overlaps, depths, frames, self_candidates

SHARE = 0.45  # fraction of a two-cut wedge one tab may take at its corner (two tabs leave a gap)
LEAF = 0.95  # fraction of a leaf slit the tab may take
STEEPEST_DEG = 70.0  # steepest base angle of a tab
SHORT_RATIO = 0.5  # on edges shorter than min height / SHORT_RATIO, tabs are at least this times the edge


@dataclass(frozen=True)
class TabSpec:
    """Tab levels, largest first: heights in mm at print scale and base angles in degrees.

    The defaults give a 7 mm tab with 50 degree sides, shrinking to 2 mm with 30 degree sides.
    """

    heights_mm: tuple[float, ...] = (7.0, 5.5, 4.0, 3.0, 2.0)
    angles_deg: tuple[float, ...] = (50.0, 45.0, 40.0, 35.0, 30.0)

    def __post_init__(self):
        if len(self.heights_mm) != len(self.angles_deg) or not self.heights_mm:
            raise ValueError("TabSpec needs one angle per height")
        if min(self.heights_mm) <= 0 or not all(0 < a < 90 for a in self.angles_deg):
            raise ValueError("TabSpec heights must be > 0 and angles in (0, 90) degrees")

    @property
    def min_height_mm(self) -> float:
        return min(self.heights_mm)


def tab_quads(a: np.ndarray, b: np.ndarray, h: np.ndarray, cot_a: np.ndarray, cot_b: np.ndarray) -> np.ndarray:
    """Tab polygons `(N, 4, 2)` on bases `a -> b (N, 2)`, on the right of the base (outside a CCW face).

    `h` is the height and `cot_a, cot_b` the cotangents of the base angles at a and b. When the two
    insets exceed the base, the tab is the triangle with those base angles (apex repeated). Corners run
    b, a, a', b' (counter-clockwise, like the faces).
    """
    d = b - a
    length = np.linalg.norm(d, axis=1)
    d = d / length[:, None]
    n = np.stack([d[:, 1], -d[:, 0]], axis=1)
    apex = length / (cot_a + cot_b)
    pointed = h >= apex  # a triangle of the apex height, its top corner exactly repeated
    h = np.minimum(h, apex)
    top_a = a + h[:, None] * n + (h * cot_a)[:, None] * d
    top_b = np.where(pointed[:, None], top_a, b + h[:, None] * n - (h * cot_b)[:, None] * d)
    return np.stack([b, a, top_a, top_b], axis=1)


def apex_height(length: np.ndarray, h: np.ndarray, cot_a: np.ndarray, cot_b: np.ndarray) -> np.ndarray:
    """Height of the tab `tab_quads` draws: `h`, or lower when the base angles make it a triangle."""
    return np.minimum(h, length / (cot_a + cot_b))


def output_polygon(quad: np.ndarray) -> np.ndarray:
    """A tab quad `(4, 2)` without a repeated apex: `(4, 2)` or `(3, 2)`."""
    if np.linalg.norm(quad[2] - quad[3]) <= 1e-9 * max(1.0, float(np.abs(quad).max())):
        return quad[:3].copy()
    return quad.copy()


class TabShaper:
    """Wedge angles at tab corners (from the cut set) and the tab shapes that fit them, for one mesh.

    Each vertex's faces are kept in their cyclic order (its fan): face `i` lies between fan edges `i`
    and `i + 1`. For a cut set, the faces between two consecutive cut edges of the fan stay together
    in the patch; the wedge left outside them is shared by the tab of the first cut edge on the fan's
    first face and the tab of the second cut edge on the last face.
    """

    def __init__(self, g: MeshGraph, spec: TabSpec):
        self.g, self.spec = g, spec
        f, v = g.faces, g.vertices
        ang = np.zeros((g.n_faces, 3))
        for k in range(3):
            p, q = v[f[:, (k + 1) % 3]] - v[f[:, k]], v[f[:, (k + 2) % 3]] - v[f[:, k]]
            cos = np.einsum("ij,ij->i", p, q) / (np.linalg.norm(p, axis=1) * np.linalg.norm(q, axis=1))
            ang[:, k] = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
        self.cot_levels = 1.0 / np.tan(np.radians(np.asarray(spec.angles_deg, float)))
        self.cot_steep = 1.0 / np.tan(np.radians(STEEPEST_DEG))
        self.fans = _fans(g, ang)

    def side(self, e: int, f: int) -> int:
        """Index (0 or 1) of face f among the two faces of edge e."""
        return 0 if self.g.edge_faces[e, 0] == f else 1

    def vertex_caps(self, v: int, fold, toggled: tuple[int, ...] = (),
                    share: float = SHARE) -> list[tuple[int, int, int, float]]:
        """Base-angle caps of the tab corners at vertex v: `(edge, side, end, cap_deg)` per corner.

        `end` is 0 when v is where the owner face's side starts (corner a), 1 where it ends (corner b).
        `toggled` edges are read with their fold state flipped (to evaluate a move before making it);
        `share` is the fraction of a two-cut wedge each tab may take.
        """
        faces, edges, angles, closed = self.fans[v]
        cuts = [i for i, e in enumerate(edges) if (not fold[e]) != (e in toggled)]
        if not cuts:
            return []
        out = []
        d = len(faces)
        pairs = zip(cuts, cuts[1:] + [cuts[0] + d], strict=True) if closed else zip(cuts[:-1], cuts[1:], strict=True)
        for p, q in pairs:
            theta = sum(angles[i % d] for i in range(p, q))
            leaf = closed and len(cuts) == 1
            cap = max(360.0 - theta, 0.0) * (LEAF if leaf else share)
            first, last = faces[p % d], faces[(q - 1) % d]
            e_p, e_q = edges[p % d] if closed else edges[p], edges[q % d] if closed else edges[q]
            out.append((e_q, self.side(e_q, last), 0, cap))
            out.append((e_p, self.side(e_p, first), 1, cap))
        return out

    def all_caps(self, fold, share: float = SHARE) -> np.ndarray:
        """Caps `(E, 2, 2)` degrees [edge, side, end] for the cut set `~fold` (0 where unused)."""
        caps = np.zeros((self.g.n_edges, 2, 2))
        for v in range(len(self.fans)):
            for e, s, end, cap in self.vertex_caps(v, fold, share=share):
                caps[e, s, end] = cap
        return caps

    def quads(self, edges, sides, face_xy, caps, level: int, strict: bool = False) -> np.ndarray:
        """Tabs `(N, 4, 2)` of `edges` on their face `sides (N,)`, at a level, base angles capped.

        `face_xy (N, 3, 2)` are the owner faces' corners and `caps (N, 2)` the caps at a and b in
        degrees. If the level's angles (capped) make the tab lower than `min_height`, steeper angles (up
        to `STEEPEST_DEG`, still capped) are used; if that is still too low, the caps are ignored (the
        tab then reaches into its neighbours' wedges and the search has to make room), or with
        `strict`, NaN corners are returned.
        """
        g = self.g
        edges, sides = np.asarray(edges, np.int64), np.asarray(sides, np.int64)
        k = g.edge_corners[edges, sides]
        idx = np.arange(len(edges))
        a, b = face_xy[idx, k], face_xy[idx, (k + 1) % 3]
        length = g.lengths[edges]
        h = np.full(len(edges), self.spec.heights_mm[level])
        need = self.min_height(length) - 1e-9
        with np.errstate(divide="ignore"):
            cot_cap = 1.0 / np.tan(np.radians(np.clip(caps, 0.0, 90.0)))
        cot = np.maximum(cot_cap, self.cot_levels[level])
        low = apex_height(length, h, cot[:, 0], cot[:, 1]) < need
        cot = np.where(low[:, None], np.maximum(cot_cap, self.cot_steep), cot)
        still = apex_height(length, h, cot[:, 0], cot[:, 1]) < need
        cot = np.where(still[:, None], self.cot_steep, cot)
        quads = tab_quads(a, b, h, cot[:, 0], cot[:, 1])
        if strict:
            quads[still] = np.nan
        return quads

    def fits(self, edges: np.ndarray, caps: np.ndarray) -> np.ndarray:
        """Whether the smallest tab of `edges` reaches its minimum height within `caps (N, 2)`: (N,) bool.

        A cut edge whose tab fits on neither side is *blocked*: only a change of the tree frees it.
        """
        length = self.g.lengths[np.asarray(edges, np.int64)]
        with np.errstate(divide="ignore"):
            cot = np.maximum(1.0 / np.tan(np.radians(np.clip(caps, 0.0, 90.0))), self.cot_steep)
        return length / (cot[:, 0] + cot[:, 1]) >= self.min_height(length) - 1e-9

    def min_height(self, length: np.ndarray) -> np.ndarray:
        """Smallest tab height on edges of `length`: the smallest level's, but at most `SHORT_RATIO`
        times the edge (a 2 mm spike on a 1 mm edge would be useless and in every neighbour's way)."""
        return np.minimum(self.spec.min_height_mm, SHORT_RATIO * np.asarray(length))


def _fans(g: MeshGraph, angle: np.ndarray) -> list[tuple[list[int], list[int], list[float], bool]]:
    """Per vertex: faces in fan order, fan edges (face i between edges i and i+1), face angles, closed.

    Walking forward leaves each face through its side that starts at the vertex. A closed fan has as
    many edges as faces; an open one (mesh boundary) starts and ends with a boundary edge.
    """
    cross_face = np.full((g.n_faces, 3), -1, np.int64)
    cross_side = np.full((g.n_faces, 3), -1, np.int64)
    two = np.flatnonzero(g.interior)
    for s in range(2):
        cross_face[g.edge_faces[two, s], g.edge_corners[two, s]] = g.edge_faces[two, 1 - s]
        cross_side[g.edge_faces[two, s], g.edge_corners[two, s]] = g.edge_corners[two, 1 - s]
    cf, cs, fe, faces = cross_face.tolist(), cross_side.tolist(), g.face_edges.tolist(), g.faces.tolist()
    start = [-1] * len(g.vertices)
    for fi in range(g.n_faces - 1, -1, -1):
        for c in range(3):
            start[faces[fi][c]] = fi
    fans = []
    for v, f0 in enumerate(start):
        if f0 < 0:
            fans.append(([], [], [], True))
            continue
        f, c = f0, faces[f0].index(v)
        while True:  # walk backwards to the first face of an open fan (or once around a closed one)
            h = cf[f][(c + 2) % 3]
            if h < 0 or h == f0:
                break
            f, c = h, cs[f][(c + 2) % 3]
        first = f
        fan_f, fan_e, fan_a = [], [fe[f][(c + 2) % 3]], []
        while True:
            fan_f.append(f)
            fan_a.append(float(angle[f][c]))
            fan_e.append(fe[f][c])
            h = cf[f][c]
            if h < 0 or h == first:
                break
            f, c = h, (cs[f][c] + 1) % 3
        closed = h == first
        fans.append((fan_f, fan_e[:-1] if closed else fan_e, fan_a, closed))
    return fans


def grow_tabs(face_polys: np.ndarray, probes: np.ndarray, candidates: np.ndarray, eps: float) -> np.ndarray:
    """Pick each tab's largest candidate that fits, greedily in edge order.

    Parameters
    ----------
    face_polys : (F, 4, 2) faces of the patch.
    probes : (C, 4, 2) the tabs of the search (overlap-free together with the faces).
    candidates : (C, M, 4, 2) alternatives per cut edge, preferred first (NaN = unusable).
    eps : touch depth of the overlap test.

    Returns
    -------
    choice : (C,) int64, index into candidates, or M for the probe; the result stays overlap-free.
    """
    c, m = candidates.shape[:2]
    if c == 0:
        return np.zeros(0, np.int64)
    cand = np.concatenate([candidates, probes[:, None]], axis=1).reshape(-1, 4, 2)  # row = edge*(m+1)+i
    usable = np.isfinite(cand).all(axis=(1, 2))
    idx = np.flatnonzero(usable)
    hits_face = np.ones(len(cand), bool)
    hits_face[idx] = False
    ff = cross_overlaps(cand[idx], face_polys, eps, fb=frames(face_polys))
    hits_face[idx[ff[:, 0]]] = True
    hits_face[np.arange(c) * (m + 1) + m] = False  # the probes fit by construction
    free = np.flatnonzero(~hits_face)
    edge_of = np.arange(len(cand)) // (m + 1)
    tt = free[self_candidates(boxes(cand[free]))]
    tt = tt[edge_of[tt[:, 0]] != edge_of[tt[:, 1]]]  # alternatives of one edge never coexist
    fr = frames(cand[tt.reshape(-1)])
    i, j = np.arange(0, 2 * len(tt), 2), np.arange(1, 2 * len(tt), 2)
    tt = tt[depths(cand[tt[:, 0]], fr[i], cand[tt[:, 1]], fr[j]) > eps]
    conflicts: list[list[int]] = [[] for _ in range(len(cand))]
    for i, j in tt.tolist():
        conflicts[i].append(j)
        conflicts[j].append(i)
    current = np.arange(c) * (m + 1) + m
    selected = np.zeros(len(cand), bool)
    selected[current] = True
    for e in range(c):
        selected[current[e]] = False
        for q in range(e * (m + 1), (e + 1) * (m + 1)):
            if not hits_face[q] and not any(selected[o] for o in conflicts[q]):
                current[e] = q
                break
        selected[current[e]] = True
    return current - np.arange(c) * (m + 1)


def leaf_fit(shaper: TabShaper) -> np.ndarray:
    """Whether each edge can be the only cut at each of its ends: `(E, 2) bool` [edge, end vertex].

    At a leaf of the cut tree the edge's two copies enclose a slit of the vertex's angle deficit, and the
    tab must fit in it: a triangle of base L with base angles LEAF * deficit and `STEEPEST_DEG` reaches
    `L / (cot(LEAF * deficit) + cot(STEEPEST_DEG))`, which must be at least the edge's smallest tab
    height. Boundary vertices of an open mesh always fit (their wedge is not a slit).
    """
    g = shaper.g
    deficit = np.array([360.0 - sum(fan[2]) if fan[3] else 360.0 for fan in shaper.fans])
    cap = np.radians(np.clip(LEAF * deficit[g.edges], 1e-9, 89.0))
    reach = g.lengths[:, None] / (1.0 / np.tan(cap) + shaper.cot_steep)
    return reach >= shaper.min_height(g.lengths)[:, None] - 1e-9
