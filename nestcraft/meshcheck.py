"""Mesh checks: the input report of every loaded mesh and the acceptance test of papermeshes.

A papermesh must be closed, 2-manifold, genus 0, consistently oriented outward, free of
self-intersections, and have no sliver angle or short edge at print scale (see `papermesh_problems`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

# `x as x` names are re-exported for callers not yet switched to nestcraft.geometry
# (tasks/papermesh/approximate.py, the cli's `check`, tests)
from nestcraft.geometry.measure import cross, edge_lengths, face_cross, signed_volume, triangle_angles
from nestcraft.geometry.measure import face_normals as face_normals
from nestcraft.geometry.topology import face_components, unique_edges
from nestcraft.geometry.topology import join_meshes as join_meshes
from nestcraft.geometry.topology import weld as weld
from nestcraft.tolerances import TOL

EXACT_SELF_INTERSECTION_MAX_FACES = 5000  # above this, pymeshlab's grid-accelerated test is used


@dataclass(frozen=True)
class MeshReport:
    """Topology and quality figures of a triangle mesh (lengths in model units)."""

    n_vertices: int  # vertices referenced by faces
    n_faces: int
    components: int  # vertex-connected face groups
    boundary_edges: int  # edges with one face
    holes: int  # boundary loops
    non_manifold_edges: int  # edges with three or more faces
    non_manifold_vertices: int  # vertices whose faces form more than one fan
    genus: int | None  # total genus; None unless closed and 2-manifold
    volume: float  # signed: positive when oriented outward
    area: float
    consistently_oriented: bool  # no directed edge is used twice
    self_intersections: int  # faces that intersect a non-adjacent face (or fold onto a neighbour)
    degenerate_faces: int  # repeated corners or (near) zero area
    min_angle_deg: float
    min_edge: float

    @property
    def closed_manifold(self) -> bool:
        return self.boundary_edges == 0 and self.non_manifold_edges == 0 and self.non_manifold_vertices == 0


def is_closed_genus0(report: MeshReport) -> bool:
    """One closed, 2-manifold, consistently oriented sphere-like surface."""
    return report.closed_manifold and report.components == 1 and report.genus == 0 and report.consistently_oriented


def papermesh_problems(report: MeshReport, mm_per_unit: float, tol=TOL) -> tuple[str, ...]:
    """What keeps a mesh from being a valid papermesh at print scale (empty when it is one)."""
    problems = []
    if not is_closed_genus0(report):
        problems.append(
            f"not a closed genus-0 surface (components={report.components}, boundary_edges="
            f"{report.boundary_edges}, non_manifold_edges={report.non_manifold_edges}, genus={report.genus}, "
            f"consistently_oriented={report.consistently_oriented})"
        )
    if report.volume <= 0:
        problems.append(f"not oriented outward (volume {report.volume:.6g})")
    if report.self_intersections:
        problems.append(f"{report.self_intersections} self-intersecting faces")
    if report.degenerate_faces:
        problems.append(f"{report.degenerate_faces} degenerate faces")
    if report.min_angle_deg < tol.min_angle_deg:
        problems.append(f"min angle {report.min_angle_deg:.2f} deg < {tol.min_angle_deg} deg")
    if report.min_edge * mm_per_unit < tol.min_edge_mm:
        problems.append(f"min edge {report.min_edge * mm_per_unit:.2f} mm < {tol.min_edge_mm} mm")
    return tuple(problems)


def mesh_report(vertices: np.ndarray, faces: np.ndarray) -> MeshReport:
    """Check a triangle mesh.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64

    Returns
    -------
    MeshReport
    """
    V = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(F) == 0:
        return MeshReport(0, 0, 0, 0, 0, 0, 0, None, 0.0, 0.0, True, 0, 0, float("nan"), float("nan"))
    used = np.zeros(len(V), bool)
    used[F.ravel()] = True
    used = np.flatnonzero(used)
    edges, edge_of_corner, counts = unique_edges(F)
    pairs = _slot_pairs(edge_of_corner)
    boundary = counts == 1
    n_nm_edges = int((counts > 2).sum())
    n_nm_vertices = int(non_manifold_vertices(F, edge_of_corner, counts, len(V), pairs).sum())
    # consistent: every edge is used at most once in each direction (a face-edge runs "forward" when its
    # first vertex is the smaller one); with three or more faces on an edge a direction repeats
    forward = F < F[:, [1, 2, 0]]
    sign = np.bincount(edge_of_corner.ravel(), weights=np.where(forward, 1.0, -1.0).ravel(), minlength=len(edges))
    consistent = n_nm_edges == 0 and bool(np.all(np.abs(sign) <= 1))
    n_comp = face_components(F, len(V))[0]
    genus = None
    if not boundary.any() and n_nm_edges == 0 and n_nm_vertices == 0:
        chi = len(used) - len(edges) + len(F)
        genus = int(n_comp - chi // 2)
    dbl_area = np.linalg.norm(face_cross(V, F), axis=1)
    lengths = edge_lengths(V, F)
    repeated = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])
    flat = dbl_area <= TOL.geometric_eps * np.maximum(lengths.max(axis=1), np.finfo(float).tiny) ** 2
    angles = np.degrees(triangle_angles(V, F))
    return MeshReport(
        n_vertices=len(used),
        n_faces=len(F),
        components=n_comp,
        boundary_edges=int(boundary.sum()),
        holes=_boundary_loops(edges[boundary], len(V)),
        non_manifold_edges=n_nm_edges,
        non_manifold_vertices=n_nm_vertices,
        genus=genus,
        volume=signed_volume(V, F),
        area=float(dbl_area.sum() / 2.0),
        consistently_oriented=bool(consistent),
        self_intersections=int(self_intersecting_faces(V, F, _pairs=pairs).sum()),
        degenerate_faces=int((repeated | flat).sum()),
        min_angle_deg=float(np.nanmin(angles)) if np.isfinite(angles).any() else 0.0,
        min_edge=float(lengths.min()),
    )


def non_manifold_vertices(
    faces: np.ndarray, edge_of_corner: np.ndarray, counts: np.ndarray, n_vertices: int, _pairs=None
) -> np.ndarray:
    """(V,) bool: vertices whose incident faces split into more than one edge-connected fan."""
    F = np.asarray(faces, dtype=np.int64)
    nF = len(F)
    corner_id = np.arange(3 * nF).reshape(nF, 3)
    c0 = corner_id.ravel()  # corner at the first vertex of face-edge slot (f, i)
    c1 = corner_id[:, [1, 2, 0]].ravel()  # corner at its second vertex
    a, b = _slot_pairs(edge_of_corner) if _pairs is None else _pairs
    # match endpoints: the corners of slots a and b that sit at the same vertex
    same_dir = F.ravel()[c0[a]] == F.ravel()[c0[b]]
    rows = np.concatenate([c0[a], c1[a]])
    cols = np.concatenate([np.where(same_dir, c0[b], c1[b]), np.where(same_dir, c1[b], c0[b])])
    graph = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * nF, 3 * nF))
    _, label = connected_components(graph, directed=False)
    vert = F.ravel()
    some = np.zeros(n_vertices, label.dtype)
    some[vert] = label  # one corner's fan label per vertex (which one does not matter)
    out = np.zeros(n_vertices, bool)
    out[vert[label != some[vert]]] = True  # a corner in another fan: more than one fan at that vertex
    return out


def _slot_pairs(edge_of_corner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of face-edge slots (flat index 3 f + i) that lie on the same mesh edge (consecutive ones)."""
    e = edge_of_corner.ravel()
    order = np.argsort(e, kind="stable")
    same = e[order][1:] == e[order][:-1]
    return order[:-1][same], order[1:][same]


