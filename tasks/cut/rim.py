"""Data shared by the section and its repair: limits, a small mutable rim mesh, and the reference surface.

`RimMesh` is the surface being repaired (on-plane flag per vertex, adjacency rebuilt on demand: meshes
here have a few hundred faces); `Reference` answers the questions each repair step asks: how far is this
from the uncut surface, where is the uncut section, and do these faces keep clear of the keep-out meshes.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from nestcraft.geometry.distance import closest_on_triangles
from nestcraft.geometry.measure import cross
from nestcraft.tasks.nesting.proximity import PointMeshQuery, close_face_pairs, triangle_pair_distance
from nestcraft.tasks.papermesh.quality import EditableMesh

SHIFTS = (1.0, 2.0, 4.0, 8.0)  # outward offsets (in keep-out distances) tried so chords do not cut inward
HUG_SHARE = 0.5  # where the uncut surface is closer to a keep-out face than the keep-out distance (a cavity
# grown around a sharp corner of a coarse child, a child touching its parent), repaired faces keep this share of
# that distance from it instead
FLOOR_MEMO = 256  # keep-out floors (`keep_out_floors`) kept per process, by a digest of their surfaces
_FLOORS: dict[str, np.ndarray] = {}


@dataclass(frozen=True)
class Limits:
    """What the repair must reach and may do (model units)."""

    min_angle_deg: float
    min_edge: float
    fidelity: float  # largest allowed distance between the repaired and the uncut surface
    keep_out: tuple[tuple[np.ndarray, np.ndarray, float], ...] = ()  # (V, F, distance) to stay away from
    mm_per_unit: float = 1.0  # for messages only


class RimMesh(EditableMesh):
    """The quality step's editable mesh plus an on-plane flag per vertex (adjacency rebuilt on demand)."""

    def __init__(self, V, F, on_plane, normal, offset):
        super().__init__(V, F)
        self.plane = [bool(x) for x in on_plane]
        self.n, self.c = normal, offset

    def snapshot(self):
        return list(self.V), list(self.F), list(self.alive), list(self.plane)

    def restore(self, s):
        self.V, self.F, self.alive, self.plane = (list(x) for x in s)

    def side(self, v: int) -> int:
        return 0 if self.plane[v] else (1 if self.V[v] @ self.n > self.c else -1)

    def face_side(self, i: int) -> int:
        """+1/-1 for a face on one side, 0 for a face in the plane, 2 for a face across it."""
        s = {self.side(v) for v in self.F[i]} - {0}
        return 2 if len(s) == 2 else (s.pop() if s else 0)

    def tri(self, i: int) -> np.ndarray:
        return np.array([self.V[x] for x in self.F[i]])


def unit_normal(p: np.ndarray) -> np.ndarray:
    """Unit normal of one (3, 3) triangle (zero if degenerate); plain arithmetic, as np.cross is slow on (3,)."""
    (ax, ay, az), (bx, by, bz) = (p[1] - p[0]).tolist(), (p[2] - p[0]).tolist()
    n = np.array([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx])
    norm = float(np.sqrt(n @ n))
    return n / norm if norm > 0 else n


def min_angle(tris: np.ndarray) -> float:
    """Smallest interior angle (radians) of (T, 3, 3) triangles, 0 for a zero-length edge; the arithmetic of
    `geometry.measure.triangle_angles`, without its gather and NaN pass (this runs for every repair candidate)."""
    tri = np.asarray(tris, np.float64)
    a = tri[:, [1, 2, 0]] - tri
    b = tri[:, [2, 0, 1]] - tri
    with np.errstate(invalid="ignore"):
        ang = np.arctan2(np.linalg.norm(cross(a, b), axis=2), np.einsum("fij,fij->fi", a, b))
    if ((np.linalg.norm(a, axis=2) == 0) | (np.linalg.norm(b, axis=2) == 0)).any():
        return 0.0
    smallest = float(ang.min())
    return 0.0 if smallest != smallest else smallest  # NaN (from NaN input) counts as 0, as in triangle_angles


