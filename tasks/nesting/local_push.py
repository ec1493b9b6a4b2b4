"""Touching nests: push an inner papermesh in where it touches or nearly touches its parent, smoothly.

Layered anatomical surfaces often share a wall (zero thickness there), and segmentation leaves a few voxels of
overlap; their papermeshes then cross along that wall. The vertex push of `fit.py` moves only the vertices
that come too close, which leaves an inner edge crossing an outer edge where neither end is close, and a
uniform shrink about the centroid cannot move a wall that passes near the centroid. Here every feature that
comes closer than the target (an inner vertex near or outside the outer, an outer vertex near an inner face,
an inner edge near an outer edge: all found as close face pairs) asks its inner vertices to move inward by
what is missing; the asks are spread over the inner mesh with a smooth bump of geodesic reach `FALLOFF` times
the push, so a wall moves as a whole (nearly a translation) and the ring around it follows with a slope of
at most 1 / FALLOFF, while the rest of the mesh stays put. Every step keeps the faces (closed, genus 0) and
is guarded: a step that flips a face, makes an angle or an edge too small, or makes the mesh cross itself
is halved where it does so, then undone there. A push that stalls is retried with a wider reach.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from nestcraft.geometry.distance import barycentric
from nestcraft.geometry.measure import face_normals
from nestcraft.geometry.solids import to_manifold
from nestcraft.tasks.nesting.proximity import close_face_pairs, point_mesh_distance, winding_number

FALLOFF = 3.0  # a push fades to zero over this many times its depth (geodesic): the ring around it tilts by
# at most atan(1/3) ~ 18 degrees, so its faces keep their shape
MIN_REACH_EDGES = 1.0  # ... and over at least this many mean edge lengths, so a lone vertex drags its ring
REACH_STEPS = (1.0, 2.0, 4.0)  # the reach is widened by these factors when a push stalls
ITERATIONS = 20  # measure-and-push rounds per reach
HALVINGS = 6  # a step that breaks a face is halved this often at its vertices before it is undone there


@dataclass(frozen=True)
class PushOutcome:
    """A successful push: the moved vertices, the gap reached, rounds taken and the reach factor used."""

    vertices: np.ndarray  # (V, 3) float64
    gap: float
    iterations: int
    reach: float


def deficits(X: np.ndarray, F: np.ndarray, OV: np.ndarray, OF: np.ndarray, target: float
             ) -> tuple[np.ndarray, np.ndarray]:
    """How far each inner vertex must move inward, and along which unit direction.

    An inner vertex closer than `target` to the outer (or outside it) moves along the line to its closest
    outer point until `target` inside; every inner face that an outer feature comes closer than `target` to
    moves its corners along its inward normal so that its closest point moves by what is missing (barycentric
    share: a corner far from that point barely moves). The larger ask wins.

    Returns
    -------
    need : (V,) float64, >= 0
    direction : (V, 3) float64, unit (zero where need is 0)
    """
    need = np.zeros(len(X))
    direction = np.zeros_like(X)
    d, q, f = point_mesh_distance(X, OV, OF)
    inside = winding_number(X, OV, OF) > 0.5
    signed = np.where(inside, d, -d)
    short = target - signed
    ask = short > 0
    if ask.any():
        diff = np.where(inside[:, None], X - q, q - X)[ask]
        n = np.linalg.norm(diff, axis=1, keepdims=True)
        inward_outer = -face_normals(OV, OF)[f[ask]]
        direction[ask] = np.where(n > 1e-12 * max(target, 1e-300), diff / np.maximum(n, 1e-300), inward_outer)
        need[ask] = short[ask]
    ia, _, dp, pa, _ = close_face_pairs(X, F, OV, OF, target)
    if len(ia):
        inward = -face_normals(X, F)[ia]
        tri = X[F[ia]]
        b = barycentric(pa, tri[:, 0], tri[:, 1], tri[:, 2])
        share = b / np.maximum((b**2).sum(axis=1, keepdims=True), 1e-300)  # sum_k b_k share_k = 1
        for k in range(3):
            v = F[ia, k]
            miss = (target - dp) * share[:, k]
            order = np.argsort(miss)  # larger asks last, so they win the assignment below
            v, m, u = v[order], miss[order], inward[order]
            bigger = m > need[v]
            need[v[bigger]], direction[v[bigger]] = m[bigger], u[bigger]
    return need, direction


def geodesic_reach(V: np.ndarray, F: np.ndarray, sources: np.ndarray, limit: float) -> np.ndarray:
    """(S, V) edge-path distances from each source vertex, inf beyond `limit`."""
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    w = np.linalg.norm(V[e[:, 0]] - V[e[:, 1]], axis=1)
    g = sp.coo_matrix((w, (e[:, 0], e[:, 1])), shape=(len(V), len(V))).tocsr()
    return dijkstra(g, directed=False, indices=sources, limit=limit)


def spread(V: np.ndarray, F: np.ndarray, need: np.ndarray, direction: np.ndarray, reach_factor: float
           ) -> np.ndarray:
    """(V, 3) smooth displacement: each ask spread with the bump (1 - (g / R)^2)^2 over geodesic distance g,
    R = reach_factor x max(FALLOFF x ask, MIN_REACH_EDGES x mean edge); overlapping asks are averaged, and
    every asking vertex gets at least its own ask along its own direction."""
    src = np.flatnonzero(need > 0)
    if not len(src):
        return np.zeros_like(V)
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    mean_edge = float(np.linalg.norm(V[e[:, 0]] - V[e[:, 1]], axis=1).mean())
    R = reach_factor * np.maximum(FALLOFF * need[src], MIN_REACH_EDGES * mean_edge)
    g = geodesic_reach(V, F, src, float(R.max()))
    t = np.clip(g / R[:, None], 0.0, 1.0)
    w = (1.0 - t**2) ** 2  # (S, V), 1 at the source, 0 beyond its reach
    total = w.sum(axis=0)
    D = (w.T @ (need[src, None] * direction[src])) / np.maximum(total, 1.0)[:, None]
    along = np.einsum("ij,ij->i", D[src], direction[src])
    lack = np.maximum(need[src] - along, 0.0)
    D[src] += lack[:, None] * direction[src]
    return D


def smooth_push(V: np.ndarray, F: np.ndarray, OV: np.ndarray, OF: np.ndarray, target: float,
                ok: Callable[[np.ndarray], tuple[bool, float]],
                invalid: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> PushOutcome | None:
    """Push the inner (V, F) in until `ok`, with guarded smooth steps; None if no reach gets there.

    `invalid(new, old)` gives the (F,) faces a step from `old` to `new` breaks (flip, angle, edge, crossing).
    """
    for factor in REACH_STEPS:
        X = V.copy()
        for it in range(1, ITERATIONS + 1):
            need, direction = deficits(X, F, OV, OF, target)
            if not (need > 0).any():
                break
            new = X + spread(X, F, need, direction, factor)
            for _ in range(HALVINGS):
                bad = invalid(new, X)
                if not bad.any():
                    break
                idx = np.unique(F[bad])
                new[idx] = 0.5 * (new[idx] + X[idx])
            bad = invalid(new, X)
            new[np.unique(F[bad])] = X[np.unique(F[bad])]
            if np.array_equal(new, X):
                break
            X = new
            good, gap = ok(X)
            if good:
                return PushOutcome(X, gap, it, factor)
    return None


def outside_figures(V: np.ndarray, F: np.ndarray, OV: np.ndarray, OF: np.ndarray) -> tuple[float, float]:
    """How much of the closed inner (V, F) lies outside the closed outer: (deepest outside vertex's distance
    to the outer, share of the inner's volume outside), in the meshes' units."""
    d = point_mesh_distance(V, OV, OF)[0]
    out = winding_number(V, OV, OF) <= 0.5
    inner = to_manifold(V, F, "inner papermesh")
    share = (inner - to_manifold(OV, OF, "outer papermesh")).volume() / max(inner.volume(), np.finfo(float).tiny)
    return float(d[out].max()) if out.any() else 0.0, float(share)
