"""Rigid-body helpers of the stability step: thin-shell mass properties, hull shrinking, resting
drops, OBJ hull files for pybullet and silencing pybullet's C-level output.

A papercraft piece is a hollow paper shell, so its mass, centre of mass and inertia are those of its
surface (area x grammage), not of a solid.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import os
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection

from nestcraft.errors import MeshError
from nestcraft.geometry.measure import face_areas

RAY_CHUNK = 2_000_000  # ray-triangle pairs per vectorised batch


@dataclass(frozen=True, eq=False)
class ShellInertia:
    """Mass properties of a thin closed paper shell (grams, millimetres)."""

    mass_g: float
    area_mm2: float
    centre: np.ndarray  # (3,) float64, centre of mass
    axes: np.ndarray  # (3, 3) float64, principal axes as columns, a proper rotation
    moments: np.ndarray  # (3,) float64, principal moments of inertia about `centre`, g mm^2


def shell_inertia(vertices: np.ndarray, faces: np.ndarray, grammage_gsm: float, source: str = "mesh") -> ShellInertia:
    """Mass, centre of mass and inertia of the surface of a triangle mesh with uniform areal density.

    Uses the exact second moment of each triangle, A/12 (sum v_i v_i^T + s s^T) with s = sum v_i.

    Parameters
    ----------
    vertices : (V, 3) float64, millimetres
    faces : (F, 3) int64
    grammage_gsm : paper grammage in g/m^2
    """
    tri = np.asarray(vertices, np.float64)[np.asarray(faces, np.int64)]
    area = face_areas(vertices, faces)
    total = float(area.sum())
    if not total > 0 or not grammage_gsm > 0:
        raise MeshError(f"zero surface area or grammage ({total:.3g} mm^2, {grammage_gsm} g/m^2)", source)
    sigma = grammage_gsm * 1e-6  # g / mm^2
    s = tri.sum(axis=1)
    centre = (area[:, None] * s).sum(axis=0) / (3.0 * total)
    second = np.einsum("f,fki,fkj->ij", area, tri, tri) + np.einsum("f,fi,fj->ij", area, s, s)
    second = sigma * second / 12.0 - sigma * total * np.outer(centre, centre)
    inertia = np.trace(second) * np.eye(3) - second
    moments, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    return ShellInertia(sigma * total, total, centre, axes, np.maximum(moments, 0.0))


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) float64 area-weighted unit vertex normals (zero for unused vertices)."""
    V = np.asarray(vertices, np.float64)
    F = np.asarray(faces, np.int64)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    out = np.zeros_like(V)
    for k in range(3):
        np.add.at(out, F[:, k], n)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, norm, out=np.zeros_like(out), where=norm > 0)


INTERIOR_DEPTH = 0.1  # the vertices' centroid serves as interior point if it lies this x `by` inside the shrunk hull


def shrink_hull(points: np.ndarray, by: float) -> np.ndarray:
    """(Q, 3) vertices of the convex hull of `points` with every facet moved inward by `by`.

    Bullet rounds each hull by its collision margin; shrinking the hull by the margin first makes
    the rounded shape lie inside the true hull and coincide with its facets, so touching pieces
    start touching, not overlapping. A hull thinner than 2 `by` vanishes: (0, 3) is returned.

    The intersection needs a point strictly inside the shrunk hull. The centroid of the hull's vertices
    lies inside the hull; when it is deeper than INTERIOR_DEPTH x `by` inside the shrunk one (it is for
    all but slivers), it is used, else the deepest point (Chebyshev centre) is found by a linear program,
    which also tells whether anything is left. Both give the same vertices up to round-off (and order).
    """
    P = np.asarray(points, np.float64)
    hull = ConvexHull(P)
    eq = hull.equations.copy()  # n . x + d <= 0 inside
    eq[:, 3] += by
    centroid = hull.points[hull.vertices].mean(axis=0)
    depth = -float((eq[:, :3] @ centroid + eq[:, 3]).max())  # distance to the nearest shrunk facet plane
    if depth > max(INTERIOR_DEPTH * by, 1e-6 * max(by, 1e-12)):
        return HalfspaceIntersection(eq, centroid).intersections
    return _shrink_by_linprog(eq, by)


def _shrink_by_linprog(eq: np.ndarray, by: float) -> np.ndarray:
    """`shrink_hull` of the shrunk facet planes `eq` from their Chebyshev centre (empty if nothing is left)."""
    res = linprog(
        np.r_[np.zeros(3), -1.0],
        A_ub=np.c_[eq[:, :3], np.ones(len(eq))],
        b_ub=-eq[:, 3],
        bounds=[(None, None)] * 3 + [(0, None)],
        method="highs",
    )
    if res.status != 0 or res.x[3] <= 1e-6 * max(by, 1e-12):
        return np.zeros((0, 3))
    return HalfspaceIntersection(eq, res.x[:3]).intersections


def shrink_hull_by_linprog(points: np.ndarray, by: float) -> np.ndarray:
    """`shrink_hull` always from the Chebyshev centre (the former method; kept for tests and benchmarks)."""
    eq = ConvexHull(np.asarray(points, np.float64)).equations.copy()
    eq[:, 3] += by
    return _shrink_by_linprog(eq, by)


def mesh_digest(vertices: np.ndarray, faces: np.ndarray, *extra: object) -> str:
    """Content hash of a mesh (and of the parameters that a derived result depends on)."""
    h = hashlib.sha256(np.ascontiguousarray(vertices, np.float64).tobytes())
    h.update(np.ascontiguousarray(faces, np.int64).tobytes())
    h.update(repr(extra).encode())
    return h.hexdigest()[:24]