def _boundary_loops(boundary_edges: np.ndarray, n_vertices: int) -> int:
    if len(boundary_edges) == 0:
        return 0
    graph = sp.coo_matrix(
        (np.ones(len(boundary_edges)), (boundary_edges[:, 0], boundary_edges[:, 1])), shape=(n_vertices,) * 2
    )
    _, label = connected_components(graph, directed=False)
    return len(np.unique(label[boundary_edges[:, 0]]))


# --------------------------------------------------------------------------- self-intersections


def self_intersecting_faces(vertices: np.ndarray, faces: np.ndarray, _pairs=None) -> np.ndarray:
    """(F,) bool: faces that intersect another face beyond their shared vertices/edge.

    Small meshes (papermeshes) get an exhaustive floating-point predicate test of all nearby
    face pairs, including neighbours that share a vertex, and edge neighbours folded flat onto
    each other. Large meshes use pymeshlab's grid-accelerated test plus the folded-neighbour test.
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    hit = folded_edge_faces(V, F, _pairs)
    if len(F) <= EXACT_SELF_INTERSECTION_MAX_FACES:
        return hit | _exact_self_intersections(V, F)
    import pymeshlab  # large meshes only: 0.2-0.5 s of import a small unfold never uses

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=V, face_matrix=F.astype(np.int32)))
    ms.compute_selection_by_self_intersections_per_face()
    return hit | ms.current_mesh().face_selection_array().astype(bool)


def folded_edge_faces(vertices: np.ndarray, faces: np.ndarray, _pairs=None) -> np.ndarray:
    """(F,) bool: faces folded flat onto an edge neighbour (zero opening angle: they overlap)."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    out = np.zeros(len(F), bool)
    if len(F) < 2:
        return out
    a, b = _slot_pairs(unique_edges(F)[1]) if _pairs is None else _pairs
    fa, ia, fb, ib = a // 3, a % 3, b // 3, b % 3
    p = V[F[fa, ia]]
    q = V[F[fa, (ia + 1) % 3]]
    ra = V[F[fa, (ia + 2) % 3]]
    rb = V[F[fb, (ib + 2) % 3]]
    axis = q - p
    axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), np.finfo(float).tiny)

    def perp(x):
        d = x - p
        d = d - np.einsum("ij,ij->i", d, axis)[:, None] * axis
        return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), np.finfo(float).tiny)

    cos_open = np.einsum("ij,ij->i", perp(ra), perp(rb))
    folded = cos_open > 1.0 - TOL.geometric_eps * 1e3  # opening angle below ~0.003 deg
    out[fa[folded]] = True
    out[fb[folded]] = True
    return out