def min_edge(tris: np.ndarray) -> float:
    return float(np.linalg.norm(tris[:, [1, 2, 0]] - tris, axis=2).min())


def face_min_angles(tris: np.ndarray) -> np.ndarray:
    """(T,) float64: `min_angle` of each of (T, 3, 3) triangles on its own, in one batch (the same values:
    tests/test_repair_batched.py)."""
    tri = np.asarray(tris, np.float64)
    a = tri[:, [1, 2, 0]] - tri
    b = tri[:, [2, 0, 1]] - tri
    with np.errstate(invalid="ignore"):
        ang = np.arctan2(np.linalg.norm(cross(a, b), axis=2), np.einsum("fij,fij->fi", a, b)).min(axis=1)
    zero = ((np.linalg.norm(a, axis=2) == 0) | (np.linalg.norm(b, axis=2) == 0)).any(axis=1)
    return np.where(zero | np.isnan(ang), 0.0, ang)


def face_min_edges(tris: np.ndarray) -> np.ndarray:
    """(T,) float64: `min_edge` of each of (T, 3, 3) triangles on its own."""
    return np.linalg.norm(tris[:, [1, 2, 0]] - tris, axis=2).min(axis=1)


class Reference:
    """Distances to the uncut surface, to its section polyline and to keep-out meshes."""

    def __init__(self, V0, F0, normal, offset, limits: Limits):
        self.V0, self.F0, self.limits = np.asarray(V0, float), np.asarray(F0, np.int64), limits
        self.n, self.c = np.asarray(normal, float), float(offset)
        self._spheres = []  # bounding spheres (centres, radii) of the keep-out faces
        self._floors = []  # per keep-out face, the distance repaired faces keep from it (`keep_out_floors`)
        for V, G, dist in limits.keep_out:
            t = V[G]
            fc = t.mean(axis=1)
            self._spheres.append((fc, np.linalg.norm(t - fc[:, None], axis=2).max(axis=1)))
            self._floors.append(keep_out_floors(self.V0, self.F0, V, G, dist))
        # the same per face of all keep-out meshes together, for `clear`: (K, 3, 3) corners, centres, radii,
        # keep-out distance and floor
        k = [(V[G], fc, fr, np.full(len(G), float(dist)), floor) for (V, G, dist), (fc, fr), floor
             in zip(limits.keep_out, self._spheres, self._floors, strict=True)]
        self._keep_out = [np.concatenate(x) for x in zip(*k, strict=True)] if k else None
        self.segments = section_segments(V0, F0, normal, offset)
        self._closest = PointMeshQuery(self.V0, self.F0)  # the uncut surface, queried for every candidate
        self._memo: dict[tuple, object] = {}  # error and on_surface by their arguments' bytes: the repair asks
        # again about the same faces (a bad face retried each round, the second pass's first candidates)

    def error(self, tris: np.ndarray, anchors: np.ndarray) -> float:
        """Two-sided local error: the faces' corners, edge midpoints and centroids to the uncut surface,
        and the anchors (uncut surface points) to the faces."""
        tris, anchors = np.asarray(tris, np.float64), np.asarray(anchors, np.float64)
        key = ("error", tris.shape, tris.tobytes(), anchors.shape, anchors.tobytes())
        if key in self._memo:
            return self._memo[key]
        out = float(self._closest(face_samples(tris))[0].max())
        for p in anchors:
            P = np.repeat(p[None], len(tris), axis=0)
            q = closest_on_triangles(P, tris[:, 0], tris[:, 1], tris[:, 2])
            out = max(out, float(np.linalg.norm(P - q, axis=1).min()))
        self._memo[key] = out
        return out

    @property
    def shifts(self) -> tuple[float, ...]:
        """Outward offsets tried for moved vertices when keep-out meshes lie inside the surface."""
        k = max((dist for _, _, dist in self.limits.keep_out), default=0.0)
        return tuple(k * s for s in SHIFTS) if k > 0 else ()

    def clear(self, tris: np.ndarray) -> bool:
        """The faces keep their distance to every keep-out mesh (exact triangle-pair distances to the mesh
        faces that can come that close)."""
        if self._keep_out is None:
            return True
        kt, fc, fr, dist, floor = self._keep_out
        centre = tris.reshape(-1, 3).mean(axis=0)
        radius = float(np.linalg.norm(tris.reshape(-1, 3) - centre, axis=1).max())
        near = np.flatnonzero(np.linalg.norm(fc - centre, axis=1) <= radius + fr + dist)
        if len(near) == 0:
            return True
        tc = tris.mean(axis=1)
        tr = np.linalg.norm(tris - tc[:, None], axis=2).max(axis=1)
        a = np.repeat(np.arange(len(tris)), len(near))
        b = np.tile(near, len(tris))
        close = np.linalg.norm(tc[a] - fc[b], axis=1) - tr[a] - fr[b] < dist[b]  # the others are clear
        if not close.any():
            return True
        a, b = a[close], b[close]
        return not (triangle_pair_distance(tris[a], kt[b]) < floor[b]).any()

    def on_surface(self, p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, np.float64)
        key = ("on_surface", p.tobytes())
        if key not in self._memo:
            self._memo[key] = self._closest(p[None])[1][0]
        return self._memo[key].copy()

    def on_section(self, p: np.ndarray) -> np.ndarray:
        a, b = self.segments[:, 0], self.segments[:, 1]
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0, 1)
        q = a + t[:, None] * ab
        return q[np.argmin(np.linalg.norm(q - p, axis=1))]


