"""The cap of a cut: a quality triangulation of the planar section of the envelope (2D).

The section is bounded by the rim loops of the outer surface and of the cavities. Loops nested an even
number of times are outer boundaries, the others holes (even-odd rule), so several components and
nested loops of a non-convex outer are handled. Each component gets a constrained Delaunay
triangulation of its boundary vertices (GEOS, through shapely), which keeps every rim edge and adds no
boundary vertex: the cap then shares the rim exactly with the side surfaces. Triangles under the angle
limit get interior Steiner points (circumcentre, centroid, or the apex of an isosceles triangle on either
side of one of its edges) with Lawson flips, each kept only if it reduces the bad triangles without an
edge under the limit. Edges between boundary vertices cannot be lengthened here: the caller moves or
splits rim vertices (`tasks/cut/envelope.py`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from nestcraft.errors import MeshError

MAX_STEINER = 200
APEX_HEIGHTS = (0.87, 0.6, 0.4)  # Steiner candidates at these heights (in edge lengths) over a bad triangle's edges
SEGMENT_CLEARANCE = 0.25  # Steiner points keep this many min edges from the rim


@dataclass(frozen=True)
class Cap:
    """A triangulated cap in plane coordinates."""

    steiner: np.ndarray  # (S, 2) float64, interior points added after the P boundary points
    triangles: np.ndarray  # (T, 3) int64 into concat(points, steiner), counter-clockwise
    min_angle_deg: float
    min_edge: float
    components: int


def plane_basis(normal: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal in-plane axes e1, e2 with e1 x e2 = normal (deterministic)."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    helper = np.eye(3)[int(np.argmin(np.abs(n)))]
    e1 = np.cross(helper, n)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(n, e1)])


def loop_depths(points: np.ndarray, loops: list[np.ndarray]) -> np.ndarray:
    """(L,) int64: how many other loops contain each loop (loops do not cross)."""
    polys = [shapely.Polygon(points[lp]) for lp in loops]
    depth = np.zeros(len(loops), np.int64)
    for i, lp in enumerate(loops):
        x, y = points[lp[0]]
        depth[i] = sum(bool(shapely.contains_xy(p, x, y)) for j, p in enumerate(polys) if j != i)
    return depth


def triangulate_cap(points: np.ndarray, loops: list[np.ndarray], min_angle_deg: float, min_edge: float) -> Cap:
    """Triangulate the even-odd region of non-crossing loops.

    Parameters
    ----------
    points : (P, 2) float64, the rim vertices in plane coordinates
    loops : vertex indices of each closed loop (first vertex not repeated)
    min_angle_deg, min_edge : limits the Steiner refinement aims at

    Returns
    -------
    Cap (check its `min_angle_deg` and `min_edge`: boundary-only edges cannot be lengthened here)
    """
    P = np.asarray(points, float)
    depth = loop_depths(P, loops)
    tris: list[tuple[int, int, int]] = []
    lookup = {(float(x), float(y)): i for i, (x, y) in enumerate(P)}
    shells = [i for i in np.argsort(depth, kind="stable") if depth[i] % 2 == 0]
    for s in shells:
        outer = shapely.Polygon(P[loops[s]])
        holes = [h for h in range(len(loops))
                 if depth[h] == depth[s] + 1 and outer.contains(shapely.Point(P[loops[h][0]]))]
        poly = shapely.Polygon(P[loops[s]], [P[loops[h]] for h in holes])
        if not poly.is_valid:
            raise MeshError(f"the section is not a simple polygon with holes ({shapely.is_valid_reason(poly)})", "cap")
        for t in shapely.get_parts(shapely.constrained_delaunay_triangles(poly)):
            xy = np.asarray(t.exterior.coords)[:3]
            idx = [lookup.get((float(x), float(y)), -1) for x, y in xy]
            if min(idx) < 0:  # GEOS keeps the input coordinates; a new one would not be on the rim
                raise MeshError("the constrained triangulation added a boundary vertex", "cap")
            tris.append(tuple(idx))
    mesh = _Mesh2D(P, tris, [lp for lp in loops])
    mesh.refine(np.radians(min_angle_deg), min_edge)
    T = np.array(mesh.T, np.int64).reshape(-1, 3)
    Q = np.array(mesh.P)
    ang, edge = triangle_quality(Q, T)
    return Cap(Q[len(P):].reshape(-1, 2), T, float(np.degrees(ang.min())), float(edge.min()), len(shells))


def triangle_quality(P: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T,) smallest angle (radians) and (T,) shortest edge of each triangle."""
    t = P[T]
    e = t[:, [1, 2, 0]] - t
    L = np.linalg.norm(e, axis=2)
    ang = []
    for k in range(3):
        a, b = e[:, k], -e[:, (k + 2) % 3]
        ang.append(np.arctan2(np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), (a * b).sum(axis=1)))
    return np.min(ang, axis=0), L.min(axis=1)


def _orient(a, b, c) -> float:
    return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))