def _exact_self_intersections(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    out = np.zeros(len(F), bool)
    if len(F) < 2:
        return out
    tri = V[F]
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    center = (lo + hi) / 2
    radius = np.linalg.norm(hi - lo, axis=1) / 2
    pairs = cKDTree(center).query_pairs(2 * radius.max() * (1 + 1e-9), output_type="ndarray")
    if len(pairs) == 0:
        return out
    i, j = pairs[:, 0], pairs[:, 1]
    overlap = np.all((lo[i] <= hi[j]) & (lo[j] <= hi[i]), axis=1)
    i, j = i[overlap], j[overlap]
    shared = (F[i][:, :, None] == F[j][:, None, :])
    n_shared = shared.any(axis=2).sum(axis=1)
    hit = np.zeros(len(i), bool)
    # no shared vertex: any edge of one through the other
    m = n_shared == 0
    if m.any():
        hit[m] = triangles_intersect(tri[i[m]], tri[j[m]])
    # one shared vertex: the edge opposite the shared corner, against the other triangle
    m = n_shared == 1
    if m.any():
        ka = shared[m].any(axis=2).argmax(axis=1)
        kb = shared[m].any(axis=1).argmax(axis=1)
        ta, tb = tri[i[m]], tri[j[m]]
        rows = np.arange(len(ta))
        oa0, oa1 = ta[rows, (ka + 1) % 3], ta[rows, (ka + 2) % 3]
        ob0, ob1 = tb[rows, (kb + 1) % 3], tb[rows, (kb + 2) % 3]
        hit[m] = _seg_tri(oa0, oa1, tb) | _seg_tri(ob0, ob1, ta)
    out[i[hit]] = True
    out[j[hit]] = True
    return out


def _orient(a, b, c, d):
    """(N,) ((b - a) x (c - a)) . (d - a): `cross` written into one array (no stacking), then the same einsum
    (whose summation order depends on the memory layout, so the layout is kept)."""
    u, v = b - a, c - a
    n = np.empty(u.shape)
    n[:, 0] = u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1]
    n[:, 1] = u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2]
    n[:, 2] = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    return np.einsum("ij,ij->i", n, d - a)