def keep_out_floors(V0: np.ndarray, F0: np.ndarray, V: np.ndarray, G: np.ndarray, dist: float) -> np.ndarray:
    """(K,) float64: how close repaired faces may come to each face of a keep-out mesh (V, G): `dist`, or
    HUG_SHARE of the uncut surface's (V0, F0) own distance to that face where it is closer than `dist`.

    A fixed distance would freeze the repair wherever the uncut surface already breaks it: the cavity of a
    coarse child that touches its parent is grown by a halved gap and hugs the child's sharp corners closer
    than the keep-out, so every move of a nearby rim vertex (whose faces span that corner) was refused, and the
    plane's slivers stayed. Elsewhere the keep-out is unchanged; a floor is zero only where the uncut surface
    already touches the keep-out (the cut refuses such cavities before)."""
    h = hashlib.sha256(repr(float(dist)).encode())
    for a in (V0, F0, V, G):
        a = np.asarray(a)
        h.update(repr((a.dtype, a.shape)).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    key = h.hexdigest()
    if key not in _FLOORS:  # the same surfaces come back for every plane a level tries
        floor = np.full(len(G), float(dist))
        if dist > 0 and len(G):
            _, face, d, _, _ = close_face_pairs(V0, F0, V, G, dist)
            np.minimum.at(floor, face, np.minimum(dist, HUG_SHARE * d))
        if len(_FLOORS) >= FLOOR_MEMO:
            _FLOORS.pop(next(iter(_FLOORS)))
        _FLOORS[key] = floor
    return _FLOORS[key].copy()


def face_samples(tris: np.ndarray) -> np.ndarray:
    """(7T, 3) corners, edge midpoints and centroids of (T, 3, 3) triangles."""
    return np.concatenate([tris.reshape(-1, 3), (tris + tris[:, [1, 2, 0]]).reshape(-1, 3) / 2, tris.mean(axis=1)])


def section_segments(V, F, n, c) -> np.ndarray:
    """(S, 2, 3) float64: the plane section of every face the plane crosses."""
    d = V @ n - c
    out = []
    for f in F:
        pts = []
        for k in range(3):
            u, v = f[k], f[(k + 1) % 3]
            if d[u] == 0:
                pts.append(V[u])
            if d[u] * d[v] < 0:
                pts.append(V[u] + d[u] / (d[u] - d[v]) * (V[v] - V[u]))
        if len(pts) >= 2:
            out.append(pts[:2])
    return np.array(out, float).reshape(-1, 2, 3)
