"""Cutting step (paper step e): a plane through the inner level's centre cuts the envelope into pieces.

The envelope is the outer papermesh minus its children. Each cavity is the child grown by a small gap
(at least the paper's gap, `min_gap_mm` from tasks/nesting/paper.py: two sheets and a glue film; without a
paper thickness CAVITY_GAP_FRAC of the clearance) so that the child lies strictly inside it and comes out
freely; the
children are strictly inside the outer, so the envelope's surface is the outer surface plus the inverted
cavity surfaces and the cut can be done surface by surface (`cut_section`): each gets the plane section
as a sharp rim and a quality repair that keeps the rim on the plane. The cap, the section of the
envelope, is triangulated once from the rim loops (`cap`) and shared by both sides with opposite
orientations. A piece is the part of every surface on one side plus the cap: a bowl of genus 0.
manifold3d (boolean and `split_by_plane`) gives the reference volumes the pieces are checked against.

A small child's papermesh is coarse (8 to 40 faces) and its cavity hugs it within a fraction of a
millimetre, so the repair often cannot clean the slivers the plane leaves there: every change to so coarse
a surface moves it by millimetres, into the child. When a plane fails, `attempts.cut_plane` cuts it again
with convex cavities: each child's convex hull, grown by the gap, where that hull has valid faces and
clears the outer and the other cavities. A convex cavity has larger, better-shaped faces to cut (hulls of
these children keep angles of 15 to 20 degrees), fills the child's hollows, and lets it lift straight out.
A hull whose near-flat quads were split into slivers gets a quality repair (flips) first.

A cavity's rim repair may move it up to `tol.cavity_fidelity_mm` (1.5 mm) from the grown cavity, further
than the outer's own fidelity (1 % of its size) allows the outer: a cavity need not stay close to a
structure, only hold its child, and the keep-outs still keep every repaired face half a gap from the
child, the outer and the other cavities. The Colin27 brain, around its three nuclei and two hippocampi,
was cut only with this slack (its closest cavity rims reached 9.3 degrees and 2.15 mm edges within the
outer's fidelity).

No cavity vertex moves more than ROOM_SHARE of its child vertex's distance to the outer (`grow_cavities`): where
a child touches its parent its cavity hugs it there and keeps the full gap elsewhere (halving the whole gap
left the fsaverage pial 0.25 mm instead of 0.5 mm from its cavity). Two cavities that meet, or one that still
meets the outer, have their gaps halved, even below the paper's. A piece holding under MIN_PIECE_SHARE of the
level's volume is a sliver (a 4-face, 31 mm3 bottom.2 there), refused like an invalid piece so the next plane
is tried. With a paper
thickness, a plane that fails with grown and with convex cavities is tried a third time with cavities never
grown by less than the paper's gap, and siblings whose cavities then come closer than the parent's two walls
share one (`shared_cavity`): no paper wall fits between them, and the cap strip between two rims that close
cannot be triangulated within the limits. Planes that cut some child near its tip are tried last
(`even_first`): such a child sits in a shallow bowl of the bottom piece and tilts out of it when opened.

Growing a coarse child can leave it poking through its cavity at a saddle vertex; `bulge_where_crossed`
lifts the cavity there. When the plane through the centre would miss a child or clip only its tip (children
at different depths along the view), `plane_point` slides it along its normal to cut every child evenly.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Callable
from dataclasses import dataclass

import manifold3d as m3d
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from nestcraft.errors import BudgetError, MeshError, NestingError, Stopped
from nestcraft.geometry.distance import closest_on_triangles
from nestcraft.geometry.measure import face_normals, triangle_angles
from nestcraft.geometry.solids import to_manifold
from nestcraft.meshcheck import MeshReport, mesh_report, papermesh_problems
from nestcraft.tasks.cut.cap import plane_basis, triangle_quality, triangulate_cap
from nestcraft.tasks.cut.rim import Limits, Reference
from nestcraft.tasks.cut.section import Section, insert_section, repair_section, slide_rim_vertex, split_rim_edge
from nestcraft.tasks.cut.shared_cavity import share_cavities
from nestcraft.tasks.nesting.fit import min_distance
from nestcraft.tasks.nesting.paper import walls_mm
from nestcraft.tasks.nesting.proximity import point_mesh_distance, winding_number
from nestcraft.tasks.papermesh.quality import enforce_quality
from nestcraft.tasks.papermesh.refine import closest_faces
from nestcraft.tasks.papermesh.shrinkwrap import sample_surface
from nestcraft.tolerances import TOL

CAVITY_GAP_FRAC = 0.35  # a cavity is its child grown by at least this share of the clearance (no paper given)
GAP_SHARE = 0.4  # ... and up to this share of the child's distance to the outer and its siblings
MAX_GAP_MM = 1.0  # ... but at most this (paper and glue take ~0.5 mm; more lets the child rattle)
THIN_SHARE = 0.1  # ... and this share of the child's thinnest extent: a thin child (a lens) standing in a
# V-shaped cavity drops gap / sin(half its edge angle) before it wedges, several mm for a wide gap
KEEP_OUT_FRAC = 0.5  # repaired faces keep this share of the gap from the child (cavity) or cavities (outer)
LIMIT_MARGIN = 1.001  # the repair aims this much above the angle and edge limits (rounding)

FACE_FACTOR = 2.0  # a piece with more faces than this many face budgets gets a note
MAX_CAP_ROUNDS = 12  # rounds of rim adjustments (slides, splits) for a cap that misses the limits
GAP_HALVINGS = 3  # a cavity that meets the outer or a sibling's cavity is grown again with half the gap, this often
CAVITY_MEMO = 16  # levels whose cavities are kept per process
BULGE_ROUNDS = 10  # pushes of a grown cavity where its child still pokes through, per way of pushing
BULGE_TOUCH = 1e-3  # a cavity face within this share of the gap of the poking region is one it crosses
HULL_SLACK = 0.5  # a convex cavity's quality repair may move it this share of the gap towards the child
HULL_SAMPLES = 4000  # points on a convex cavity that its quality repair keeps close to
HULL_MOVE = 10.0  # cap on a vertex move (in gaps) when a convex cavity is grown
HULL_ROOM = (0.0, 1 / 6, 1 / 3)  # extra growth of a convex cavity that its repair may spend, in shares of the
# cavity fidelity (at most 0.5 mm of the 1.5 mm), tried in turn
CENTRE_SHARE = 0.15  # the plane through the level's centre is kept if it leaves this share of every child on each side
SPLIT_MIN = 2.2  # only rim edges longer than this many min edges are split
MIN_PIECE_SHARE = 0.005  # a piece holding less of the level's volume is a sliver, not a model part
ROOM_SHARE = 0.3  # a cavity vertex moves at most this share of its child vertex's distance to the outer (0.5
# brought the cavity within 0.025 mm of the outer where the child touches it)


@dataclass(frozen=True)
class CutPlane:
    """The plane n . x = offset through `point`; `normal` points to the top side."""

    normal: np.ndarray  # (3,) float64, unit
    point: np.ndarray  # (3,) float64
    offset: float


@dataclass(frozen=True)
class CutPiece:
    """One closed piece of a cut level."""

    name: str  # "top" (+normal side), "bottom", "top.2", ... for further solids on a side
    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64, outward
    source: np.ndarray  # (F,) int64: -1 cap, 0 outer surface, k + 1 the cavity of child k
    report: MeshReport

    @property
    def cap(self) -> np.ndarray:
        """(F,) bool: faces of the planar cap."""
        return self.source < 0


@dataclass(frozen=True)
class CutResult:
    """The pieces of a level cut by one plane, and what was measured on the way."""

    pieces: tuple[CutPiece, ...]  # top pieces first, each side by decreasing volume
    plane: CutPlane
    cavities: tuple[tuple[np.ndarray, np.ndarray], ...]  # per child: the child grown by the gap (V, F), outward
    envelope_volume: float  # outer minus cavities (manifold3d), which the pieces' volumes add up to
    notes: tuple[str, ...]  # what the repair did, volumes against manifold3d's split, face counts


def grow(vertices: np.ndarray, faces: np.ndarray, gap: float, iterations: int = 60, max_move: float = 3.0
         ) -> np.ndarray:
    """(V, 3) vertices moved outward so that every incident face plane moves by at least `gap`.

    Each vertex's move x starts along its angle-weighted normal and is corrected by cyclic projection onto
    the half-spaces fn . x >= gap of its incident faces (Kaczmarz), so sharp ridges and saddles, where a
    single normal would move some face inward, still move every face out; moves are capped at `max_move`
    x gap (spikes of a coarse child would otherwise reach far).
    """
    V = np.asarray(vertices, float)
    F = np.asarray(faces, np.int64)
    fn = face_normals(V, F)
    w = np.nan_to_num(triangle_angles(V, F), nan=0.0)
    nv = np.zeros_like(V)
    for k in range(3):
        np.add.at(nv, F[:, k], w[:, k, None] * fn)
    nv /= np.maximum(np.linalg.norm(nv, axis=1, keepdims=True), 1e-300)
    x = gap * nv
    corner_v = F.reshape(-1)
    corner_n = np.repeat(fn, 3, axis=0)
    for _ in range(iterations):
        short = gap - np.einsum("ij,ij->i", corner_n, x[corner_v])
        if short.max() <= 1e-9 * gap:
            break
        fix = np.zeros_like(x)
        count = np.zeros(len(V))
        bad = short > 0
        np.add.at(fix, corner_v[bad], short[bad, None] * corner_n[bad])
        np.add.at(count, corner_v[bad], 1.0)
        x += fix / np.maximum(count, 1.0)[:, None]
    length = np.linalg.norm(x, axis=1, keepdims=True)
    x *= np.minimum(1.0, max_move * gap / np.maximum(length, 1e-300))
    return V + x


def cavity_gaps(outer_V, outer_F, kids, mm_per_unit: float, tol=TOL, min_gap_mm: float | None = None
                ) -> list[float]:
    """Per child, the gap (model units) between it and its cavity: GAP_SHARE of its distance to the outer
    and to its siblings, at most THIN_SHARE of its thinnest extent, within [min_gap_mm (the paper's gap;
    CAVITY_GAP_FRAC x clearance when None), max(MAX_GAP_MM, min_gap_mm)]. A wider gap lets the rim's chords
    (>= the minimum edge) cross a small, curved child's cavity without reaching the child."""
    lo_mm = CAVITY_GAP_FRAC * tol.clearance_mm if min_gap_mm is None else min_gap_mm
    lo, hi = lo_mm / mm_per_unit, max(MAX_GAP_MM, lo_mm) / mm_per_unit
    out = []
    for k, (V, F) in enumerate(kids):
        d = min([min_distance(V, F, outer_V, outer_F)] + [min_distance(V, F, *o) for j, o in enumerate(kids) if j != k])
        X = V - V.mean(axis=0)
        thin = float(np.ptp(X @ np.linalg.eigh(X.T @ X)[1][:, 0]))  # extent along the least-spread axis
        out.append(float(np.clip(min(GAP_SHARE * d, THIN_SHARE * thin), lo, hi)))
    return out


