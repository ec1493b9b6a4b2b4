"""Geometry of triangle meshes on plain arrays, one implementation of each helper.

- `measure`: cross products, face normals and areas, edge lengths, angles, signed volume;
- `topology`: unique edges, welding, components, closedness/orientation/genus, joining meshes;
- `distance`: closest points on triangles, barycentric coordinates;
- `creation`: icosphere and midpoint subdivision;
- `solids`: manifold3d solids for booleans.

Import from the submodules (`from nestcraft.geometry.measure import face_areas`): a step's cache key then
covers only the geometry it uses (nestcraft.caching follows imports module by module).
"""
