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