def bulge_where_crossed(V: np.ndarray, F: np.ndarray, G: np.ndarray, gap: float, rounds: int = BULGE_ROUNDS
                        ) -> np.ndarray:
    """Cavity vertices `G` (the child V, F grown by `gap`) pushed out where the child still pokes through,
    at most `rounds` pushes; `G` itself if that never clears.

    At a saddle vertex whose faces face more than a hemisphere, no move puts every incident face a gap out,
    and a grown face can dip into the child near it (slivers of 0.001-1 mm3 on 18-60-face nuclei and
    hemispheres). First only the cavity faces that the child crosses are lifted, half a gap a round along the
    normals of the child's faces that poke out; if that does not clear it, every cavity vertex within an
    incident edge length of the crossing goes a gap further along its own move, a round.
    """
    child = to_manifold(V, F, "child")
    fn = face_normals(V, F)
    reach = np.zeros(len(V))
    np.maximum.at(reach, F.reshape(-1), np.repeat(np.linalg.norm(V[F] - V[F][:, [1, 2, 0]], axis=2).max(axis=1), 3))

    def crossing(X: np.ndarray) -> np.ndarray:
        poke = np.asarray((child - to_manifold(X, F, "cavity")).to_mesh64().vert_properties, float)[:, :3]
        return poke if len(poke) else V[[int(np.argmin(np.linalg.norm(X - V, axis=1)))]]  # touching only

    def lift_faces(X: np.ndarray, poke: np.ndarray) -> None:
        d = _point_face_distances(poke, X[F])
        hit = np.unique(F[(d <= BULGE_TOUCH * gap).any(axis=0)])
        up = fn[closest_faces(poke, V, F, k=len(F))[1]].sum(axis=0)
        X[hit] += 0.5 * gap * up / max(float(np.linalg.norm(up)), 1e-300)

    def push_around(X: np.ndarray, poke: np.ndarray) -> None:
        near = np.linalg.norm(X[:, None, :] - poke[None, :, :], axis=2).min(axis=1) < reach
        move = X[near] - V[near]
        X[near] += gap * move / np.maximum(np.linalg.norm(move, axis=1, keepdims=True), 1e-300)

    for step in (lift_faces, push_around):
        out = G.copy()
        for _ in range(rounds):
            if min_distance(out, F, V, F) > 0.0:
                return out
            step(out, crossing(out))
        if min_distance(out, F, V, F) > 0.0:
            return out
    return G


