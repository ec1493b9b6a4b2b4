"""Shrink-wrap: a finely subdivided sphere, mapped onto the convex hull of a structure, that moves onto it.

This is step (b, first half) of Schindler et al.: the wrap is a genus-0 surface by construction, so it
ignores handles, cavities and separate components of the input (a group of structures shares one wrap).
Every iteration pulls wrap vertices towards their closest structure points, lets structure samples
attract their nearest wrap vertex (so the wrap enters concavities) and regularises with tangential
relaxation plus a decaying Laplacian, reverting any step that would flip a face.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymeshlab
import scipy.sparse as sp
from scipy.spatial import ConvexHull, cKDTree

from nestcraft.errors import MeshError
from nestcraft.geometry.creation import icosphere
from nestcraft.geometry.measure import face_cross, face_normals
from nestcraft.geometry.topology import vertex_adjacency
from nestcraft.tolerances import TOL

HULL_POINTS = 1000  # the wrap starts on the hull of this many sample points (hull cost grows with it)
ORDER_MIN = 256  # fewer queries are asked as they come (sorting them would cost more than it saves)
TANGENTIAL_PULL = 0.2  # share of the tangential part of the closest-point pull (more bunches vertices)
SAMPLE_TREE = {"leafsize": 32, "balanced_tree": False, "compact_nodes": False}  # k-d tree of a surface
# sample: the queries from off the surface (a coarse papermesh's points) visit fewer nodes with leaves of 32 than
# with scipy's 16, and the sliding-midpoint splits without shrunk boxes halve their cost again (hippocampus,
# recorded queries: refine_fit's 1.32 -> 0.49 CPU s, the fidelity's 0.86 -> 0.49; the CPU s of queries near
# the surface within 10 %: Colin27's head); nearest neighbours are exact whatever the options, so every
# result is the same


@dataclass(frozen=True)
class SurfaceSample:
    """Area-weighted points on a triangle surface, with the normal of the face each lies on."""

    points: np.ndarray  # (P, 3) float64
    normals: np.ndarray  # (P, 3) float64, unit
    face_index: np.ndarray  # (P,) int64
    tree: cKDTree | None  # None when drawn without one (`sample_surface(..., tree=False)`): no `closest`

    def nearest(self, query: np.ndarray, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """`self.tree.query(query, k)`, the queries asked in `spatial_order` (each query's answer is its own,
        whatever the order: the same arrays, for less CPU on scattered queries)."""
        return ordered_query(self.tree, query, k)

    def closest(self, query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Approximate closest surface points: nearest sample, then projection onto its face plane.

        Returns
        -------
        points : (Q, 3) float64
        sample_index : (Q,) int64
        """
        _, idx = self.nearest(query)
        n = self.normals[idx]
        d = np.einsum("ij,ij->i", query - self.points[idx], n)
        return query - d[:, None] * n, idx


def spatial_order(points: np.ndarray) -> np.ndarray:
    """(P,) int64 order of the points along a Morton (Z-order) curve over their bounding box, 10 bits a
    coordinate: neighbours in the order are near in space, so consecutive k-d tree queries share nodes."""
    lo = points.min(axis=0)
    span = np.maximum(points.max(axis=0) - lo, np.finfo(float).tiny)
    cell = np.clip((points - lo) / span * 1023, 0, 1023).astype(np.uint64)
    code = np.zeros(len(points), np.uint64)
    for axis in range(3):
        x = cell[:, axis]
        x = (x | (x << np.uint64(16))) & np.uint64(0x030000FF)
        x = (x | (x << np.uint64(8))) & np.uint64(0x0300F00F)
        x = (x | (x << np.uint64(4))) & np.uint64(0x030C30C3)
        x = (x | (x << np.uint64(2))) & np.uint64(0x09249249)
        code |= x << np.uint64(axis)
    return np.argsort(code, kind="stable")


