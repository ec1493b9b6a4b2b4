"""Step g, texture projection: texture structures cast onto the unfolded pieces of their group's papermesh.

`raster` turns each face of a patch into print pixels (one pixel, one 3D point on the face), `rays` gives
each point a ray (inflation, clipping or cube mode) and casts it with Embree, `colour` maps the recorded
depths to C, M, Y ink ramps and mixes them, `step` holds the two cached tasks (`project_textures`,
`colour_textures`).
"""