def _point_face_distances(points: np.ndarray, tris: np.ndarray, batch: int = 200_000) -> np.ndarray:
    """(P, T) float64: the distance of each point to each of (T, 3, 3) triangles (all pairs, in batches of at
    most `batch` rows: one closest-point call per batch rather than per point)."""
    per = max(1, batch // max(len(tris), 1))
    out = []
    for lo in range(0, len(points), per):
        q = np.repeat(points[lo : lo + per], len(tris), axis=0)
        t = np.tile(tris, (len(q) // max(len(tris), 1), 1, 1))
        d = np.linalg.norm(q - closest_on_triangles(q, t[:, 0], t[:, 1], t[:, 2]), axis=1)
        out.append(d.reshape(-1, len(tris)))
    return np.concatenate(out) if out else np.zeros((0, len(tris)))


def grow_cavities(outer_V, outer_F, kids, gaps: list[float], rounds: int = GAP_HALVINGS, floor: float | None = None
                  ) -> tuple[list[float], list[tuple[np.ndarray, np.ndarray]]]:
    """Each child grown by its gap into its cavity, each vertex's move capped at ROOM_SHARE of its distance to
    the outer: a child touching its parent keeps the full gap away from the contact, and the cavity keeps 1 -
    ROOM_SHARE of the child's room to the outer at every vertex (unless `bulge_where_crossed` lifts it). A
    cavity that still meets the outer (a face between capped vertices) or another cavity has its gap halved
    and is grown again, at most `rounds` times. With a `floor` (the paper's gap), a cavity that meets another
    cavity is not grown by less than that: two such children share one cavity instead (`shared_cavity`); one
    that meets the outer is still halved."""
    gaps = list(gaps)

    def one(k: int) -> np.ndarray:
        V, F = kids[k]
        G = grow(V, F, gaps[k])
        room = point_mesh_distance(V, outer_V, outer_F)[0]  # each child vertex's distance to the outer
        move = G - V
        length = np.linalg.norm(move, axis=1, keepdims=True)
        G = V + move * np.minimum(1.0, ROOM_SHARE * room[:, None] / np.maximum(length, 1e-300))
        return bulge_where_crossed(V, F, G, gaps[k])

    cavities = [(one(k), F) for k, (_, F) in enumerate(kids)]
    for _ in range(rounds):
        out = {k for k, cv in enumerate(cavities) if min_distance(*cv, outer_V, outer_F) == 0.0}
        bad = [k for k, cv in enumerate(cavities)
               if k in out or (any(min_distance(*cv, *o) == 0.0 for j, o in enumerate(cavities) if j != k)
                               and (floor is None or gaps[k] > floor * (1 + 1e-9)))]
        if not bad:
            break
        for k in bad:
            gaps[k] = gaps[k] * 0.5 if floor is None or k in out else max(gaps[k] * 0.5, floor)
            cavities[k] = (one(k), kids[k][1])
    return gaps, cavities


def convex_cavity(vertices: np.ndarray, gap: float, mm_per_unit: float, tol=TOL
                  ) -> tuple[np.ndarray, np.ndarray] | None:
    """The convex hull of a child grown by `gap` (moves up to HULL_MOVE gaps: a convex corner needs gap /
    sin(half its angle)), outward; None when its faces miss the angle or edge limits of a piece even after
    a quality repair of the hull (flips across its near-flat edges). A convex cavity parts cleanly along its
    outline and its halves lift off the child.

    The repair may move the hull HULL_SLACK of the gap towards the child. A flip across a near-flat edge
    moves the surface by the edge's length times its bend, a length of the child's shape: at a larger
    print the same hull has longer edges (in mm) while the paper's gap stays the same, and half a gap no
    longer pays for the flip. So when that fails the hull is grown by the gap plus some room (HULL_ROOM
    shares of `tol.cavity_fidelity_mm`, how far a cavity may stray from its grown child) and the repair may
    spend that room too: its limit on moves keeps the hull HULL_SLACK of the gap off the child either way."""
    hull = m3d.Manifold.hull_points(np.asarray(vertices, float)).to_mesh64()  # closed, outward
    H0, T = np.asarray(hull.vert_properties, float)[:, :3], np.asarray(hull.tri_verts, np.int64)
    min_edge = min(tol.min_edge_mm, tol.cut_min_edge_mm)

    def meets(H, T) -> bool:
        angle = float(np.degrees(np.nan_to_num(triangle_angles(H, T), nan=0.0).min()))
        edge = float(np.linalg.norm(H[T] - H[T][:, [1, 2, 0]], axis=2).min()) * mm_per_unit
        return angle >= tol.min_angle_deg and edge >= min_edge

    for share in HULL_ROOM:
        room = share * tol.cavity_fidelity_mm / mm_per_unit
        H = grow(H0, T, gap + room, max_move=HULL_MOVE)
        if meets(H, T):
            return H, T
        # a hull's near-flat quads are split arbitrarily: flips (and small moves, at most HULL_SLACK of the gap
        # plus the room inward) on the hull itself usually clear its slivers; the caller checks the clearance
        # to the child again
        sample = sample_surface(H, T, HULL_SAMPLES, 0)
        H2, T2, _ = enforce_quality(H, T, lambda q, s=sample: s.closest(np.asarray(q, float).reshape(-1, 3))[0],
                                    len(T), tol.min_angle_deg * LIMIT_MARGIN, min_edge / mm_per_unit * LIMIT_MARGIN,
                                    HULL_SLACK * gap + room)
        r = mesh_report(H2, T2)
        if r.genus == 0 and not r.self_intersections and meets(H2, T2):
            return H2, T2
    return None


def hull_cavities_of(outer_V, outer_F, kids, gaps, cavities, mm_per_unit: float, tol=TOL):
    """Each child's cavity replaced by its grown convex hull (`convex_cavity`) where that is valid, clear of
    its child, the outer and every other cavity; the others kept."""
    out = list(cavities)
    for k, ((V, F), g) in enumerate(zip(kids, gaps, strict=True)):
        hull = convex_cavity(V, g, mm_per_unit, tol)
        if hull is None or min_distance(*hull, V, F) == 0.0 or min_distance(*hull, outer_V, outer_F) == 0.0:
            continue
        if all(min_distance(*hull, *o) > 0.0 for j, o in enumerate(out) if j != k):
            out[k] = hull
    return out


def cut_level(
    outer_V: np.ndarray,
    outer_F: np.ndarray,
    children: list[tuple[np.ndarray, np.ndarray]],
    normal: np.ndarray,
    point: np.ndarray,
    mm_per_unit: float,
    face_budget: int,
    tol=TOL,
    hull_cavities: bool = False,
    min_gap_mm: float | None = None,
    shared_cavities: bool = False,
    stop: Callable[[], bool] | None = None,
) -> CutResult:
    """Cut a nested level by the plane through `point` with `normal` into valid papermesh pieces.

    Parameters
    ----------
    outer_V : (V, 3) float64; outer_F : (F, 3) int64, the outer papermesh (closed, genus 0, outward)
    children : (V, 3), (F, 3) papermeshes strictly inside the outer, with the clearance
    normal : (3,) the top side's direction (a view direction); point : (3,) a point of the plane
    mm_per_unit : print scale
    face_budget : the level's face budget (pieces over FACE_FACTOR budgets are noted)
    hull_cavities : make each cavity the grown convex hull of its child where that is a valid piece surface
        clear of the outer and the other cavities (the fallback's second try of a plane whose cavities,
        coarse and close to their children, could not be cut)
    min_gap_mm : smallest gap between a child and its cavity at print scale (`paper.cavity_gap_mm`; None: a
        share of the clearance, see `cavity_gaps`)
    shared_cavities : with `min_gap_mm`, never grow a cavity by less than it to part it from a sibling's
        (`grow_cavities` halves such gaps otherwise), and give siblings whose cavities then come closer than the
        parent's two walls one cavity (`shared_cavity`)
    tol : tolerances (angle, edge, clearance, mean error as the outer's repair fidelity, cavity fidelity)
    stop : asked between the cut's stages (cavities, each section inserted and repaired, the pieces): once it
        says True the cut ends with `Stopped` (a plane search no longer needs this plane). It never changes a
        result: a cut either runs as without it or gives none

    Returns
    -------
    CutResult; every piece is closed, genus 0, outward, free of self-intersections, meets the angle and
    edge limits, and keeps a positive distance to every child.

    Raises
    ------
    NestingError
        the plane misses a child (it would be sealed in), a piece is not genus 0, a piece comes too close to
        a child or to another piece, or the plane touches a surface at a vertex.
    BudgetError
        a piece cannot meet the angle or edge limits at this scale (the message gives what was reached).
    MeshError
        a degenerate input or section.
    """
    tol = dataclasses.replace(tol, min_edge_mm=min(tol.min_edge_mm, tol.cut_min_edge_mm))  # pieces' limit
    n = np.asarray(normal, float).reshape(3)
    if not np.linalg.norm(n) > 0 or not mm_per_unit > 0:
        raise MeshError(f"cut plane normal {n} and print scale {mm_per_unit} must be non-zero", "cut")
    n = n / np.linalg.norm(n)
    p0 = np.asarray(point, float).reshape(3)
    c = float(n @ p0)
    OV, OF = np.asarray(outer_V, float), np.asarray(outer_F, np.int64)
    kids = [(np.asarray(v, float), np.asarray(f, np.int64)) for v, f in children]
    notes: list[str] = []
    for k, (V, _) in enumerate(kids):
        d = V @ n - c
        if not ((d > 0).any() and (d < 0).any()):
            side = "top" if (d >= 0).all() else "bottom"
            raise NestingError(f"the plane misses child {k}: it lies wholly on the {side} side and would be sealed "
                               f"in one piece", "cut")
    shared = shared_cavities and min_gap_mm is not None
    def asked() -> None:
        if stop is not None and stop():
            raise Stopped("the caller no longer needs this cut")

    gaps, cavities = level_cavities(OV, OF, kids, mm_per_unit, tol, hull_cavities, min_gap_mm, floored=shared)
    asked()
    groups = [[k] for k in range(len(kids))]
    if shared:  # siblings too close for the parent's walls between their cavities share one
        groups, cavities = share_cavities((OV, OF), kids, gaps, cavities,
                                          lambda P, g: convex_cavity(P, g, mm_per_unit, tol),
                                          walls_mm(min_gap_mm) / mm_per_unit, growths=(1.0, 1.0 / (1.0 - HULL_SLACK)))
    _check_cavities(OV, OF, kids, cavities, groups)
    group_gaps = [max(gaps[k] for k in grp) for grp in groups]
    min_edge = tol.min_edge_mm / mm_per_unit
    fidelity = tol.mean_error_frac * float(np.linalg.norm(np.ptp(OV, axis=0)))  # the papermesh's own error budget

    cavity_fidelity = max(fidelity, tol.cavity_fidelity_mm / mm_per_unit)  # a cavity need only hold its child

    def limits(obstacles, surface_fidelity):
        return Limits(tol.min_angle_deg * LIMIT_MARGIN, min_edge * LIMIT_MARGIN, surface_fidelity,
                      tuple((v, f, KEEP_OUT_FRAC * g) for v, f, g in obstacles), mm_per_unit)

    # the outer keeps clear of the cavities; a cavity of its child, the outer and the other cavities
    refs = [Reference(OV, OF, n, c, limits([(*cv, g) for cv, g in zip(cavities, group_gaps, strict=True)],
                                           fidelity))]
    for i, (V, F) in enumerate(cavities):
        others = [(*cv, g) for j, (cv, g) in enumerate(zip(cavities, group_gaps, strict=True)) if j != i]
        own = [(*kids[k], gaps[k]) for k in groups[i]]
        refs.append(Reference(V, F, n, c, limits([*own, (OV, OF, group_gaps[i]), *others], cavity_fidelity)))
    names = ["outer"] + [f"cavity {'+'.join(map(str, grp))}" for grp in groups]
    # every section is inserted (which raises) before any is repaired (which does not), so the first error is
    # the one cutting them one after the other gives, and a surface that misses the limits spares the repair
    # of those after it
    inserted = []
    for ref, name in zip(refs, names, strict=True):
        asked()
        inserted.append(insert_section(ref, name))
    sections = []
    for name, ins in zip(names, inserted, strict=True):
        asked()
        s = repair_section(ins)
        if s.min_angle_deg < tol.min_angle_deg or s.min_edge * mm_per_unit < tol.min_edge_mm:
            raise BudgetError(f"the repaired cut of the {name} reached min angle {s.min_angle_deg:.2f} deg and min "
                              f"edge {s.min_edge * mm_per_unit:.2f} mm (limits {tol.min_angle_deg} deg, "
                              f"{tol.min_edge_mm} mm)", "cut", outer_cut=not sections)
        sections.append(s)
        notes.append(f"{name}: {s.snapped} vertices snapped to the plane, {s.log['flips']} flips, "
                     f"{s.log['collapses']} collapses, {s.log['moves']} moves")
    asked()
    V, side_faces, cap_T = _assemble(sections, refs, p0, mm_per_unit, tol, [0] + [grp[0] + 1 for grp in groups])
    pieces = _pieces(V, side_faces, cap_T)
    _validate(pieces, kids, n, c, mm_per_unit, tol)
    envelope = to_manifold(OV, OF, "outer")
    for k, (cv, cf) in enumerate(cavities):
        envelope = envelope - to_manifold(cv, cf, f"cavity {k}")
    env_vol = float(envelope.volume())
    total = sum(p.report.volume for p in pieces)
    top_ref, bottom_ref = (float(x.volume()) for x in envelope.split_by_plane(tuple(n), c))
    top = sum(p.report.volume for p in pieces if p.name.startswith("top"))
    notes.append(f"volume: pieces {total:.6g} vs envelope {env_vol:.6g} ({100 * (total / env_vol - 1):+.3f} %); top "
                 f"{top:.6g} vs {top_ref:.6g}, bottom {total - top:.6g} vs {bottom_ref:.6g} (manifold3d split)")
    for p in pieces:
        notes.append(f"{p.name}: {p.report.n_faces} faces ({int(p.cap.sum())} cap), min angle "
                     f"{p.report.min_angle_deg:.1f} deg, min edge {p.report.min_edge * mm_per_unit:.1f} mm")
        if p.report.n_faces > FACE_FACTOR * face_budget:
            notes.append(f"{p.name}: {p.report.n_faces} faces, over {FACE_FACTOR:g}x the face budget {face_budget}")
    if any(len(grp) > 1 for grp in groups):
        notes.append("shared cavities: " + "; ".join("children " + ", ".join(map(str, grp))
                                                     for grp in groups if len(grp) > 1))
    per_child = {k: cavities[i] for i, grp in enumerate(groups) for k in grp}
    return CutResult(tuple(pieces), CutPlane(n, p0, c), tuple(per_child[k] for k in range(len(kids))), env_vol,
                     tuple(notes))


_CAVITIES: dict[str, tuple[list[float], list[tuple[np.ndarray, np.ndarray]]]] = {}


def level_cavities(OV, OF, kids, mm_per_unit: float, tol=TOL, hull: bool = False, min_gap_mm: float | None = None,
                   floored: bool = False
                   ) -> tuple[list[float], list[tuple[np.ndarray, np.ndarray]]]:
    """Gaps and cavities of a level's children (grown, or convex where valid with `hull`). They do not depend
    on the plane, so the fallback's attempts share them: memoised per process by a digest of the inputs."""
    h = hashlib.sha256(repr((mm_per_unit, tol, hull) + ((min_gap_mm,) if min_gap_mm is not None else ())
                            + (("floored",) if floored else ())).encode())
    for a in (OV, OF, *(x for kid in kids for x in kid)):
        h.update(np.ascontiguousarray(a).tobytes())
    key = h.hexdigest()
    if key not in _CAVITIES:
        gaps, cavities = grow_cavities(OV, OF, kids, cavity_gaps(OV, OF, kids, mm_per_unit, tol, min_gap_mm),
                                       floor=min_gap_mm / mm_per_unit if floored and min_gap_mm else None)
        if hull:
            cavities = hull_cavities_of(OV, OF, kids, gaps, cavities, mm_per_unit, tol)
        if len(_CAVITIES) >= CAVITY_MEMO:
            _CAVITIES.pop(next(iter(_CAVITIES)))
        _CAVITIES[key] = (gaps, cavities)
    gaps, cavities = _CAVITIES[key]
    return list(gaps), [(v.copy(), f.copy()) for v, f in cavities]


_CHECKED: dict[str, bool] = {}  # digests of the levels' cavities that passed `_check_cavities`


def _check_cavities(OV, OF, kids, cavities, groups=None) -> None:
    """Each grown cavity (one per group of children, see `shared_cavity`; default one per child) is a clean
    closed surface inside the outer, apart from the others, around its children. Plane-independent, so the
    fallback's attempts share a pass: memoised per process by a digest of the inputs (a failure is checked
    again, and raises again)."""
    groups = groups or [[k] for k in range(len(kids))]
    h = hashlib.sha256(repr(groups).encode())
    for a in (OV, OF, *(x for kid in kids for x in kid), *(x for cv in cavities for x in cv)):
        h.update(repr((a.dtype, a.shape)).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    key = h.hexdigest()
    if key in _CHECKED:
        return
    _check_cavities_once(OV, OF, kids, cavities, groups)
    if len(_CHECKED) >= CAVITY_MEMO:
        _CHECKED.pop(next(iter(_CHECKED)))
    _CHECKED[key] = True


def _check_cavities_once(OV, OF, kids, cavities, groups) -> None:
    for i, (V, F) in enumerate(cavities):
        k = groups[i][0]
        r = mesh_report(V, F)
        if r.self_intersections or r.genus != 0:
            raise MeshError(f"cavity {k} (child {k} grown by the gap) self-intersects or is not genus 0", "cut")
        for k in groups[i]:
            if min_distance(V, F, *kids[k]) == 0.0:
                raise MeshError(f"cavity {k} meets its child: growing it by the gap left a face inside it", "cut")
        k = groups[i][0]
        if min_distance(V, F, OV, OF) == 0.0 or winding_number(V[:1], OV, OF)[0] < 0.5:
            raise NestingError(f"child {k} is not inside the outer with the clearance (its cavity meets the outer)",
                               "cut")
        for j in range(i):
            if min_distance(V, F, *cavities[j]) == 0.0:
                raise NestingError(f"children {groups[j][0]} and {k} are closer than the clearance (their cavities "
                                   f"meet)", "cut")


def _assemble(sections: list[Section], refs: list[Reference], p0, mm_per_unit, tol, labels: list[int] | None = None):
    """All vertices, per side the side faces (cavities inverted) with their source surface (`labels[k]` for
    section k, default k), and the cap
    triangles (outward for the bottom side, i.e. along +n). A cap that misses the limits gets its rim
    adjusted, then is triangulated again: rim vertices at the ends of a short cap edge slide apart along
    their rims, else rim edges at the corners of bad cap triangles are split (in both side surfaces)."""
    n, c, limits = refs[0].n, refs[0].c, refs[0].limits
    basis = plane_basis(n)
    for _ in range(MAX_CAP_ROUNDS):
        offsets = np.cumsum([0] + [len(s.vertices) for s in sections])
        V = np.concatenate([s.vertices for s in sections])
        loops = [lp + offsets[k] for k, s in enumerate(sections) for lp in s.loops]
        rim = np.concatenate(loops)
        local = {int(v): i for i, v in enumerate(rim)}
        pts = (V[rim] - p0) @ basis.T
        cap = triangulate_cap(pts, [np.array([local[int(v)] for v in lp]) for lp in loops],
                              limits.min_angle_deg, limits.min_edge)
        if cap.min_angle_deg >= tol.min_angle_deg and cap.min_edge * mm_per_unit >= tol.min_edge_mm:
            break
        if not (_slide_for_cap(sections, refs, offsets, loops, rim, pts, cap, V)
                or _split_for_cap(sections, offsets, loops, rim, pts, cap, V, limits)):
            raise BudgetError(f"the cap reached min angle {cap.min_angle_deg:.2f} deg and min edge "
                              f"{cap.min_edge * mm_per_unit:.2f} mm (limits {tol.min_angle_deg} deg, "
                              f"{tol.min_edge_mm} mm): the section is too narrow", "cut")
    else:
        raise BudgetError(f"the cap still misses the limits after {MAX_CAP_ROUNDS} rim adjustments (min angle "
                          f"{cap.min_angle_deg:.2f} deg, min edge {cap.min_edge * mm_per_unit:.2f} mm)", "cut")
    side_faces = {1: [], -1: []}
    sources = {1: [], -1: []}
    for k, s in enumerate(sections):
        F = s.faces[:, ::-1] if k else s.faces
        for side in (1, -1):
            side_faces[side].append(F[s.face_side == side] + offsets[k])
            sources[side].append(np.full(int((s.face_side == side).sum()), k if labels is None else labels[k],
                                         np.int64))
    steiner = p0 + cap.steiner @ basis
    steiner -= (steiner @ n - c)[:, None] * n
    to_global = np.concatenate([rim, len(V) + np.arange(len(steiner))])
    V = np.concatenate([V, steiner])
    faces = {s: (np.concatenate(side_faces[s]), np.concatenate(sources[s])) for s in side_faces}
    return V, faces, to_global[cap.triangles]


def _slide_for_cap(sections, refs, offsets, loops, rim, pts, cap, V) -> bool:
    """Slide one end of every too-short cap edge between rim vertices along its rim, preferably to where it
    is clear of all other rim vertices; in place (sections and V)."""
    min_edge = refs[0].limits.min_edge
    T = cap.triangles
    Q = np.concatenate([pts, cap.steiner])
    e = np.unique(np.sort(np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]]), axis=1), axis=0)
    e = e[(e < len(rim)).all(axis=1)]
    short = e[np.linalg.norm(Q[e[:, 0]] - Q[e[:, 1]], axis=1) < min_edge]
    done = False
    neighbours = {}
    for lp in loops:
        for k, v in enumerate(lp):
            neighbours[int(v)] = {int(v), int(lp[k - 1]), int(lp[(k + 1) % len(lp)])}
    for i, j in short:
        for a, b in ((int(rim[i]), int(rim[j])), (int(rim[j]), int(rim[i]))):  # either end may slide
            k = int(np.searchsorted(offsets, a, side="right") - 1)
            others = V[[int(x) for x in rim if int(x) not in neighbours[a]]]  # preferably clear of these too
            new = slide_rim_vertex(sections[k], refs[k], a - int(offsets[k]), V[b], others)
            if new is not None:
                sections[k] = new
                V[a] = new.vertices[a - int(offsets[k])]
                done = True
                break
    return done


def _split_for_cap(sections, offsets, loops, rim, pts, cap, V, limits) -> bool:
    """Split every rim edge at a corner of a bad cap triangle that is long enough and whose side faces
    stay within the limits; in place. True if any was split."""
    ang, edge = triangle_quality(np.concatenate([pts, cap.steiner]), cap.triangles)
    bad = (np.degrees(ang) < limits.min_angle_deg) | (edge < limits.min_edge)
    corners = sorted({int(x) for x in cap.triangles[bad].ravel() if x < len(rim)})
    edges = set()
    for i in corners:
        v = int(rim[i])
        for lp in loops:
            where = np.flatnonzero(lp == v)
            if len(where):
                k = int(where[0])
                for w in (int(lp[k - 1]), int(lp[(k + 1) % len(lp)])):
                    edges.add((min(v, w), max(v, w)))
    done = False
    for a, b in sorted(edges, key=lambda e: (-float(np.linalg.norm(V[e[0]] - V[e[1]])), e)):
        k = int(np.searchsorted(offsets, a, side="right") - 1)
        if np.linalg.norm(V[a] - V[b]) < SPLIT_MIN * limits.min_edge:
            continue
        new = split_rim_edge(sections[k], a - int(offsets[k]), b - int(offsets[k]), limits)
        if new is not None:  # the new vertex is appended: the section's other indices stay valid
            sections[k] = new
            done = True
    return done


def _pieces(V, side_faces, cap_T) -> list[CutPiece]:
    """Connected solids per side, largest volume first, with compact vertex arrays."""
    out = []
    for side, label in ((1, "top"), (-1, "bottom")):
        cap = cap_T[:, ::-1] if side == 1 else cap_T
        F = np.concatenate([side_faces[side][0], cap])
        source = np.r_[side_faces[side][1], np.full(len(cap), -1, np.int64)]
        e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]]])
        g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(V), len(V)))
        _, label_of = connected_components(g, directed=False)
        comp = label_of[F[:, 0]]
        found = []
        for lab in np.unique(comp):
            sel = comp == lab
            used, inv = np.unique(F[sel], return_inverse=True)
            Vp, Fp = V[used], inv.reshape(-1, 3)
            found.append((mesh_report(Vp, Fp), Vp, Fp, source[sel]))
        found.sort(key=lambda x: (-x[0].volume, x[1].sum()))
        for k, (r, Vp, Fp, cp) in enumerate(found):
            out.append(CutPiece(label if k == 0 else f"{label}.{k + 1}", Vp, Fp, cp, r))
    return out


