"""Papermesh approximation (step b of Schindler et al.): shrink-wrap, quadric decimation, quality fix-up.

Two candidates are made when the input is one closed genus-0 surface: the shrink-wrap's (decimate the wrap)
and the direct one (decimate the structure itself). The wrap starts on the convex hull and cannot follow
shapes far from it (a vessel arching back beside a heart chamber stays bridged: 12 % Hausdorff where the
direct one has 2.5 %); the direct one keeps the input's topology and is skipped for groups of several
structures, handles or holes. Both go through the same fit and quality fix-up, and the one with the lower
measured symmetric error (mean and Hausdorff, each relative to its tolerance) is kept; the shrink-wrap's (the
paper's method) stays unless the direct one is better by more than `DIRECT_MARGIN`, so the papermesh is never
more than 10 % worse than plain QEM plus the same fix-up, and a small gain never reshapes a model's nesting.

A structure, or a group of structures (several closed meshes concatenated), becomes one closed genus-0
papermesh with at most `face_budget` faces, every angle >= TOL.min_angle_deg and every edge
>= `tol.min_edge_mm` at print scale (TOL's 5 mm, or a group's own `min_edge_mm`), oriented outward and free of
self-intersections.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import pymeshlab
import xarray as xr
from scipy.spatial import cKDTree

from nestcraft.caching import step_task
from nestcraft.errors import BudgetError, MeshError, NestcraftError
from nestcraft.geometry.distance import closest_on_triangles
from nestcraft.geometry.solids import to_manifold, union_if_overlapping
from nestcraft.geometry.topology import face_components, join_meshes
from nestcraft.meshcheck import mesh_report, papermesh_problems, self_intersecting_faces
from nestcraft.store import Store
from nestcraft.tasks.papermesh.quality import enforce_quality
from nestcraft.tasks.papermesh.refine import refine_fit, untangle
from nestcraft.tasks.papermesh.shrinkwrap import ordered_query, sample_surface, shrink_wrap
from nestcraft.tolerances import TOL
from nestcraft.workers import run_logger

DENSE_SAMPLES = 100_000  # closest-point sample of the structure
ATTRACT_EVERY = 8  # every eighth dense sample attracts its nearest wrap vertex
STATS_SAMPLES = 30_000  # per surface, for the reported mean and Hausdorff distances
REFINE_ITERATIONS = 12  # least-squares fitting rounds of the decimated mesh against the structure
REFINE_DAMPING = 0.3
POLISH_ITERATIONS = {"shrink-wrap": 4, "direct": 12}  # fitting rounds after the quality fix-up, guarded by
# the papermesh limits: 4 for the wrap, as the shipped models' cuts were validated on; the direct candidate
# starts far from its optimum where the structure is thin (4 left the chamber at 2.6 % Hausdorff, 12 at 1.9 %)
DIRECT_MARGIN = 0.10  # the direct candidate replaces the wrap's only when its score is lower by more than this
DIRECT_MAX_FACES = 1_000_000  # larger inputs get the shrink-wrap candidate only: the direct one's quadric
# decimation of the whole input dominates time and memory there (3 M faces: 73 of 108 CPU s and about 1 GB of
# the 2.2 GB peak), while the wrap already follows so finely tessellated a surface (0.52 % mean, 2.55 %
# Hausdorff against the direct one's 0.50 % and 2.57 % on a bumpy 3 M-face ellipsoid)
PRESIMPLIFY_FACES = 200_000  # a direct candidate's input with more faces is first simplified by manifold3d's
PRESIMPLIFY_TOLERANCE = 2e-3  # edge collapses that move its surface by at most this share of the diagonal
# (linear time, the topology kept); the quadric decimation then starts from some 6-20 k faces instead of
# Colin27's 372 k-face head (6.4 of its 12.4 CPU s) and 251 k-face brain. The outcome of the decimation moves
# by chance with its source: at 0.1 % the dense chamber (54 k faces) missed plain QEM's Hausdorff distance by
# 36 % (tests/test_approximate_fidelity.py); at 0.2 % it is within 10 %, and the CT head's skull keeps its wrap
# (2.07 % Hausdorff where its direct candidate had 1.66 %). Not under 200 k faces: at 40 k, fsaverage's 106 k-face
# right pial took the direct candidate (3.61 % Hausdorff, 4.56 % before) and its inner-skull level no longer cut
# ("cavity meets its child" on every plane); every shipped input over 200 k builds as before or keeps its mesh


@dataclass(frozen=True)
class ApproximationStats:
    """Figures of one approximation; distances in model units, `min_edge_mm` at print scale."""

    faces: int
    seconds: float
    mean_error: float  # symmetric mean surface distance to the input
    hausdorff: float
    bbox_diag: float  # of the input
    min_angle_deg: float
    min_edge_mm: float
    genus: int
    self_intersections: int
    notes: tuple[str, ...]
    candidate: str = "shrink-wrap"  # which decimation source won: "shrink-wrap" or "direct" (the structure)


@dataclass(frozen=True)
class Approximation:
    """A papermesh and how well it approximates its structure."""

    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64, outward
    stats: ApproximationStats


def approximate(
    vertices: np.ndarray,
    faces: np.ndarray,
    face_budget: int,
    mm_per_unit: float,
    tol=TOL,
    seed: int = 0,
) -> Approximation:
    """Approximate a structure (or a group of disjoint closed structures) by one papermesh.

    Shrink-wrap (an icosphere mapped onto the convex hull, pulled onto the structure, remeshed between
    rounds), quadric edge collapse to the budget (pymeshlab, topology kept), a least-squares fit of the
    coarse vertices to the structure, flips/collapses/splits/relaxation until every angle and edge meets
    the limits, then a last fit that may not break them. Up to three decimation settings are tried.
    When the structure is one closed genus-0 surface of at most `DIRECT_MAX_FACES` faces it is also decimated
    directly the same way (from its `_presimplified` copy when dense); of the valid candidates the one with
    the lower `_score` is kept (a tie keeps the shrink-wrap's).

    Parameters
    ----------
    vertices : (V, 3) float64, model units
    faces : (F, 3) int64; several components are wrapped together
    face_budget : maximum face count (an odd budget gives one face fewer: closed meshes have even counts)
    mm_per_unit : print scale
    tol : tolerances (min angle, min edge)
    seed : seed of the surface sampling

    Returns
    -------
    Approximation

    Raises
    ------
    BudgetError
        budget under 4, or no mesh within the budget meets the angle/edge limits at this scale.
    MeshError
        empty or zero-area input, face indices out of range, non-finite coordinates.
    """
    t0 = time.perf_counter()
    if face_budget < 4:
        raise BudgetError(f"face budget {face_budget} is below 4, the smallest closed triangle mesh")
    if not mm_per_unit > 0:
        raise BudgetError(f"print scale must be positive, got {mm_per_unit} mm per unit")
    V = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(F) == 0 or len(V) == 0:
        raise MeshError("empty mesh: nothing to approximate")
    if F.min() < 0 or F.max() >= len(V):
        raise MeshError(f"face indices out of range 0..{len(V) - 1}")
    used = np.zeros(len(V), bool)
    used[F.ravel()] = True
    if not np.isfinite(V[used]).all():
        raise MeshError("vertex coordinates are not all finite")
    diag = float(np.linalg.norm(V[used].max(axis=0) - V[used].min(axis=0)))
    min_edge = tol.min_edge_mm / mm_per_unit
    if diag < min_edge:
        raise BudgetError(
            f"face budget {face_budget} cannot be met: the structure spans {diag * mm_per_unit:.2f} mm at "
            f"print scale, less than the {tol.min_edge_mm} mm minimum edge of even a tetrahedron"
        )
    sample = sample_surface(V, F, DENSE_SAMPLES, seed)
    notes: list[str] = []
    sources = [("shrink-wrap", *shrink_wrap(sample, sample.points[::ATTRACT_EVERY]))]
    if len(F) > DIRECT_MAX_FACES:
        notes.append(f"direct decimation skipped: {len(F)} faces is over the {DIRECT_MAX_FACES} it is tried for "
                     "(time and memory); the shrink-wrap decimates its own fine wrap")
    elif _is_sphere(F, len(V)):
        sources.append(("direct", *_presimplified(V, F, diag, notes)))
    else:
        notes.append("direct decimation skipped: the input is not one closed genus-0 surface")
    first = None  # the shrink-wrap's result, for the error message when no candidate is valid
    best = None
    near = _NearFaces(V, F)  # the structure's vertex tree and vertex faces, built once for both candidates
    target = face_budget - face_budget % 2
    for label, S, SF in sources:
        P, PF, report, problems, log, tgt = _candidate(S, SF, sample, target, min_edge, diag, tol, seed, mm_per_unit,
                                                       POLISH_ITERATIONS[label])
        notes.extend(f"{label}: {line}" for line in log)
        first = first or (report, problems)
        if problems:
            continue
        mean, haus = _fidelity(P, PF, sample, V, F, seed, near)
        score = _score(mean, haus, diag, tol)
        notes.append(f"{label}: mean {mean / diag:.3%}, Hausdorff {haus / diag:.3%} of the diagonal")
        if best is None or score < best[0] * (1.0 - DIRECT_MARGIN if best[1] == "shrink-wrap" else 1.0):
            best = (score, label, P, PF, report, mean, haus, tgt)
    if best is None:
        report, problems = first
        raise BudgetError(
            f"face budget {face_budget} cannot be met at {mm_per_unit:.4g} mm/unit (structure spans "
            f"{diag * mm_per_unit:.1f} mm diagonal): reached {report.n_faces} faces with "
            + "; ".join(problems)
        )
    _, label, P, PF, report, mean, haus, tgt = best
    if len(sources) > 1:
        notes.append(f"kept the {label} candidate (the direct one must be {DIRECT_MARGIN:.0%} better)")
    if report.n_faces < tgt:
        notes.append(f"{report.n_faces} faces: fewer than the budget to keep edges >= {tol.min_edge_mm} mm")
    notes.extend(tol.fidelity_misses(mean, haus, diag))
    stats = ApproximationStats(
        faces=report.n_faces,
        seconds=time.perf_counter() - t0,
        mean_error=mean,
        hausdorff=haus,
        bbox_diag=diag,
        min_angle_deg=report.min_angle_deg,
        min_edge_mm=float(report.min_edge * mm_per_unit),
        genus=int(report.genus),
        self_intersections=report.self_intersections,
        notes=tuple(notes),
        candidate=label,
    )
    return Approximation(P, PF, stats)


def _candidate(S, SF, sample, target, min_edge, diag, tol, seed, mm_per_unit, polish=POLISH_ITERATIONS["direct"]):
    """Papermesh from one decimation source (the wrap or the structure): up to three QEM settings.

    Returns vertices, faces, report and problems of the best attempt (no problems: valid), its notes and
    the face target (the budget, or less when the source's area allows only fewer `min_edge` triangles).
    """
    notes: list[str] = []
    cap = _face_cap(S, SF, min_edge)
    if cap < target:
        notes.append(f"decimating to {cap} faces: more would need edges under {tol.min_edge_mm} mm")
        target = cap
    attempts = ((0.5, target), (1.0, target), (0.3, max(4, target - 2)))  # (QEM qualitythr, faces)
    best = None
    for attempt, (quality_thr, tgt) in enumerate(attempts):
        P, PF, log = _papermesh(S, SF, sample, tgt, quality_thr, min_edge, diag, tol, seed, polish)
        report = mesh_report(P, PF)
        problems = papermesh_problems(report, mm_per_unit, tol)
        if report.n_faces > target:
            problems += (f"decimation stopped at {report.n_faces} faces",)
        notes.extend(log)
        if problems:
            notes.append(f"attempt {attempt} (qualitythr={quality_thr}, {tgt} faces): " + "; ".join(problems))
        if best is None or len(problems) < len(best[3]):
            best = (P, PF, report, problems)
        if not problems:
            break
    return (*best, notes, target)


def _fidelity(P, PF, sample, V, F, seed, near=None):
    """Symmetric mean and Hausdorff distance of a papermesh to its structure (the structure side reuses the
    dense sample: its prefix is itself an area-weighted sample; `near`, the structure's `_NearFaces`)."""
    own = sample_surface(P, PF, STATS_SAMPLES, seed + 1)
    d_sp = _one_sided(sample.points[:STATS_SAMPLES], own, P, PF, 6)
    d_ps = _one_sided(own.points, sample, V, F, 6, near)
    return float((d_sp.mean() + d_ps.mean()) / 2), float(max(d_sp.max(), d_ps.max()))


def _score(mean: float, hausdorff: float, diag: float, tol) -> float:
    """Error of a candidate: mean and Hausdorff distance, each as a share of its tolerance, summed."""
    return mean / (tol.mean_error_frac * diag) + hausdorff / (tol.hausdorff_frac * diag)


def _presimplified(V: np.ndarray, F: np.ndarray, diag: float, notes: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """The direct candidate's decimation source: the structure itself, or, over `PRESIMPLIFY_FACES` faces,
    manifold3d's simplification of it within `PRESIMPLIFY_TOLERANCE` of the diagonal when that stays one
    closed genus-0 surface (else the structure itself). The candidate is still measured against the structure.
    """
    if len(F) <= PRESIMPLIFY_FACES:
        return V, F
    try:
        simple = to_manifold(V, F, "structure").simplify(PRESIMPLIFY_TOLERANCE * diag).to_mesh()
    except MeshError:
        return V, F
    S = np.asarray(simple.vert_properties, np.float64)[:, :3]
    SF = np.asarray(simple.tri_verts, np.int64).reshape(-1, 3)
    if len(SF) < 4 or not _is_sphere(SF, len(S)):
        return V, F
    notes.append(f"direct: decimating from {len(SF)} faces (manifold3d simplified the {len(F)} within "
                 f"{PRESIMPLIFY_TOLERANCE:.1%} of the diagonal)")
    return S, SF


def _is_sphere(F: np.ndarray, n_vertices: int) -> bool:
    """One closed 2-manifold surface of Euler characteristic 2 (edges with exactly two faces; a pinched
    vertex would still pass, and the decimated candidate is checked in full anyway).

    The answer of `topology.unique_edges` counts and `np.unique` of the used vertices, for a quarter of
    their CPU on Colin27's 372 k-face head (0.24 -> 0.07 s): the edge keys are sorted, not uniqued with an
    inverse, and every edge has two faces exactly when the sorted keys come in equal pairs, each pair
    different from the next; the used vertices are counted with a bincount."""
    F = np.asarray(F, dtype=np.int64)
    if len(F) == 0:
        return False
    e = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    n = int(F.max()) + 1
    keys = np.sort(np.minimum(e[:, 0], e[:, 1]) * n + np.maximum(e[:, 0], e[:, 1]))
    if len(keys) % 2:  # 3 F corners' edges: an odd count cannot pair up
        return False
    first, second = keys[0::2], keys[1::2]
    if not (first == second).all() or not (second[:-1] != first[1:]).all():
        return False
    used = int(np.count_nonzero(np.bincount(F.ravel(), minlength=n)))
    return face_components(F, n_vertices)[0] == 1 and used - len(first) + len(F) == 2


def _papermesh(W, WF, sample, target, quality_thr, min_edge, diag, tol, seed, polish):
    """Decimate the wrap, fit it to the structure, enforce the papermesh limits, polish the fit.

    Returns vertices, faces and notes on what was done.
    """
    project = _projector(sample)
    P, PF = _decimate(W, WF, target, quality_thr)
    P = refine_fit(P, PF, sample, iterations=REFINE_ITERATIONS, damping=REFINE_DAMPING, seed=seed)
    notes = []
    for _ in range(3):
        P, PF, log = enforce_quality(P, PF, project, target, tol.min_angle_deg, min_edge * 1.001, 0.005 * diag)
        notes.append(f"quality: {log.flips} flips, {log.collapses} collapses, {log.splits} splits, {log.relaxed} moves")
        crossing = self_intersecting_faces(P, PF)
        if not crossing.any():
            break
        P, PF = untangle(P, PF)
        crossing = None  # not tested after the untangling
        notes.append("untangled self-intersections")
    # polish: a last fit that may not break any limit (angles, edges, no new self-intersection)
    P = refine_fit(
        P, PF, sample, iterations=polish, damping=REFINE_DAMPING, seed=seed,
        min_angle_deg=tol.min_angle_deg * 1.001, min_edge=min_edge * 1.001, self_intersections=crossing,
    )
    return P, PF, notes


def _face_cap(W, WF, min_edge):
    """Even face count whose equilateral triangles of edge 1.5 * min_edge tile the wrap's area (>= 4)."""
    tri = W[WF]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum() / 2
    n = int(area / (np.sqrt(3) / 4 * (1.5 * min_edge) ** 2))
    return max(4, n - n % 2)


def _projector(sample):
    def project(points: np.ndarray) -> np.ndarray:
        return sample.closest(np.asarray(points, dtype=np.float64).reshape(-1, 3))[0]

    return project


def _decimate(V, F, target, quality_thr):
    """Quadric edge collapse to `target` faces (pymeshlab), keeping the topology; outward orientation."""
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=V, face_matrix=F.astype(np.int32)))
    ms.meshing_decimation_quadric_edge_collapse(
        targetfacenum=int(target), qualitythr=quality_thr, preservetopology=True, optimalplacement=True,
        autoclean=True,
    )
    m = ms.current_mesh()
    P, PF = m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64)
    tri = P[PF]
    if np.einsum("ij,ij->", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) < 0:
        PF = PF[:, ::-1].copy()
    return P, PF


def surface_distance(
    VA: np.ndarray, FA: np.ndarray, VB: np.ndarray, FB: np.ndarray, n_samples: int = 50_000, seed: int = 0,
    k: int = 6,
) -> tuple[float, float]:
    """Symmetric mean surface distance and Hausdorff distance between two triangle surfaces.

    Each surface is sampled by area; every sample's distance to the other surface is the exact
    point-triangle distance to the faces of its `k` nearest samples there (an upper bound that is
    tight for dense samples). Memory is O(n_samples * k), whatever the face counts.

    Returns
    -------
    mean_symmetric : (mean A->B + mean B->A) / 2
    hausdorff : max of both one-sided maxima
    """
    VA, VB = np.asarray(VA, np.float64), np.asarray(VB, np.float64)
    FA, FB = np.asarray(FA, np.int64), np.asarray(FB, np.int64)
    sa = sample_surface(VA, FA, n_samples, seed)
    sb = sample_surface(VB, FB, n_samples, seed + 1)
    dab = _one_sided(sa.points, sb, VB, FB, k)
    dba = _one_sided(sb.points, sa, VA, FA, k)
    return float((dab.mean() + dba.mean()) / 2), float(max(dab.max(), dba.max()))


class _NearFaces:
    """The faces around the nearest vertex of a mesh (V, F), for many points; the tree of its used vertices
    is built at the first query and reused (both candidates measure against the same structure), and so are
    its faces' bounding spheres (`spheres`)."""

    def __init__(self, V: np.ndarray, F: np.ndarray):
        self.V, self.F = V, F
        self._tree = None
        self._spheres = None
        self._triangles = None

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """(P, 12) int64 faces around each point's nearest used vertex, ascending, padded with -1."""
        if self._tree is None:
            used = np.zeros(len(self.V), bool)
            used[self.F.ravel()] = True
            used = np.flatnonzero(used)
            self._tree = (used, cKDTree(self.V[used]))
        used, tree = self._tree
        _, near = ordered_query(tree, points)
        return _vertex_faces(self.F, used[near])

    def spheres(self) -> tuple[np.ndarray, np.ndarray]:
        """`_face_spheres` of (V, F), computed once."""
        if self._spheres is None:
            self._spheres = _face_spheres(self.V, self.F, self.triangles())
        return self._spheres

    def triangles(self) -> np.ndarray:
        """(F, 3, 3) `V[F]`, gathered once: a candidate face's corners are then one row, not three scattered
        vertices (the fidelity's gathers of Colin27's head: 0.17 -> 0.05 CPU s)."""
        if self._triangles is None:
            self._triangles = self.V[self.F]
        return self._triangles


def _face_spheres(V: np.ndarray, F: np.ndarray, tri: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(F, 3) centroids and (F,) radii of spheres about them that hold each face (corners farthest);
    `tri`: `V[F]` when the caller has it."""
    tri = V[F] if tri is None else tri
    centre = tri.mean(axis=1)
    return centre, np.sqrt(((tri - centre[:, None]) ** 2).sum(axis=2).max(axis=1))


def _one_sided(points, sample, V, F, k, near=None):
    """Distance of each point to the mesh (V, F): exact point-triangle distance to the faces of its
    `k` nearest samples of that mesh or, when the mesh has many more faces than samples, to the faces
    of its 2 nearest samples and those around its nearest vertex (`near`: a `_NearFaces` of (V, F) to
    reuse).

    The face of the nearest sample is measured first; a candidate face whose bounding sphere lies
    farther than the best distance so far (with `TOL.geometric_eps` of the coordinates' scale to spare)
    cannot lower the minimum and is not measured, so the distances are those of measuring every candidate."""
    dense = len(F) > len(sample.points) // 4  # samples too sparse to find every face
    near = near or _NearFaces(V, F)
    _, idx = sample.nearest(points, k=2 if dense else k)
    cand = [sample.face_index[idx]]
    if dense:
        cand.append(near(points))
    first = cand[0][:, 0]
    cand = np.sort(np.concatenate(cand, axis=1), axis=1)
    centre, radius = near.spheres()
    slack = TOL.geometric_eps * (float(np.abs(points).max(initial=0.0)) + float(np.abs(V).max(initial=0.0)) + 1.0)
    tris = near.triangles()
    tri = tris[first]
    q = closest_on_triangles(points, tri[:, 0], tri[:, 1], tri[:, 2])  # row by row: a subset's values are the
    best = np.linalg.norm(points - q, axis=1)  # whole batch's
    for j in range(cand.shape[1]):
        col = cand[:, j]
        new = (col >= 0) & (col != first)
        if j:  # a face measured for a point already (sorted: its repeats are adjacent) gives the same distance
            new &= col != cand[:, j - 1]
        rows = np.flatnonzero(new)
        if not len(rows):
            continue
        f = col[rows]
        p = points[rows]
        lower = np.linalg.norm(p - centre[f], axis=1) - radius[f] - slack  # <= the distance to face f
        keep = lower <= best[rows]
        rows, f, p = rows[keep], f[keep], p[keep]
        if not len(rows):
            continue
        tri = tris[f]
        q = closest_on_triangles(p, tri[:, 0], tri[:, 1], tri[:, 2])
        best[rows] = np.minimum(best[rows], np.linalg.norm(p - q, axis=1))
    return best


def _vertex_faces(F, vertices, max_valence=12):
    """(N, max_valence) int64: faces around each of the given vertices, padded with -1 (faces beyond the
    cap are dropped: the distance is then an upper bound)."""
    uniq, inv = np.unique(vertices, return_inverse=True)
    slot = np.full(int(F.max()) + 1, -1, np.int64)
    slot[uniq] = np.arange(len(uniq))
    corner = slot[F.ravel()]
    hit = np.flatnonzero(corner >= 0)
    owner = corner[hit]
    order = np.argsort(owner, kind="stable")
    owner, face = owner[order], hit[order] // 3
    counts = np.bincount(owner, minlength=len(uniq))
    rank = np.arange(len(owner)) - np.repeat(np.cumsum(counts) - counts, counts)
    table = np.full((len(uniq), max_valence), -1, np.int64)
    keep = rank < max_valence
    table[owner[keep], rank[keep]] = face[keep]
    return table[inv.ravel()]


# -- Prefect task ---------------------------------------------------------------------------------------------
@step_task("approximate", version="3")
def approximate_group(name: str, surface_refs: list[str], face_budget: int, mm_per_unit: float, seed: int,
                      store_url: str, min_edge_mm: float = TOL.min_edge_mm) -> dict:
    """Approximate one group (its shell structures together) by a papermesh and store it (edges of at least
    `min_edge_mm` at print scale: a group may go below the default, to what a cut piece may have)."""
    logger = run_logger()
    store = Store(store_url)
    parts = [store.get(ref) for ref in surface_refs]
    meshes = [(p["vertices"].values, p["faces"].values) for p in parts]
    names = [str(p.attrs.get("name", r)) for p, r in zip(parts, surface_refs, strict=True)]
    merged = union_if_overlapping(meshes, names) if len(meshes) > 1 else None
    vertices, faces = merged if merged is not None else join_meshes(meshes)
    try:
        result = approximate(vertices, faces, face_budget, mm_per_unit, seed=seed,
                             tol=dataclasses.replace(TOL, min_edge_mm=min_edge_mm))
    except NestcraftError as exc:
        raise type(exc)(exc.problem, f"group {name!r}") from None
    s = result.stats
    ds = xr.Dataset(
        {"vertices": (("vertex", "xyz"), result.vertices), "faces": (("face", "corner"), result.faces)},
        attrs={"name": name, "step": "approximate", "inputs": list(surface_refs),
               # timings stay out of the artifact: its content (and so its hash) must be deterministic
               "stats": {k: v for k, v in dataclasses.asdict(s).items() if k != "seconds"}},
    )
    ref, created = store.put("papermesh", ds)
    logger.info("%s: %d faces in %.2f s, mean %.2f %%, Hausdorff %.2f %% of the diagonal, min angle %.1f, "
                "min edge %.1f mm", name, s.faces, s.seconds, 100 * s.mean_error / s.bbox_diag,
                100 * s.hausdorff / s.bbox_diag, s.min_angle_deg, s.min_edge_mm)
    return {"ref": ref, "created": [ref] if created else [], "stats": dataclasses.asdict(s)}