def triangles_intersect(ta: np.ndarray, tb: np.ndarray) -> np.ndarray:
    """(N,) bool: triangles ta[i] and tb[i], each (N, 3, 3), meet (touching counts).

    The six edge-triangle tests (each edge of one against the other) run as one batch of 6N rows."""
    ta, tb = np.asarray(ta, np.float64), np.asarray(tb, np.float64)
    n = len(ta)
    if n == 0:
        return np.zeros(0, bool)
    nxt = [1, 2, 0]
    p = np.concatenate([ta.transpose(1, 0, 2), tb.transpose(1, 0, 2)]).reshape(6 * n, 3)
    q = np.concatenate([ta[:, nxt].transpose(1, 0, 2), tb[:, nxt].transpose(1, 0, 2)]).reshape(6 * n, 3)
    t = np.concatenate([np.broadcast_to(tb, (3, n, 3, 3)), np.broadcast_to(ta, (3, n, 3, 3))]).reshape(6 * n, 3, 3)
    return _seg_tri(p, q, t).reshape(6, n).any(axis=0)


def _seg_tri(p: np.ndarray, q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Segment pq meets closed triangle t (touching counts), coplanar case in 2D."""
    a, b, c = t[:, 0], t[:, 1], t[:, 2]
    scale = np.maximum(np.abs(t).max(axis=(1, 2)), np.maximum(np.abs(p).max(axis=1), np.abs(q).max(axis=1)))
    eps = TOL.geometric_eps * np.maximum(scale, 1e-300) ** 3
    sp_, sq = _orient(a, b, c, p), _orient(a, b, c, q)
    coplanar = (np.abs(sp_) <= eps) & (np.abs(sq) <= eps)
    straddle = ~((sp_ > eps) & (sq > eps)) & ~((sp_ < -eps) & (sq < -eps))
    s1, s2, s3 = _orient(p, q, a, b), _orient(p, q, b, c), _orient(p, q, c, a)
    inside = ((s1 >= -eps) & (s2 >= -eps) & (s3 >= -eps)) | ((s1 <= eps) & (s2 <= eps) & (s3 <= eps))
    hit = straddle & inside & ~coplanar
    if coplanar.any():
        hit[coplanar] = _seg_tri_2d(p[coplanar], q[coplanar], t[coplanar])
    return hit


def _seg_tri_2d(p, q, t):
    n = cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    drop = np.abs(n).argmax(axis=1)
    keep = np.array([[1, 2], [0, 2], [0, 1]])[drop]
    rows = np.arange(len(p))[:, None]
    p2, q2 = p[rows, keep], q[rows, keep]
    t2 = np.stack([t[:, k][rows, keep] for k in range(3)], axis=1)

    def cross2(o, a, b):
        return (a[:, 0] - o[:, 0]) * (b[:, 1] - o[:, 1]) - (a[:, 1] - o[:, 1]) * (b[:, 0] - o[:, 0])

    def in_tri(x):
        d = [cross2(t2[:, k], t2[:, (k + 1) % 3], x) for k in range(3)]
        return ((d[0] >= 0) & (d[1] >= 0) & (d[2] >= 0)) | ((d[0] <= 0) & (d[1] <= 0) & (d[2] <= 0))

    hit = in_tri(p2) | in_tri(q2)
    for k in range(3):
        a, b = t2[:, k], t2[:, (k + 1) % 3]
        d1, d2 = cross2(p2, q2, a), cross2(p2, q2, b)
        d3, d4 = cross2(a, b, p2), cross2(a, b, q2)
        hit |= (d1 * d2 <= 0) & (d3 * d4 <= 0) & ~((d1 == 0) & (d2 == 0) & (d3 == 0) & (d4 == 0))
    return hit
