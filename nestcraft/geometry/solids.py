"""Closed triangle meshes as manifold3d solids, for exact booleans and plane splits."""

from __future__ import annotations

import manifold3d as m3d
import numpy as np

from nestcraft.errors import MeshError


def to_manifold(vertices: np.ndarray, faces: np.ndarray, name: str = "mesh", double: bool = False
                ) -> m3d.Manifold:
    """A manifold3d solid from a closed, oriented triangle mesh (several disjoint components allowed).

    Parameters
    ----------
    vertices : (V, 3) float64, stored as float32 by manifold3d unless `double`
    faces : (F, 3) int64
    name : what the mesh is, for the error message
    double : keep the vertices in float64 (`m3d.Mesh64`); read back with `to_mesh64()`

    Raises
    ------
    MeshError
        When manifold3d refuses the mesh (open, non-manifold, ...): it returns an empty solid, never raises.
    """
    if double:
        mesh = m3d.Mesh64(vert_properties=np.ascontiguousarray(vertices, np.float64),
                          tri_verts=np.ascontiguousarray(faces, np.uint64))
    else:
        mesh = m3d.Mesh(vert_properties=np.ascontiguousarray(vertices, np.float32),
                        tri_verts=np.ascontiguousarray(faces, np.uint32))
    solid = m3d.Manifold(mesh)
    if solid.status() != m3d.Error.NoError:
        raise MeshError(f"not a closed 2-manifold solid for booleans ({solid.status().name})", name)
    return solid


def union_if_overlapping(meshes: list[tuple[np.ndarray, np.ndarray]], names: list[str],
                         share: float = 1e-6) -> tuple[np.ndarray, np.ndarray] | None:
    """The boolean union of closed meshes as one surface when two of them overlap (by more than `share` of
    the smaller one's volume), else None: the parts are apart and may be wrapped side by side as they are.

    A group's papermesh wraps its parts together; overlapping parts joined only side by side leave the inner
    walls inside the wrap, which then follows those instead of the outside (a heart's seven touching chambers
    grown into an envelope came out with 55 % of a chamber outside it).
    """
    solids = [to_manifold(v, f, n, double=True) for (v, f), n in zip(meshes, names, strict=True)]
    boxes = [np.asarray(s.bounding_box(), float).reshape(2, 3) for s in solids]
    volumes = [s.volume() for s in solids]
    overlap = any(np.all(boxes[i][0] <= boxes[j][1]) and np.all(boxes[j][0] <= boxes[i][1])
                  and (solids[i] ^ solids[j]).volume() > share * min(volumes[i], volumes[j])
                  for i in range(len(solids)) for j in range(i + 1, len(solids)))
    if not overlap:
        return None
    union = m3d.Manifold.batch_boolean(solids, m3d.OpType.Add).to_mesh64()
    return (np.asarray(union.vert_properties, np.float64)[:, :3].copy(),
            np.asarray(union.tri_verts, np.int64).copy())
