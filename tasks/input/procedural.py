"""Procedural structures: dense closed genus-0 surfaces generated from catalog parameters, with no file.

For models no measured mesh or volume is available offline for (the plant cell, the synthetic nestings),
a catalog source `procedural: SHAPE` names a shape and its parameters (see catalog/README.md). Every
shape is built the same way, so every output is closed, genus 0, outward and free of self-intersections:

1. an icosphere (`subdivisions`) gives unit directions d, optionally with seeded ripples (the ripple field
   of `nestcraft.shapes.bumpy`, rescaled to `amplitude`);
2. each direction is moved along itself to the unit shape, t(d) d: the shape is star-shaped about its
   centre, so the triangles of neighbouring directions cannot cross (each stays inside its own cone);
3. axis scaling by `radii_mm` (a linear map keeps that property), for a bean a bend of its long x axis
   towards +y (a diffeomorphism, kept far from its fold), then rotation and translation.

The chamber is the exception: a heart chamber with vessel stumps (far from its convex hull), made as an
implicit surface (an ellipsoid smoothly united with capsules along fixed polylines scaled by the radii: two
vessels leave the top, a third arches over and runs down beside the chamber without touching it, so the
union is one ball) and meshed by marching cubes on a grid offset from the shape's symmetry planes (no
vertex of the level set falls exactly on a grid point, so no face is degenerate).

The result depends on the parameters only (no randomness beyond the ripples' seed).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from nestcraft.errors import CatalogError

SHAPES = ("ellipsoid", "superellipsoid", "bean", "lens", "chamber")
DEFAULT_POWER = 4.0  # superellipsoid exponent: a rounded box
DEFAULT_BEND_DEG = 60.0  # bean: angle subtended by its bent long axis
BEND_SAFETY = 0.8  # a bean's inner side may reach at most this share of the way to its bend centre
MAX_BEND_DEG = 180.0  # beyond a half circle the two ends of a long bean may meet
# chamber vessels: polylines in units of the chamber's radii, and tube radii in units of its smallest radius;
# the arch runs down 0.6 x-radii outside the chamber, the two top vessels end 0.7 y-radii apart, so no two
# parts meet beyond the smooth fillet (CHAMBER_FILLET) whatever the radii
CHAMBER_VESSELS = (
    (((0.0, 0.0, 0.0), (0.1, 0.05, 1.875), (0.83, 0.1, 2.4), (1.67, 0.1, 1.875), (1.6, 0.2, -0.2)), 0.25),
    (((0.0, 0.0, 0.0), (-0.67, 0.54, 2.08)), 0.25),
    (((0.0, 0.0, 0.0), (-0.67, -0.16, 2.17)), 0.21),
)
CHAMBER_FILLET = 0.125  # smooth-union blend width, in units of the smallest radius
CHAMBER_CELLS_PER_LEVEL = 24  # marching-cubes cells across the largest extent per `subdivisions` level
GRID_PHASE = 0.381966  # grid offset in cells (1 - 1/golden ratio): off the shape's symmetry planes
# (no segment is parallel to an axis either: axis-parallel walls give coplanar facet pairs)


def max_bend_deg(radii: tuple[float, float, float], amplitude: float = 0.0) -> float:
    """Largest `bend_deg` a bean of these radii (and ripple amplitude) can take without folding.

    Bending the long axis (half length a) by a total angle 2θ puts the bend centre at R = a / θ on +y; the
    inner side (y up to b (1 + amplitude)) must stay within BEND_SAFETY * R of the axis.
    """
    a, b = float(radii[0]), float(radii[1]) * (1.0 + amplitude)
    return float(min(MAX_BEND_DEG, np.degrees(2.0 * BEND_SAFETY * a / b)))


def unit_directions(subdivisions: int, bumps: dict | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit directions of an icosphere and the relative radius of the ripples along each.

    Parameters
    ----------
    subdivisions : icosphere level (10 * 4**level + 2 vertices, 20 * 4**level faces)
    bumps : {amplitude, count, frequency, seed} or None

    Returns
    -------
    directions : (V, 3) float64, unit length
    faces : (F, 3) int64, outward
    radius : (V,) float64, 1 +- amplitude (all ones without bumps)
    """
    from nestcraft.shapes import bumpy  # imported here: the catalog schema uses `max_bend_deg` without the mesh stack

    if not bumps or bumps.get("amplitude", 0.0) == 0.0:
        V, F = bumpy(subdivisions, bumps=0, scale=1.0)
        return V, F, np.ones(len(V))
    V, F = bumpy(
        subdivisions,
        seed=int(bumps.get("seed", 0)),
        bumps=int(bumps.get("count", 12)),
        max_freq=float(bumps.get("frequency", 6.0)),
        scale=1.0,
    )
    r = np.linalg.norm(V, axis=1)
    ripple = r - 1.0
    peak = float(np.abs(ripple).max())
    radius = 1.0 + float(bumps["amplitude"]) * ripple / peak if peak > 0 else np.ones(len(V))
    return V / r[:, None], F, radius


