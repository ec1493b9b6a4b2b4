"""Ray directions per projection mode, and casting them at a structure's surface with Embree.

Every printed point p of a piece gets a ray p + t d; its *depth* is t in mm (t = 0 on the papermesh, or on
the bounding-box side in cube mode). Modes:

- **inflation**: d is minus the normalised, barycentrically interpolated, area-weighted vertex normal of the
  piece, as if the papermesh were inflated onto the structure. The field is continuous over the piece
  (across folds and, since both sides of a cut edge share its vertices, across cuts), so the texture is
  seamless. Rays start `back_mm(size)` behind the paper (3 mm on an 85 mm model, in proportion to the
  model's print size, so the same structures show at any size), so a structure poking out of the papermesh
  still shows.
- **clipping**: the inflation rays, but only the part of the structure between `near_mm` and `far_mm` deep:
  rays start at `near_mm`, where a ray starts inside the structure it shows the cut face (depth `near_mm`);
  hits deeper than `far_mm` are misses.
- **cube**: each face takes the parallel projection of the side of the piece's bounding box whose outward
  normal best matches the face normal: d = minus that side's normal, depth from that side. Seamless within a
  side; where neighbouring faces pick different sides the texture jumps.

A ray that starts inside the structure (its first hit leaves the solid) reports its start depth: the
structure is cut open there, its section shown at full ink.
"""

from __future__ import annotations

import threading

import numpy as np

MODES = ("inflation", "clipping", "cube")
BACK_MM = 3.0  # inflation and cube rays start at least this far outside the paper
BACK_SHARE = 3.0 / 85.0  # ... and this share of the model's print size: 3 mm at 85 mm, 6.4 mm at 180 mm
CHUNK = 1 << 20  # rays per Embree call (bounds the float32 copies)
AXES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float64)
_EMBREE = threading.Lock()  # one Embree call at a time per process


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) unnormalised face normals (length = twice the area), outward for counter-clockwise faces."""
    tri = np.asarray(vertices, float)[np.asarray(faces)]
    return np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) unit area-weighted vertex normals."""
    n = face_normals(vertices, faces)
    out = np.zeros((len(vertices), 3))
    for k in range(3):
        np.add.at(out, np.asarray(faces)[:, k], n)
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), np.finfo(float).tiny)