def _in_circle(a, b, c, d) -> bool:
    """d strictly inside the circumcircle of counter-clockwise triangle abc."""
    m = np.array([[a[0] - d[0], a[1] - d[1], (a[0] - d[0]) ** 2 + (a[1] - d[1]) ** 2],
                  [b[0] - d[0], b[1] - d[1], (b[0] - d[0]) ** 2 + (b[1] - d[1]) ** 2],
                  [c[0] - d[0], c[1] - d[1], (c[0] - d[0]) ** 2 + (c[1] - d[1]) ** 2]])
    return float(np.linalg.det(m)) > 1e-12 * float(np.abs(m).max()) ** 2


class _Mesh2D:
    """A constrained triangulation: counter-clockwise triangles, loop edges never flipped."""

    def __init__(self, P, tris, loops):
        self.P = [np.asarray(p, float) for p in P]
        self.T = [t if _orient(*(P[x] for x in t)) > 0 else (t[0], t[2], t[1]) for t in tris]
        self.fixed = {frozenset((int(lp[k]), int(lp[(k + 1) % len(lp)]))) for lp in loops for k in range(len(lp))}
        ends = sorted(tuple(sorted(e)) for e in self.fixed)
        self.segments = np.array([[self.P[a], self.P[b]] for a, b in ends])

    def refine(self, floor: float, min_edge: float) -> None:
        """Insert Steiner points into triangles with an angle under `floor` (radians), worst first."""
        tried: set[tuple[int, int, int]] = set()
        for _ in range(MAX_STEINER):
            ang, _ = triangle_quality(np.array(self.P), np.array(self.T))
            order = [i for i in np.argsort(ang, kind="stable")
                     if ang[i] < floor and tuple(sorted(self.T[i])) not in tried]
            if not order:
                return
            i = order[0]
            tried.add(tuple(sorted(self.T[i])))
            n_bad, worst = int((ang < floor).sum()), float(ang.min())
            for q in self._candidates(i):
                if self._insert_if_better(q, floor, min_edge, n_bad, worst):
                    break

    def _candidates(self, i):
        """Circumcentre, centroid, then apexes of isosceles triangles on either side of the edges, longest
        edge first."""
        t = self.T[i]
        a, b, c = (self.P[x] for x in t)
        d = 2 * _orient(a, b, c)
        out = []
        if abs(d) > 0:
            ux = ((a @ a) * (b[1] - c[1]) + (b @ b) * (c[1] - a[1]) + (c @ c) * (a[1] - b[1])) / d
            uy = ((a @ a) * (c[0] - b[0]) + (b @ b) * (a[0] - c[0]) + (c @ c) * (b[0] - a[0])) / d
            out.append(np.array([ux, uy]))
        out.append((a + b + c) / 3)
        for k in np.argsort([-np.linalg.norm(self.P[t[(k + 1) % 3]] - self.P[t[k]]) for k in range(3)]):
            p, q = self.P[t[k]], self.P[t[(k + 1) % 3]]
            e = q - p
            left = np.array([-e[1], e[0]])  # the triangle's side of p -> q; the other side flattens a sliver
            out += [(p + q) / 2 + sign * h * left for sign in (1, -1) for h in APEX_HEIGHTS]
        return out

    def _insert_if_better(self, q, floor, min_edge, n_bad, worst) -> bool:
        P = np.array(self.P)
        if np.linalg.norm(P - q, axis=1).min() < min_edge:
            return False
        s = self.segments
        ab = s[:, 1] - s[:, 0]
        t = np.clip(((q - s[:, 0]) * ab).sum(axis=1) / np.maximum((ab * ab).sum(axis=1), 1e-300), 0, 1)
        if np.linalg.norm(s[:, 0] + t[:, None] * ab - q, axis=1).min() < SEGMENT_CLEARANCE * min_edge:
            return False
        host = next((k for k, tr in enumerate(self.T) if all(
            _orient(self.P[tr[j]], self.P[tr[(j + 1) % 3]], q) > 0 for j in range(3))), None)
        if host is None:
            return False  # outside the cap
        saved = (list(self.P), list(self.T))
        k = len(self.P)
        self.P.append(q)
        a, b, c = self.T[host]
        self.T[host] = (a, b, k)
        self.T += [(b, c, k), (c, a, k)]
        self._lawson([(a, b), (b, c), (c, a)])
        ang, edge = triangle_quality(np.array(self.P), np.array(self.T))
        if edge.min() >= min(min_edge, float(triangle_quality(np.array(saved[0]), np.array(saved[1]))[1].min())) and (
            (ang < floor).sum() < n_bad or ((ang < floor).sum() == n_bad and ang.min() > worst + 1e-9)
        ):
            return True
        self.P, self.T = saved
        return False

    def _lawson(self, stack: list[tuple[int, int]]) -> None:
        for _ in range(10 * len(self.T) + 100):
            if not stack:
                return
            u, v = stack.pop()
            if frozenset((u, v)) in self.fixed:
                continue
            own = {(t[j], t[(j + 1) % 3]): i for i, t in enumerate(self.T) for j in range(3)}
            i, j = own.get((u, v)), own.get((v, u))
            if i is None or j is None:
                continue
            a = next(x for x in self.T[i] if x not in (u, v))
            b = next(x for x in self.T[j] if x not in (u, v))
            if _in_circle(self.P[u], self.P[v], self.P[a], self.P[b]):
                self.T[i], self.T[j] = (a, u, b), (b, v, a)
                stack += [(u, b), (b, v), (v, a), (a, u)]