def unit_extent(shape: str, directions: np.ndarray, power=None) -> np.ndarray:
    """Distance t(d) from the centre to the unit shape (all radii 1) along each unit direction d.

    - ellipsoid: the unit sphere, t = 1;
    - superellipsoid: (|x|^p + |y|^p)^(q/p) + |z|^q = 1 with `power` p, or (p, q); 2 is the sphere, larger
      is boxier, under 2 pointier;
    - lens: two parabolic caps z = +-(1 - x^2 - y^2) meeting at a sharp rim (a biconvex lens);
    - bean: the sphere (bent after scaling, see `bend`).

    Parameters
    ----------
    directions : (V, 3) float64, unit length

    Returns
    -------
    (V,) float64, positive
    """
    d = np.abs(directions)
    if shape in ("ellipsoid", "bean"):
        return np.ones(len(d))
    if shape == "superellipsoid":
        p, q = _exponents(power)
        level = (d[:, 0] ** p + d[:, 1] ** p) ** (q / p) + d[:, 2] ** q
        return level ** (-1.0 / q)
    if shape == "lens":
        # t |dz| = 1 - t^2 dr^2, solved in the form that is stable at the poles (dr = 0) and the rim (dz = 0)
        dr2 = d[:, 0] ** 2 + d[:, 1] ** 2
        return 2.0 / (d[:, 2] + np.sqrt(d[:, 2] ** 2 + 4.0 * dr2))
    raise CatalogError(f"unknown procedural shape {shape!r} (expected one of {', '.join(SHAPES)})", "procedural")


def _exponents(power) -> tuple[float, float]:
    if power is None:
        return DEFAULT_POWER, DEFAULT_POWER
    if isinstance(power, int | float):
        return float(power), float(power)
    p, q = power
    return float(p), float(q)


def bend(points: np.ndarray, bend_deg: float, half_length: float) -> np.ndarray:
    """Bend the x axis into a circular arc towards +y: x in [-a, a] spans `bend_deg` degrees of the arc.

    A point (x, y, z) goes to ((R - y) sin(x/R), R - (R - y) cos(x/R), z) with R = a / (bend / 2): lengths
    along y and z are kept, lengths along x scale by (R - y) / R > 0 (the caller keeps y < R).

    Parameters
    ----------
    points : (V, 3) float64
    bend_deg : total bend angle, degrees (0 leaves the points unchanged)
    half_length : a, half the extent along x

    Returns
    -------
    (V, 3) float64
    """
    if bend_deg == 0:
        return points.copy()
    R = half_length / np.radians(bend_deg / 2.0)
    theta = points[:, 0] / R
    arm = R - points[:, 1]
    return np.stack([arm * np.sin(theta), R - arm * np.cos(theta), points[:, 2]], axis=1)