def ordered_query(tree: cKDTree, query: np.ndarray, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """`tree.query(query, k, workers=1)` with the queries asked in `spatial_order` and the answers put back:
    every query's answer is computed on its own, so the arrays are the same; scattered queries (a random
    surface sample's) cost a third to a half less CPU (hippocampus: 30 k queries, k=6, 0.65 -> 0.35 s)."""
    query = np.asarray(query, dtype=np.float64)
    if len(query) < ORDER_MIN or not np.isfinite(query).all():
        return tree.query(query, k=k, workers=1)
    order = spatial_order(query)
    d, i = tree.query(query[order], k=k, workers=1)
    dist, index = np.empty_like(d), np.empty_like(i)
    dist[order], index[order] = d, i
    return dist, index


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int = 0, tree: bool = True
                   ) -> SurfaceSample:
    """Draw `n` points uniformly by area (deterministic for a seed).

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    n : number of points
    seed : seed of the numpy Generator
    tree : build the k-d tree of the points (closest-point queries); the fit's own samples need none
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    cross = face_cross(V, F)
    dbl = np.linalg.norm(cross, axis=1)
    total = dbl.sum()
    if not total > 0:
        raise MeshError("surface has zero area; nothing to sample")
    rng = np.random.default_rng(seed)
    cum = np.cumsum(dbl)
    fi = np.minimum(np.searchsorted(cum, rng.random(n) * cum[-1], side="right"), len(F) - 1)
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    t = V[F[fi]]  # the drawn faces' corners only (not all of them: Colin27's head has 372 k faces)
    pts = (1 - s)[:, None] * t[:, 0] + (s * (1 - r2))[:, None] * t[:, 1] + (s * r2)[:, None] * t[:, 2]
    normals = cross[fi] / np.maximum(dbl[fi], np.finfo(float).tiny)[:, None]
    return SurfaceSample(pts, normals, fi.astype(np.int64), cKDTree(pts, **SAMPLE_TREE) if tree else None)


def hull_wrap(points: np.ndarray, level: int) -> tuple[np.ndarray, np.ndarray]:
    """An icosphere radially projected from the points' centroid onto their convex hull.

    Returns
    -------
    vertices : (W, 3) float64
    faces : (2W - 4, 3) int64, outward
    """
    step = max(1, len(points) // HULL_POINTS)
    hull = ConvexHull(points[::step])
    center = hull.points[hull.vertices].mean(axis=0)
    U, F = icosphere(level)
    normal, offset = hull.equations[:, :3], hull.equations[:, 3]
    slack = -(offset + normal @ center)  # > 0: distance of the centre from each facet plane
    t = np.empty(len(U))
    for lo in range(0, len(U), 2048):
        cos = U[lo : lo + 2048] @ normal.T
        with np.errstate(divide="ignore", invalid="ignore"):
            dist = np.where(cos > TOL.hull_cos_eps, slack / cos, np.inf)
        t[lo : lo + 2048] = dist.min(axis=1)
    return center + t[:, None] * U, F


def umbrella(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """(V, V) row-normalised adjacency: `A @ X` is the mean of each vertex's neighbours."""
    A = vertex_adjacency(faces, n_vertices)
    return sp.diags(1.0 / np.asarray(A.sum(axis=1)).ravel()) @ A


def shrink_wrap(
    sample: SurfaceSample, attract: np.ndarray, level: int = 4, rounds: int = 4, iterations: int = 10
) -> tuple[np.ndarray, np.ndarray]:
    """Wrap a structure, given by a dense sample, with a deformed icosphere.

    Parameters
    ----------
    sample : dense sample of the structure's surface (closest-point queries)
    attract : (A, 3) float64, structure points that pull their nearest wrap vertex (concavities)
    level : icosphere subdivision level of the initial wrap
    rounds : deformation rounds; between rounds the wrap is isotropically remeshed
    iterations : deformation steps per round

    Returns
    -------
    vertices : (W, 3) float64
    faces : (2W - 4, 3) int64, outward, genus 0
    """
    W, F = hull_wrap(sample.points, level)
    e = F[:, [0, 1]]
    h = float(np.linalg.norm(W[e[:, 0]] - W[e[:, 1]], axis=1).mean())
    for r in range(rounds):
        if r:
            W, F = remesh(W, F, h)
        W = _deform(W, F, sample, attract, iterations, final=r == rounds - 1)
    return W, F


