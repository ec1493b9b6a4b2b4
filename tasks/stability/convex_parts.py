"""Convex decompositions of closed papercraft pieces for Bullet, which collides dynamic bodies only as
convex hulls or compounds of hulls.

`slab_parts` is our own deterministic decomposition: one thin convex slab under each convex patch
of the surface, so the collision surface *is* the paper surface and a cavity stays open.
`vhacd_parts` wraps pybullet's V-HACD (volumetric voxels: slower, approximate, closes small gaps).
Both are cached in the process by mesh content hash.
"""

from __future__ import annotations

import tempfile
from collections import deque
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull

from nestcraft.errors import MeshError
from nestcraft.geometry.measure import face_normals, signed_volume
from nestcraft.geometry.topology import unique_edges
from nestcraft.tasks.stability.physics import RAY_CHUNK, mesh_digest, quiet_stdout, read_obj_parts

_CACHE_SIZE = 512  # decompositions kept per process, by mesh content hash
_SLAB_CACHE: dict[str, tuple[np.ndarray, ...]] = {}
_VHACD_CACHE: dict[str, tuple[np.ndarray, ...]] = {}


def is_convex(vertices: np.ndarray, faces: np.ndarray, tol_mm: float) -> bool:
    """Whether a closed mesh equals its convex hull up to a mean gap of `tol_mm`."""
    volume = signed_volume(vertices, faces)
    hull = ConvexHull(np.asarray(vertices, np.float64)[np.unique(faces)])
    return bool(hull.volume - volume <= tol_mm * hull.area)