def _validate(pieces: list[CutPiece], kids, n, c, mm_per_unit, tol) -> None:
    """Nesting validity first (genus, distances), then the papermesh limits."""
    for p in pieces:
        r = p.report
        if not (r.closed_manifold and r.components == 1 and r.genus == 0 and r.volume > 0):
            raise NestingError(f"piece {p.name} is not one closed genus-0 solid (genus {r.genus}, components "
                               f"{r.components}, volume {r.volume:.3g}): the plane leaves a sealed handle or void",
                               "cut")
    for p in pieces:
        for k, (V, F) in enumerate(kids):
            if min_distance(p.vertices, p.faces, V, F) <= 0.0:
                raise NestingError(f"piece {p.name} touches or intersects child {k}", "cut")
        d = p.vertices @ n - c
        sign = 1 if p.name.startswith("top") else -1
        if (sign * d < -1e-9 * max(1.0, float(np.abs(p.vertices).max()))).any():
            raise NestingError(f"piece {p.name} crosses the cut plane", "cut")
    for i, a in enumerate(pieces):
        for b in pieces[:i]:
            same_side = a.name.split(".")[0] == b.name.split(".")[0]
            if same_side and min_distance(a.vertices, a.faces, b.vertices, b.faces) <= 0.0:
                raise NestingError(f"pieces {b.name} and {a.name} touch", "cut")
    total = sum(p.report.volume for p in pieces)
    for p in pieces:
        if p.report.volume < MIN_PIECE_SHARE * total:
            raise NestingError(f"piece {p.name} is a sliver: {p.report.volume * mm_per_unit**3:.0f} mm^3 in "
                               f"{p.report.n_faces} faces, {100 * p.report.volume / total:.2g} % of the level "
                               f"(under {100 * MIN_PIECE_SHARE:g} %)", "cut")
    for p in pieces:
        problems = papermesh_problems(p.report, mm_per_unit, tol)
        if problems:
            raise BudgetError(f"piece {p.name} ({p.report.n_faces} faces): " + "; ".join(problems), "cut")