def remesh(vertices: np.ndarray, faces: np.ndarray, edge: float, iterations: int = 3):
    """Isotropic remeshing (pymeshlab) towards a target edge length; keeps the topology."""
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=vertices, face_matrix=faces.astype(np.int32)))
    ms.meshing_isotropic_explicit_remeshing(
        iterations=iterations, targetlen=pymeshlab.PureValue(edge), checksurfdist=False, featuredeg=180
    )
    m = ms.current_mesh()
    return m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64)


def _deform(W, F, sample, attract, iterations, final):
    A = umbrella(F, len(W))
    inc = incidence(F, len(W))
    e = F[:, [0, 1]]
    h = float(np.linalg.norm(W[e[:, 0]] - W[e[:, 1]], axis=1).mean())
    fn = face_cross(W, F)  # each later step's comes from _revert_flips (its last test of the accepted step)
    for it in range(iterations):
        frac = it / max(iterations - 1, 1)
        N = inc @ fn
        N /= np.maximum(np.linalg.norm(N, axis=1, keepdims=True), np.finfo(float).tiny)
        target, _ = sample.closest(W)
        dist = np.linalg.norm(target - W, axis=1)
        weight = 1.0 / (1.0 + (dist / (3 * h)) ** 2)
        _, near = cKDTree(W).query(attract, workers=1)
        count = np.bincount(near, minlength=len(W))
        pull = np.stack([np.bincount(near, weights=attract[:, k], minlength=len(W)) for k in range(3)], axis=1)
        has = count > 0
        pulled = pull[has] / count[has, None]
        target[has] = (weight[has, None] * target[has] + pulled) / (1 + weight[has, None])
        weight[has] = 1.0
        move = target - W
        move_n = np.einsum("ij,ij->i", move, N)[:, None] * N
        W_new = W + 0.5 * weight[:, None] * (move_n + TANGENTIAL_PULL * (move - move_n))
        lap = A @ W_new - W_new
        lap_n = np.einsum("ij,ij->i", lap, N)[:, None] * N
        smooth_n = 0.3 * (1 - frac) + (0.05 if final else 0.15)
        W_new = W_new + 0.5 * (lap - lap_n) + smooth_n * lap_n
        W, fn = _revert_flips(W, W_new, F, fn)
        if fn is None:
            fn = face_cross(W, F)
    return W


def incidence(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """(V, F) vertex-face incidence: `inc @ per_face` sums face values at each vertex."""
    rows = faces.ravel()
    cols = np.repeat(np.arange(len(faces)), 3)
    return sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_vertices, len(faces)))


def _unit_rows(cross: np.ndarray) -> np.ndarray:
    """`measure.face_normals` from its face cross products (the same operations): unit rows, zero rows kept."""
    norm = np.linalg.norm(cross, axis=1, keepdims=True)
    return np.divide(cross, norm, out=np.zeros_like(cross), where=norm > 0)


def _revert_flips(old: np.ndarray, new: np.ndarray, faces: np.ndarray, old_cross: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray | None]:
    """Halve, up to four times, then undo the moves of the vertices of faces whose normal turns by more than
    ~78 degrees; `old_cross` is `face_cross(old, faces)`. Returns the positions and their face cross products
    when the last test saw them unchanged (the next step's `old_cross`: one face_cross a step instead of three,
    the same arrays), else None."""
    n_old = _unit_rows(old_cross)
    for _ in range(4):
        cross = face_cross(new, faces)
        bad = np.einsum("ij,ij->i", n_old, _unit_rows(cross)) < 0.2
        if not bad.any():
            return new, cross
        idx = np.unique(faces[bad])
        new[idx] = 0.5 * (old[idx] + new[idx])
    bad = np.einsum("ij,ij->i", n_old, face_normals(new, faces)) < 0.2
    new[np.unique(faces[bad])] = old[np.unique(faces[bad])]
    return new, None