def inward_thickness(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) float64: material thickness under each face, the shortest inward ray from 4 points of it.

    Rays start at the centroid and at the midpoints between centroid and corners and run along the
    inward normal to the first other face they hit (inf if none, i.e. an open or inverted mesh).

    Only the faces a ray can hit are intersected: a hit lies in the face, so within the face's radius (its
    farthest corner from its centroid) of the centroid, and no farther behind the ray's origin than that. The
    test keeps every such face with a slack of `THICKNESS_SLACK` x the mesh size, far above its round-off, and
    the faces kept are intersected by the formulas applied to every ray-face pair before (`_ray_hits`), so the
    thicknesses are bitwise those of the exhaustive test (5-7 % of the pairs on Colin27's pieces; a third of
    the CPU seconds).
    """
    V = np.asarray(vertices, np.float64)
    F = np.asarray(faces, np.int64)
    tri = V[F]
    centroid = tri.mean(axis=1)
    origins = np.concatenate([centroid[:, None], 0.5 * (tri + centroid[:, None])], axis=1).reshape(-1, 3)
    direction = np.repeat(-face_normals(V, F), 4, axis=0)
    own = np.repeat(np.arange(len(F)), 4)
    best = np.full(len(origins), np.inf)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    reach = np.linalg.norm(tri - centroid[:, None], axis=2).max(axis=1)
    reach = reach + THICKNESS_SLACK * max(float(np.ptp(V, axis=0).max()) if len(V) else 0.0, 1e-300)
    step = max(1, RAY_CHUNK // max(len(F), 1))
    for lo in range(0, len(origins), step):
        o, d = origins[lo : lo + step], direction[lo : lo + step]
        # (r, F) by coordinates, not matrix products: OpenBLAS would thread these and its threads would spin on
        w = [centroid[None, :, k] - o[:, None, k] for k in range(3)]  # from each ray's origin to each centroid
        along = w[0] * d[:, None, 0] + w[1] * d[:, None, 1] + w[2] * d[:, None, 2]  # the centroid's depth on the ray
        off2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2] - along * along  # its squared distance off the ray
        near = (along > -reach[None]) & (off2 <= reach[None] ** 2)
        near &= np.arange(len(F))[None] != own[lo : lo + step, None]
        r, f = np.nonzero(near)
        t, hit = _ray_hits(o[r], d[r], tri[f, 0], e1[f], e2[f])
        np.minimum.at(best, lo + r[hit], t[hit])
    return best.reshape(-1, 4).min(axis=1)


THICKNESS_SLACK = 1e-6  # of the mesh size: how far off a face's reach a ray may pass and still be intersected


def _ray_hits(o: np.ndarray, d: np.ndarray, a: np.ndarray, e1: np.ndarray, e2: np.ndarray):
    """Moller-Trumbore for K ray-triangle pairs (rows: origin, direction, corner a and edges a->b, a->c, (K, 3)):
    the ray parameter t (K,) and whether the ray hits the triangle ahead of its origin (K,) bool."""
    p = _cross(d, e2)
    det = np.einsum("ki,ki->k", p, e1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        t0 = o - a
        u = np.einsum("ki,ki->k", t0, p) * inv
        q = _cross(t0, e1)
        v = np.einsum("ki,ki->k", d, q) * inv
        t = np.einsum("ki,ki->k", e2, q) * inv
        hit = (np.abs(det) > 1e-300) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    return t, hit


def _is_cap(V, F, normals, members, neighbours, member_mask, tol, P=None, edges=None):
    """Whether faces `members` form a convex cap: no vertex above a face plane or outside a boundary edge.
    `P`: their vertices, V[np.unique(F[members])], if the caller has them; `edges`: the mesh's `_Edges`, if the
    caller has them (the boundary edges' sides are then looked up, not computed per test)."""
    idx = np.asarray(members)
    P = V[np.unique(F[idx])] if P is None else P
    above = np.einsum("mpi,mi->mp", P[None] - V[F[idx, 0]][:, None], normals[idx])
    if above.max() > tol:
        return False
    corner = np.broadcast_to(np.arange(3), (len(idx), 3))
    boundary = ~member_mask[neighbours[idx]]  # (m, 3): edge (f[i], f[i+1]) leaves the cluster
    if not boundary.any():
        return True
    fi, ci = np.broadcast_to(idx[:, None], (len(idx), 3))[boundary], corner[boundary]
    a = V[F[fi, ci]]
    if edges is None:
        side = _cross(V[F[fi, (ci + 1) % 3]] - a, normals[fi])
        side /= np.linalg.norm(side, axis=1, keepdims=True)
    else:
        side = edges.cap_side[fi, ci]
    return bool(np.einsum("epi,ei->ep", P[None] - a[:, None], side).max() <= tol)


class _Edges:
    """Per face corner k of a mesh, what `_is_cap` and `_border` derive from edge (f[k], f[k+1]) and the face
    across it, computed once per mesh with the very operations they used per call (so bitwise the same values,
    without that work for every candidate face and every cap): the edge's in-plane side (F, 3, 3), the cross
    product of the edge and the face normal, divided by its norm (`cap_side`, as `_is_cap` uses it) or by at
    least 1e-300 (`side`, `_border`'s); whether the edge is convex and sharp (F, 3); each face's plane (F, 4)."""

    def __init__(self, V: np.ndarray, F: np.ndarray, normals: np.ndarray, neighbours: np.ndarray, cos_sharp: float):
        a, b = V[F], V[F[:, [1, 2, 0]]]
        nf = normals[:, None].repeat(3, axis=1)
        Fg = F[neighbours]
        c = (V[Fg[..., 0]] + V[Fg[..., 1]] + V[Fg[..., 2]]) / 3.0  # centroid of the face across each edge
        self.convex = np.einsum("mki,mki->mk", c - a, nf) < 0  # (F, 3), before the cap's own faces are excluded
        self.sharp = np.einsum("mki,mki->mk", nf, normals[neighbours]) < cos_sharp
        cross = _cross(b - a, nf)
        norm = np.linalg.norm(cross, axis=2, keepdims=True)
        self.cap_side = cross / norm
        self.side = cross / np.maximum(norm, 1e-300)
        self.plane = np.column_stack([normals, -np.einsum("ki,ki->k", normals, V[F[:, 0]])])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross of (..., 3) arrays by its own formula (bitwise equal results), without its per-call overhead,
    which dominated the many small cross products of growing caps."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def face_neighbours(faces: np.ndarray, source: str = "mesh") -> np.ndarray:
    """(F, 3) int64: the face across edge (f[i], f[i+1]) of every face of a closed 2-manifold mesh."""
    _, edge_of_corner, counts = unique_edges(faces)
    if not np.all(counts == 2):
        raise MeshError("not a closed 2-manifold surface (an edge has other than two faces)", source)
    flat = edge_of_corner.ravel()
    order = np.argsort(flat, kind="stable")
    other = np.empty_like(order)
    other[order[0::2]], other[order[1::2]] = order[1::2], order[0::2]
    return (other // 3).reshape(-1, 3)


def slab_parts(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    slab_mm: float = 3.0,
    min_slab_mm: float = 0.3,
    cap_tol_mm: float = 0.05,
    cone_deg: float = 25.0,
    inset_mm: float = 0.3,
    sharp_deg: float = 30.0,
    source: str = "piece",
) -> tuple[np.ndarray, ...]:
    """Convex decomposition of a closed mesh into thin slabs that lie under its surface.

    A convex mesh is returned as its hull. Otherwise faces are grown (largest first, breadth first)
    into convex caps: patches whose normals stay within `cone_deg` of the seed's, with no vertex above
    any face plane or outside any boundary edge by more than `cap_tol_mm`, and whose depth stays
    under a third of the material under them. Each cap becomes the hull of its vertices and of
    their copies pushed inward along the cap normal by t, a third of the material thickness clipped
    to [`min_slab_mm`, `slab_mm`], and towards the cap centre by up to t. The slabs' outer sides are
    the surface itself, so nothing protrudes into a cavity, except that along sharp convex edges
    (normals more than `sharp_deg` apart, e.g. where a cut meets a wall) each cap is pulled in by
    `inset_mm`; the inner side is clipped by the planes of the faces across the cap's convex border,
    so a slab never leaves the material through a neighbouring face at an acute edge. With the
    tapered sides, this keeps the caps of two pieces that meet along a cut from
    touching in coplanar faces and edges, to which Bullet gives arbitrary normals (which lock or push
    pieces) and many contact points (which cost time); smooth borders stay seamless, so nothing
    catches when it slides across them. The interior deeper than the slabs is hollow, which resting
    contacts never reach.

    Parameters
    ----------
    vertices : (V, 3) float64, millimetres
    faces : (F, 3) int64, closed, 2-manifold, oriented outward

    Returns
    -------
    parts : tuple of (P_i, 3) float64 point sets, each to be used as its convex hull
    """
    V = np.asarray(vertices, np.float64)
    F = np.asarray(faces, np.int64)
    key = mesh_digest(V, F, "slab", slab_mm, min_slab_mm, cap_tol_mm, cone_deg, inset_mm, sharp_deg)
    if key not in _SLAB_CACHE:
        if len(_SLAB_CACHE) >= _CACHE_SIZE:
            del _SLAB_CACHE[next(iter(_SLAB_CACHE))]
        parts = _slabs(V, F, slab_mm, min_slab_mm, cap_tol_mm, cone_deg, inset_mm, sharp_deg, source)
        for p in parts:
            p.flags.writeable = False
        _SLAB_CACHE[key] = parts
    return _SLAB_CACHE[key]


def _slabs(V, F, slab_mm, min_slab_mm, cap_tol_mm, cone_deg, inset_mm, sharp_deg, source):
    if is_convex(V, F, cap_tol_mm):
        return (V[np.unique(F)],)
    neighbours = face_neighbours(F, source)
    normals = face_normals(V, F)
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    thick = inward_thickness(V, F)
    if not np.all(np.isfinite(thick)):
        raise MeshError("an inward ray leaves the mesh: it is open or oriented inward", source)
    cos_cone = np.cos(np.radians(cone_deg))
    cos_sharp = np.cos(np.radians(sharp_deg))
    edges = _Edges(V, F, normals, neighbours, cos_sharp)
    cluster = np.full(len(F), -1, np.int64)
    parts = []
    for seed in np.lexsort((np.arange(len(F)), -area)):
        if cluster[seed] >= 0:
            continue
        members, mask, tried = [seed], np.zeros(len(F), bool), {int(seed)}
        mask[seed] = True
        queue = deque(int(g) for g in neighbours[seed])
        while queue:
            g = queue.popleft()
            if g in tried or cluster[g] >= 0:
                continue
            tried.add(g)
            if normals[g] @ normals[seed] < cos_cone:
                continue
            mask[g] = True
            trial = np.asarray(members + [g])
            P = V[np.unique(F[trial])]
            h = P @ normals[seed]
            depth_ok = h.max() - h.min() <= thick[trial].min() / 3.0
            if depth_ok and _is_cap(V, F, normals, trial, neighbours, mask, cap_tol_mm, P, edges):
                members.append(g)
                queue.extend(int(h) for h in neighbours[g])
            else:
                mask[g] = False
        cluster[members] = len(parts)
        idx = np.asarray(members)
        n = (area[idx, None] * normals[idx]).sum(axis=0)
        n /= np.linalg.norm(n)
        t = float(np.clip(thick[idx].min() / 3.0, min_slab_mm, slab_mm))
        used = np.unique(F[idx])
        P = V[used]
        towards = P.mean(axis=0) - P
        towards -= np.outer(towards @ n, n)
        reach = np.linalg.norm(towards, axis=1, keepdims=True)
        unit = np.divide(towards, reach, out=np.zeros_like(towards), where=reach > 0)
        pull, planes = _border(F, neighbours, idx, mask, used, edges)
        outer = P + pull * np.minimum(inset_mm, 0.25 * reach)
        inner = _clip_below(P - t * n + unit * np.minimum(t, 0.5 * reach), planes)
        parts.append(np.concatenate([outer, inner]))
    return tuple(parts)


def _border(F, neighbours, idx, mask, used, edges: _Edges):
    """Where a cap (faces `idx`, `mask` True on them) meets the rest of its surface.

    Returns
    -------
    pull : (U, 3) unit directions that pull the cap's vertices on sharp convex border edges into
        the cap (smooth and concave borders stay put, so the surface stays seamless where
        something may slide across it)
    planes : (K, 4) planes (n, d) with n . x + d = 0 of the faces across the convex border edges;
        the material near the cap lies on their negative side
    """
    Fi, g = F[idx], neighbours[idx]  # (m, 3): corners, and the face across edge (f[k], f[k+1])
    convex = ~mask[g] & edges.convex[idx]
    sharp = convex & edges.sharp[idx]
    pull = np.zeros((len(used), 3))
    if sharp.any():  # only the sharp edges' sides are needed, summed per vertex in the order of the full pass
        for k in range(3):
            rows = sharp[:, k]
            if not rows.any():
                continue
            side = edges.side[idx[rows], k]
            np.add.at(pull, np.searchsorted(used, Fi[rows, k]), -side)
            np.add.at(pull, np.searchsorted(used, Fi[rows, (k + 1) % 3]), -side)
        norm = np.linalg.norm(pull, axis=1, keepdims=True)
        pull = np.divide(pull, norm, out=np.zeros_like(pull), where=norm > 1e-12)
    return pull, edges.plane[np.unique(g[convex])]


def _clip_below(points: np.ndarray, planes: np.ndarray, passes: int = 3) -> np.ndarray:
    """Move points onto the negative side of every plane (n . x + d <= 0) by repeated projection.

    A pass that leaves every bit of the points as it was ends the projection: each later pass would repeat it
    on the same points (most caps need no clipping: the first pass is then the only one)."""
    q = points.copy()
    for _ in range(passes):
        before = q.tobytes()
        for n, d in zip(planes[:, :3], planes[:, 3], strict=True):
            excess = np.maximum(q @ n + d, 0.0)
            q -= excess[:, None] * n
        if q.tobytes() == before:
            break
    return q


def vhacd_parts(
    vertices: np.ndarray, faces: np.ndarray, *, resolution: int = 50_000, source: str = "piece"
) -> tuple[np.ndarray, ...]:
    """Convex decomposition by pybullet's V-HACD, run in a temporary directory, cached by mesh content.

    Parameters
    ----------
    vertices : (V, 3) float64, millimetres
    faces : (F, 3) int64

    Returns
    -------
    parts : tuple of (P_i, 3) float64 point sets in millimetres
    """
    key = mesh_digest(vertices, faces, resolution)
    if key in _VHACD_CACHE:
        return _VHACD_CACHE[key]
    V = np.asarray(vertices, np.float64)
    F = np.asarray(faces, np.int64)
    lo, size = V.min(axis=0), float(np.ptp(V, axis=0).max())
    with tempfile.TemporaryDirectory(prefix="nestcraft-vhacd-") as tmp:
        src, out = Path(tmp) / "in.obj", Path(tmp) / "out.obj"
        unit = (V - lo) / size  # V-HACD works on a voxel grid; its thresholds assume unit-sized input
        src.write_text(
            "".join(f"v {x:.12g} {y:.12g} {z:.12g}\n" for x, y, z in unit)
            + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F)
        )
        with quiet_stdout():
            import pybullet

            pybullet.vhacd(str(src), str(out), str(Path(tmp) / "log.txt"), resolution=resolution)
        if not out.exists():
            raise MeshError("V-HACD wrote no decomposition", source)
        parts = tuple(p * size + lo for p in read_obj_parts(out) if len(p) >= 4)
    if not parts:
        raise MeshError("V-HACD returned no convex hull", source)
    for p in parts:
        p.flags.writeable = False
    if len(_VHACD_CACHE) >= _CACHE_SIZE:
        del _VHACD_CACHE[next(iter(_VHACD_CACHE))]
    _VHACD_CACHE[key] = parts
    return parts