def per_face(face: np.ndarray, bary: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """(P, m) sum_k bary[p, k] * corners[face[p], k]: streamed per output column from the small (F, k, m) table,
    with no (P, k, m) gather. `bary` may leave out its last column when that is all ones (k = bary's columns
    + 1): that corner is then added as it is (the same sums: x * 1.0 is x).

    The result is column-major (each output column contiguous, as each is summed) and its sums are those of
    a row-major one, term by term; a column-major `bary` (as `rasterize` gives) is read fastest. A table
    column is spread over the pixels by runs of equal `face` (a raster's rows cross few faces), copying the
    same values as a gather.
    """
    out = np.zeros((corners.shape[2], len(face))).T
    spread = _runs(face)
    for j in range(corners.shape[2]):
        col = out[:, j]
        for k in range(corners.shape[1]):
            term = spread(corners[:, k, j])
            if k < bary.shape[1]:
                term *= bary[:, k]
            col += term
    return out


def _runs(face: np.ndarray):
    """A function giving a new (P,) array `values[face]` for per-face `values` (F,): by runs of equal face ids
    (np.repeat) when they are long, else by a gather."""
    face = np.asarray(face)
    starts = np.flatnonzero(np.r_[len(face) > 0, face[1:] != face[:-1]])
    if len(starts) > len(face) // 4:
        return lambda values: np.take(np.ascontiguousarray(values), face)
    which, lengths = face[starts], np.diff(np.r_[starts, len(face)])
    return lambda values: np.repeat(np.asarray(values)[which], lengths)


def inflation_rays(vertices: np.ndarray, faces: np.ndarray, face: np.ndarray, bary: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Origins (P, 3) on the faces and inward directions (P, 3) from interpolated vertex normals."""
    V, F = np.asarray(vertices, float), np.asarray(faces)
    origins = per_face(face, bary, V[F])
    n = per_face(face, bary, vertex_normals(V, F)[F])
    n /= -np.maximum(np.linalg.norm(n, axis=1, keepdims=True), np.finfo(float).tiny)
    return origins, n


def cube_sides(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) index into AXES of the bounding-box side each face takes (best-matching outward normal)."""
    n = face_normals(vertices, faces)
    return np.argmax(n @ AXES.T, axis=1)


def cube_rays(vertices: np.ndarray, faces: np.ndarray, face: np.ndarray, bary: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Origins (P, 3) on the bounding-box side of each point's face and directions (P, 3) into the box."""
    V, F = np.asarray(vertices, float), np.asarray(faces)
    side = cube_sides(V, F)
    bound = np.where(side % 2 == 0, V.max(axis=0)[side // 2], V.min(axis=0)[side // 2])  # (F,) the side's plane
    corners = V[F].copy()
    corners[np.arange(len(F)), :, side // 2] = bound[:, None]  # the face flattened onto its side
    return per_face(face, bary, corners), -AXES[side[face]]


def mode_rays(mode: str, vertices: np.ndarray, faces: np.ndarray, face: np.ndarray, bary: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Depth-0 origins and unit directions (P, 3) of `mode` for points `bary` (P, 3) of faces `face` (P,)."""
    if mode in ("inflation", "clipping"):
        return inflation_rays(vertices, faces, face, bary)
    if mode == "cube":
        return cube_rays(vertices, faces, face, bary)
    raise ValueError(f"unknown projection mode {mode!r}; expected one of {', '.join(MODES)}")


def back_mm(size_mm: float | None) -> float:
    """How far (print mm) outside the paper inflation and cube rays start for a model printed at `size_mm`.

    A structure pokes out of its papermesh by a share of the model's size, not by a fixed length, so the
    start scales with the size; never less than `BACK_MM`.
    """
    if size_mm is None or not np.isfinite(size_mm):
        return BACK_MM
    return max(BACK_MM, BACK_SHARE * float(size_mm))


def depth_window(mode: str, near_mm: float | None = None, far_mm: float | None = None,
                 back: float = BACK_MM) -> tuple[float, float]:
    """(start, stop) depths in mm a mode's rays look between; `back` is `back_mm` of the print size."""
    if mode == "clipping":
        start = 0.0 if near_mm is None else float(near_mm)
        stop = np.inf if far_mm is None else float(far_mm)
        if not 0 <= start < stop:
            raise ValueError(f"clipping needs 0 <= near_mm < far_mm, got {start:g}..{stop:g}")
        return start, stop
    return -float(back), np.inf


class Caster:
    """One structure surface in an Embree scene (float32, shifted to its own corner for precision)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        V, F = np.asarray(vertices, float), np.asarray(faces, np.int64)
        if len(F) == 0:
            raise ValueError("cannot cast rays at an empty surface")
        self.shift = V.min(axis=0)
        self.normals = face_normals(V, F)
        with _EMBREE:
            self.scene = rtcore_scene.EmbreeScene()
            TriangleMesh(scene=self.scene, vertices=(V - self.shift).astype(np.float32),
                         indices=F.astype(np.int32))

    def first_hits(self, origins: np.ndarray, directions: np.ndarray, directions32: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
        """(P,) int64 first face hit (-1: none) and (P,) float64 ray parameter of the hit (inf: none).

        directions32 : (P, 3) float32, C order: `directions` as Embree takes them, when the caller has them
            already (one conversion for every structure cast from the same rays).
        """
        n = len(origins)
        face, t = np.empty(n, np.int64), np.empty(n)
        if directions32 is None:
            directions32 = np.ascontiguousarray(directions, np.float32)
        o = np.empty((min(n, CHUNK), 3), np.float32)
        for s in range(0, n, CHUNK):
            e = min(s + CHUNK, n)
            np.subtract(origins[s:e], self.shift, out=o[:e - s])  # in float64, rounded once to float32
            with _EMBREE:
                out = self.scene.run(o[:e - s], directions32[s:e], output=1)
            hit = out["geomID"] >= 0
            np.copyto(face[s:e], np.where(hit, out["primID"], -1))
            np.copyto(t[s:e], np.where(hit, out["tfar"], np.inf))
        return face, t


class RayField:
    """One piece's rays: depth-0 origins and unit directions (P, 3), with what every cast from them shares (the
    origins moved to each start depth, the directions in float32), so several structures cast from one field
    repeat none of it."""

    def __init__(self, origins: np.ndarray, directions: np.ndarray):
        self.origins = np.asarray(origins, float)
        self.directions = np.asarray(directions, float)
        self._starts: dict[float, np.ndarray] = {}
        self._directions32: np.ndarray | None = None
        self._rows: np.ndarray | None = None

    def start(self, start: float) -> np.ndarray:
        """(P, 3) float64 origins moved `start` mm along their rays: o + start * d."""
        if start not in self._starts:
            self._starts[start] = self.origins + start * self.directions
        return self._starts[start]

    def rows(self) -> np.ndarray:
        """(P, 3) float64 directions, C order: a ray's direction contiguous (a column-major field, as
        `inflation_rays` gives, copied once, not per cast's gather of the hit rows)."""
        if self._rows is None:
            self._rows = np.ascontiguousarray(self.directions)
        return self._rows

    def directions32(self) -> np.ndarray:
        """(P, 3) float32 directions, C order (as Embree takes them)."""
        if self._directions32 is None:
            self._directions32 = self.rows().astype(np.float32)
        return self._directions32


def cast(caster: Caster, origins: np.ndarray | RayField, directions: np.ndarray | None, start: float, stop: float
         ) -> tuple[np.ndarray, np.ndarray]:
    """Cast rays o + t d for t in [start, stop]; (P,) bool hit and (P,) float32 depth t (NaN on a miss).

    `origins` may be a `RayField` (then `directions` is None or its directions): the same result, with the
    field's shared arrays reused. A ray whose first hit leaves the solid started inside it: its depth is
    `start` (the cut face).
    """
    field = origins if isinstance(origins, RayField) else RayField(origins, directions)
    d = field.directions
    face, t = caster.first_hits(field.start(start), d, field.directions32())
    hit = face >= 0
    on = np.flatnonzero(hit)  # rows taken by index: the same rows as a mask selects, faster
    leaving = np.zeros(len(face), bool)
    # row-major operands, as ever: einsum's sums (and so the sign of a grazing hit) depend on the layout
    leaving[on] = np.einsum("pj,pj->p", np.ascontiguousarray(caster.normals.take(face.take(on), axis=0)),
                            np.ascontiguousarray(field.rows().take(on, axis=0))) > 0
    depth = np.where(leaving, start, start + t)
    hit &= depth <= stop
    return hit, np.where(hit, depth, np.nan).astype(np.float32)