def plane_point(children: list[tuple[np.ndarray, np.ndarray]], normal: np.ndarray, centre: np.ndarray,
                min_share: float = CENTRE_SHARE, samples: int = 400) -> np.ndarray:
    """The point of the cut plane with `normal`: the level's centre, unless that plane misses a child or leaves
    less than `min_share` of some child's extent along the normal on one side. Then the plane slides along the
    normal to the offset that cuts every child most evenly (the largest smallest share), if that is better.
    Several children spread along the view (nuclei at different depths) are then all cut, and none by a
    sliver at its tip, whose short rim could not be repaired."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    centre = np.asarray(centre, float)
    spans = np.array([[float((v @ n).min()), float((v @ n).max())] for v, _ in children])

    def worst(c: np.ndarray) -> np.ndarray:
        lo, hi = spans[:, :1], spans[:, 1:]
        return (np.minimum(c - lo, hi - c) / np.maximum(hi - lo, 1e-300)).min(axis=0)

    c0 = float(centre @ n)
    here = float(worst(np.array([c0]))[0])
    if here >= min_share:
        return centre
    offsets = np.linspace(spans[:, 0].max(), spans[:, 1].min(), samples)
    if not len(offsets) or offsets[0] >= offsets[-1]:
        return centre  # no plane cuts every child: the fallback reports the miss
    shares = worst(offsets)
    best = int(np.argmax(shares))
    return centre if shares[best] <= here else centre + (offsets[best] - c0) * n