def _segment_distance(X: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(...,) float64: distance of points X (..., 3) to the segment ab."""
    ab = b - a
    t = np.clip(((X - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(X - a - t[..., None] * ab, axis=-1)


def chamber_surface(radii: np.ndarray, subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """A chamber with three vessel stumps (see CHAMBER_VESSELS), centred at the origin, before rotation.

    The zero set of a signed distance: the ellipsoid of half extents `radii` (a distance bound scaled by
    the smallest radius) smoothly united (polynomial smooth minimum) with one capsule per vessel, meshed by
    marching cubes with CHAMBER_CELLS_PER_LEVEL * subdivisions cells across the largest extent
    (subdivisions 4: about 35 k faces), and at least four across the thinnest vessel.

    Parameters
    ----------
    radii : (3,) float64, positive
    subdivisions : resolution level, >= 1

    Returns
    -------
    vertices : (V, 3) float64
    faces : (F, 3) int64, outward
    """
    from skimage.measure import marching_cubes  # imported here: only this shape needs it

    r_min = float(radii.min())
    vessels = [(np.asarray(poly, dtype=np.float64) * radii, rad * r_min) for poly, rad in CHAMBER_VESSELS]
    ends = np.concatenate([poly for poly, _ in vessels] + [np.diag(radii), -np.diag(radii)])
    margin = 2.0 * max(rad for _, rad in vessels) + CHAMBER_FILLET * r_min
    lo, hi = ends.min(axis=0) - margin, ends.max(axis=0) + margin
    h = float((hi - lo).max()) / (CHAMBER_CELLS_PER_LEVEL * max(1, int(subdivisions)))
    h = min(h, min(rad for _, rad in vessels) / 2)  # at least 4 cells across the thinnest vessel
    lo = lo - GRID_PHASE * h
    axes = [lo[i] + h * np.arange(int(np.ceil((hi[i] - lo[i]) / h)) + 2) for i in range(3)]
    X = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    field = (np.linalg.norm(X / radii, axis=-1) - 1.0) * r_min
    k = CHAMBER_FILLET * r_min
    for poly, rad in vessels:
        tube = np.min([_segment_distance(X, poly[i], poly[i + 1]) for i in range(len(poly) - 1)], axis=0) - rad
        w = np.clip(0.5 + 0.5 * (tube - field) / k, 0.0, 1.0)
        field = tube * (1 - w) + field * w - k * w * (1 - w)
    V, F, _, _ = marching_cubes(field, 0.0, spacing=(h, h, h))
    return V + lo, F.astype(np.int64)  # skimage orients the faces towards increasing field: outward


def procedural_surface(
    shape: str,
    radii_mm,
    centre_mm=(0.0, 0.0, 0.0),
    rotate_deg=(0.0, 0.0, 0.0),
    power=None,
    bend_deg: float | None = None,
    bumps: dict | None = None,
    subdivisions: int = 4,
) -> tuple[np.ndarray, np.ndarray]:
    """A dense closed genus-0 surface from a catalog's procedural parameters.

    Parameters
    ----------
    shape : one of SHAPES
    radii_mm : (3,) half extents along x, y, z before rotation (a bean: before bending; a lens: z is its
        half thickness; a chamber: of its ellipsoid, which also scale its vessels)
    centre_mm : (3,) where the shape's centre goes (a bean: the middle of its bent long axis)
    rotate_deg : (3,) rotation about the fixed x, then y, then z axes, degrees
    power : superellipsoid exponent p or (p, q) for (xy, z); default 4
    bend_deg : bean bend angle, default 60; at most `max_bend_deg(radii_mm, amplitude)`
    bumps : {amplitude (share of the radius), count, frequency, seed} or None
    subdivisions : icosphere level: 20 * 4**subdivisions faces (a chamber: its marching-cubes resolution,
        see `chamber_surface`)

    Returns
    -------
    vertices : (V, 3) float64, millimetres
    faces : (F, 3) int64, outward

    Raises
    ------
    CatalogError
        an unknown shape, non-positive radii, a bend too strong for the radii, a parameter the shape does
        not take (the catalog schema reports these first, with the entry file)
    """
    radii = np.asarray(radii_mm, dtype=np.float64).reshape(3)
    if shape not in SHAPES:
        raise CatalogError(f"unknown procedural shape {shape!r} (expected one of {', '.join(SHAPES)})", "procedural")
    if not (np.isfinite(radii).all() and (radii > 0).all()):
        raise CatalogError(f"radii_mm must be three positive numbers, got {radii.tolist()}", f"procedural {shape}")
    if power is not None and shape != "superellipsoid":
        raise CatalogError("power applies only to a superellipsoid", f"procedural {shape}")
    if bend_deg is not None and shape != "bean":
        raise CatalogError("bend_deg applies only to a bean", f"procedural {shape}")
    if shape == "chamber":
        if bumps:
            raise CatalogError("bumps do not apply to a chamber", f"procedural {shape}")
        points, faces = chamber_surface(radii, int(subdivisions))
    else:
        directions, faces, radius = unit_directions(int(subdivisions), bumps)
        points = directions * (unit_extent(shape, directions, power) * radius)[:, None] * radii
    if shape == "bean":
        angle = DEFAULT_BEND_DEG if bend_deg is None else float(bend_deg)
        limit = max_bend_deg(radii, float((bumps or {}).get("amplitude", 0.0)))
        if not 0 <= angle <= limit:
            raise CatalogError(
                f"bend_deg {angle:g} is outside 0..{limit:.4g} for radii {radii.tolist()}", f"procedural {shape}"
            )
        points = bend(points, angle, float(radii[0]))
    rotation = Rotation.from_euler("xyz", np.asarray(rotate_deg, dtype=np.float64).reshape(3), degrees=True)
    vertices = rotation.apply(points) + np.asarray(centre_mm, dtype=np.float64).reshape(3)
    return np.ascontiguousarray(vertices, dtype=np.float64), np.ascontiguousarray(faces, dtype=np.int64)


def source_surface(source: dict) -> tuple[np.ndarray, np.ndarray]:
    """`procedural_surface` from a catalog source in its JSON form (`ProceduralSource.model_dump()`)."""
    kw = {k: v for k, v in source.items() if k != "procedural"}
    return procedural_surface(source["procedural"], **kw)
