"""A closed surface mesh as an inside mask on a regular grid, so that the volume pipeline's cleaning
(closing, growing or eroding by a distance, genus-0 meshing) applies to meshes too.

Each grid column along z is a ray: the surface's crossings with it, sorted, bound the inside spans
(even-odd rule, exact for a closed 2-manifold). Column centres are offset from the grid by a small
irrational fraction of the pitch so that no ray passes through a vertex or along an edge of a mesh
whose coordinates are round numbers.

trimesh's `voxelized(pitch).fill()` marks every voxel the surface touches: on the 20,480-face fsaverage pial
surface it gives 550.8 ml for a 500.0 ml mesh in 4.5 s, where the even-odd rule gives 500.0 ml in 0.1 s.
A 10 % thicker mask would shift every `grow_mm` offset by half a voxel.
"""

from __future__ import annotations

import numpy as np

from nestcraft.errors import MeshError
from nestcraft.geometry.topology import topology
from nestcraft.resources import check_memory
from nestcraft.tasks.input.volume import WORK_BYTES_PER_VOXEL, Volume

JITTER = (0.5 + 1e-3 * np.sqrt(2), 0.5 + 1e-3 * np.sqrt(3))  # column centre within its cell, in pitches
PAD = 2  # empty cells around the surface's box, so closing and growing have room
GRID_BYTES_PER_CELL = 17  # int32 entry/exit counts, their int64 running sum, the bool mask, the float32 volume
BYTES_PER_HIT = 160  # the ~20 float64/int64 arrays per (triangle, column) candidate of the ray test


def voxelize(vertices: np.ndarray, faces: np.ndarray, pitch_mm: float, margin_mm: float = 0.0,
             source: str = "mesh") -> Volume:
    """Inside mask (1.0 inside, 0.0 outside) of a closed mesh on a grid of `pitch_mm`, with `margin_mm`
    of room around the mesh's box (e.g. for growing). The affine maps voxel (i, j, k) to world mm.

    Raises MeshError (naming `source`) when the mesh is not a closed oriented 2-manifold, or a column
    crosses it an odd number of times (a self-intersection on the ray).
    """
    V = np.asarray(vertices, float)
    F = np.asarray(faces, np.int64)
    if not (pitch_mm > 0 and np.isfinite(pitch_mm)):
        raise MeshError(f"voxel pitch must be a finite number > 0, got {pitch_mm}", source)
    topo = topology(F, len(V))
    if not topo.manifold:
        raise MeshError(f"cannot voxelize: the surface is not closed (closed={topo.closed}, oriented={topo.oriented})",
                        source)
    pad = PAD + int(np.ceil(max(margin_mm, 0.0) / pitch_mm))
    lo = V.min(axis=0) - pad * pitch_mm
    shape = tuple(int(s) for s in np.ceil((V.max(axis=0) + pad * pitch_mm - lo) / pitch_mm) + 1)
    nx, ny, nz = shape
    cells = float(nx) * ny * nz
    check_memory(cells * (GRID_BYTES_PER_CELL + WORK_BYTES_PER_VOXEL), f"voxel_mm {pitch_mm:g} gives a grid of "
                 f"{nx} x {ny} x {nz} cells ({cells:.3g}) for this mesh; voxelizing and meshing it", source)
    T = (V[F] - lo) / pitch_mm  # (F, 3 corners, 3) in grid units
    # columns whose centre (i + jx, j + jy) may fall in each triangle's xy box
    x0 = np.ceil(T[:, :, 0].min(axis=1) - JITTER[0]).astype(np.int64)
    x1 = np.floor(T[:, :, 0].max(axis=1) - JITTER[0]).astype(np.int64)
    y0 = np.ceil(T[:, :, 1].min(axis=1) - JITTER[1]).astype(np.int64)
    y1 = np.floor(T[:, :, 1].max(axis=1) - JITTER[1]).astype(np.int64)
    wx, wy = np.maximum(x1 - x0 + 1, 0), np.maximum(y1 - y0 + 1, 0)
    counts = wx * wy
    check_memory(float(counts.sum()) * BYTES_PER_HIT, f"voxel_mm {pitch_mm:g}: the ray test of {len(F)} "
                 f"triangles against {nx * ny} columns", source)
    tri = np.repeat(np.arange(len(F)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    ci = x0[tri] + local % np.maximum(wx[tri], 1)
    cj = y0[tri] + local // np.maximum(wx[tri], 1)
    px, py = ci + JITTER[0], cj + JITTER[1]
    a, b, c = T[tri, 0], T[tri, 1], T[tri, 2]
    # barycentric coordinates of the column centre in the triangle's xy projection
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    ok = np.abs(det) > 1e-15
    det = np.where(ok, det, 1.0)
    u = ((px - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (py - a[:, 1])) / det
    v = ((b[:, 0] - a[:, 0]) * (py - a[:, 1]) - (px - a[:, 0]) * (b[:, 1] - a[:, 1])) / det
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1)
    z = (a[:, 2] + u * (b[:, 2] - a[:, 2]) + v * (c[:, 2] - a[:, 2]))[hit]
    col = (ci * ny + cj)[hit]
    order = np.lexsort((z, col))
    col, z = col[order], z[order]
    starts = np.flatnonzero(np.r_[True, col[1:] != col[:-1]])
    sizes = np.diff(np.r_[starts, len(col)])
    if (sizes % 2).any():
        bad = col[starts[np.flatnonzero(sizes % 2)[0]]]
        at = lo + pitch_mm * (np.array([bad // ny, bad % ny]) + JITTER)
        raise MeshError(f"cannot voxelize: the line x={at[0]:.2f}, y={at[1]:.2f} mm crosses it "
                        f"{sizes[sizes % 2 == 1][0]} times (an odd number: the surface self-intersects there)", source)
    # inside spans [z_enter, z_exit) per column: +1 at each entry, -1 at each exit, then a running sum
    delta = np.zeros((nx * ny, nz + 1), np.int32)
    k = np.clip(np.ceil(z - 0.5).astype(np.int64), 0, nz)  # first voxel centre (k + 0.5 ... grid k) past z
    sign = np.where(np.arange(len(z)) - np.repeat(starts, sizes) & 1, -1, 1)
    np.add.at(delta, (col, k), sign)
    inside = np.cumsum(delta[:, :nz], axis=1).reshape(nx, ny, nz) > 0
    affine = np.eye(4)
    affine[:3, :3] *= pitch_mm
    # voxel (i, j, k) is the cell whose z-centre is k + 0.5 in grid units; x, y centres sit at the jitter
    affine[:3, 3] = lo + pitch_mm * np.array([JITTER[0], JITTER[1], 0.5])
    return Volume(inside.astype(np.float32), affine, (pitch_mm,) * 3, source)