def _height_above(points: np.ndarray, tri: np.ndarray, sign: float) -> np.ndarray:
    """(P,) vertical distance from each point to the nearest triangle below (sign=1) or above (sign=-1)."""
    best = np.full(len(points), np.inf)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    ok = np.abs(det) > 1e-12 * (np.ptp(tri[..., :2], axis=(0, 1)).max() ** 2 + 1e-300)
    a, b, c, det = a[ok], b[ok], c[ok], det[ok]
    step = max(1, RAY_CHUNK // max(len(a), 1))
    for lo in range(0, len(points), step):
        p = points[lo : lo + step, None]
        u = ((b[:, 0] - p[..., 0]) * (c[:, 1] - p[..., 1]) - (c[:, 0] - p[..., 0]) * (b[:, 1] - p[..., 1])) / det
        v = ((c[:, 0] - p[..., 0]) * (a[:, 1] - p[..., 1]) - (a[:, 0] - p[..., 0]) * (c[:, 1] - p[..., 1])) / det
        w = 1.0 - u - v
        inside = (u >= 0) & (v >= 0) & (w >= 0)
        gap = sign * (p[..., 2] - (u * a[:, 2] + v * b[:, 2] + w * c[:, 2]))
        best[lo : lo + step] = np.where(inside & (gap >= 0), gap, np.inf).min(axis=1)
    return best


def drop_distance(moving_vertices, moving_faces, support_vertices, support_faces) -> float:
    """How far a mesh can be lowered (along -z) before it touches a support mesh; inf if nothing is below.

    Checks vertices of each mesh against the faces of the other (vertical rays), which is exact
    whenever the first contact is vertex-on-face (the usual case; edge-on-edge contacts are missed).

    Parameters
    ----------
    moving_vertices : (V, 3) float64
    moving_faces : (F, 3) int64
    support_vertices : (W, 3) float64
    support_faces : (G, 3) int64
    """
    MV, SV = np.asarray(moving_vertices, np.float64), np.asarray(support_vertices, np.float64)
    MT, ST = MV[np.asarray(moving_faces, np.int64)], SV[np.asarray(support_faces, np.int64)]
    down = _height_above(MV[np.unique(moving_faces)], ST, 1.0)
    up = _height_above(SV[np.unique(support_faces)], MT, -1.0)
    return float(min(down.min(), up.min()))


_QUIET_LOCK = threading.Lock()
_QUIET = {"depth": 0, "saved": (-1, -1)}


@contextlib.contextmanager
def quiet_stdout():
    """Silence C-level writes to file descriptors 1 and 2 (pybullet's banner, b3Warning lines, V-HACD progress).

    Redirecting `sys.stdout` is not enough: Bullet writes with printf/fprintf below Python. The
    descriptors are process-wide, so nested or concurrent (threaded) uses share one redirection:
    the first to enter redirects, the last to leave restores.
    """
    with _QUIET_LOCK:
        if _QUIET["depth"] == 0:
            sys.stdout.flush()
            sys.stderr.flush()
            saved = (os.dup(1), os.dup(2))
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 1)
            os.dup2(null, 2)
            os.close(null)
            _QUIET["saved"] = saved
        _QUIET["depth"] += 1
    try:
        yield
    finally:
        with _QUIET_LOCK:
            _QUIET["depth"] -= 1
            if _QUIET["depth"] == 0:
                with contextlib.suppress(Exception):
                    ctypes.CDLL(None).fflush(None)
                saved = _QUIET["saved"]
                os.dup2(saved[0], 1)
                os.dup2(saved[1], 2)
                os.close(saved[0])
                os.close(saved[1])


def write_hulls_obj(path: Path, parts: tuple[np.ndarray, ...], scale: float = 1.0) -> None:
    """Write point sets as an OBJ with one object per convex hull (pybullet loads it as a compound)."""
    path.write_text(hulls_obj_text(parts, scale))


def hulls_obj_text(parts: tuple[np.ndarray, ...], scale: float = 1.0) -> str:
    """The text `write_hulls_obj` writes (a cached body keeps it, so its hulls are not rebuilt for every check).

    Each object's vertex and face lines are formatted by one `%` of a repeated line over its flat values: the
    digits of one f-string per number (both are Python's %.9g and %d) at a fraction of its cost, which was half
    of this function's (the rest is Qhull's)."""
    chunks, base = [], 1
    for i, points in enumerate(parts):
        hull = ConvexHull(np.asarray(points, np.float64) * scale)
        simplices = hull.simplices
        used = np.unique(simplices)
        remap = np.zeros(len(hull.points), np.int64)
        remap[used] = np.arange(len(used)) + base
        chunks.append(f"o hull_{i}\n")
        chunks.append(("v %.9g %.9g %.9g\n" * len(used)) % tuple(hull.points[used].ravel().tolist()))
        chunks.append(("f %d %d %d\n" * len(simplices)) % tuple(remap[simplices].ravel().tolist()))
        base += len(used)
    return "".join(chunks) or "\n"


def read_obj_parts(path: Path) -> tuple[np.ndarray, ...]:
    """Point sets of the objects of an OBJ file (the vertices each object's faces use)."""
    verts, groups = [], []
    for line in path.read_text().splitlines():
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "v":
            verts.append([float(x) for x in tok[1:4]])
        elif tok[0] in ("o", "g") or (tok[0] == "f" and not groups):
            groups.append([])
        if tok[0] == "f":
            groups[-1] += [int(x.split("/")[0]) for x in tok[1:]]
    V = np.asarray(verts, np.float64)
    return tuple(V[np.unique(np.asarray(g)) - 1] for g in groups if g)
