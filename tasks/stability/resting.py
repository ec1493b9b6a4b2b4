"""The pose a model takes when it is set down on a table: the facet of its convex hull it rests on.

A papercraft is built in its display pose, but a rigid model set on a table turns onto the facet of its convex
hull below its centre of mass. A papermesh approximates a flat base with a few large faces, so that facet is
seldom exactly level: the fsaverage inner skull, cut flat 20 mm above its lowest point, rests on a facet
3.9 degrees off level. Bullet reproduces this turn faithfully. Without a resting pose the whole assembly turns
by it while it settles, and the lid's centre of mass, 45 mm up, moves 3.1 mm with it, which the stability
test read as a fall. `resting_rotation` finds that facet, so the stability test starts from the pose the
model rests in and measures only how its pieces move against each other and the table.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

_INSIDE_TOL = 1e-9  # barycentric slack: a centre of mass on a facet's edge counts as over it


def stable_facets(points: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals of the convex hull facets of `points` that `centre` lies over, and their margins.

    A rigid body with centre of mass `centre` can rest on a facet of its hull only if the centre,
    projected onto the facet's plane along the normal, lies inside the facet (triangles; a flat polygon
    split into triangles counts through any of them).

    Returns
    -------
    normals : (K, 3) float64, one row per such facet
    margins : (K,) float64, distance (in the points' unit) from the projected centre to the facet's nearest
        edge, within the facet's own triangle; 0 when it lies on an edge
    """
    P = np.asarray(points, np.float64)
    c = np.asarray(centre, np.float64)
    try:
        hull = ConvexHull(P)
    except (QhullError, ValueError):  # flat or degenerate: nothing to rest on but what is already there
        return np.zeros((0, 3)), np.zeros(0)
    n, d = hull.equations[:, :3], hull.equations[:, 3]
    tri = hull.points[hull.simplices]  # (H, 3, 3)
    q = c - (n @ c + d)[:, None] * n  # the centre projected onto each facet's plane
    # signed distance of q to each edge, positive inside (edges run a->b, b->c, c->a)
    inside = np.empty((len(tri), 3))
    winding = np.sign(np.einsum("hi,hi->h", np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), n))
    for k in range(3):
        a, b = tri[:, k], tri[:, (k + 1) % 3]
        side = np.cross(n, b - a) * winding[:, None]  # points into the triangle
        side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-300)
        inside[:, k] = np.einsum("hi,hi->h", q - a, side)
    scale = max(float(np.ptp(P, axis=0).max()), 1e-300)
    over = inside.min(axis=1) >= -_INSIDE_TOL * scale
    return n[over], np.maximum(inside[over].min(axis=1), 0.0)


def resting_rotation(points: np.ndarray, centre: np.ndarray, max_tilt_deg: float) -> tuple[np.ndarray, float]:
    """The rotation that sets a rigid body down on the hull facet it rests on, and that facet's tilt.

    Of the facets `centre` lies over (`stable_facets`), the one closest to level (its normal closest to -z)
    is taken: for a tilt of a few degrees that is the facet the body tips onto from its display pose. If it
    is more than `max_tilt_deg` off level, the body would fall rather than settle; the identity is returned
    with that tilt, and the simulation shows the fall.

    Parameters
    ----------
    points : (P, 3) float64, every vertex of the body (or of a rigid assembly of bodies), z up
    centre : (3,) float64, its centre of mass

    Returns
    -------
    rotation : (3, 3) float64, a proper rotation (about any point: the caller places it), turning the
        facet's outward normal to -z; the identity when the facet is level or too steep
    tilt_deg : the facet's angle off level, degrees (inf when nothing can rest)
    """
    normals, _ = stable_facets(points, centre)
    if not len(normals):
        return np.eye(3), float("inf")
    best = normals[int(np.argmin(normals[:, 2]))]  # most downward
    tilt = float(np.degrees(np.arccos(np.clip(-best[2], -1.0, 1.0))))
    if tilt > max_tilt_deg or tilt == 0.0:
        return np.eye(3), tilt
    return rotation_onto(best, np.array([0.0, 0.0, -1.0])), tilt


def rotation_onto(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) proper rotation about the axis a x b turning unit vector `a` onto unit vector `b` (not antiparallel).

    The smallest such rotation (Rodrigues): `trimesh.geometry.align_vectors` also turns `a` onto `b` but may
    spin about `b` as well (up to 151 degrees apart over 200 random normals), which would turn the model against the
    tilted table's fixed azimuth."""
    a = np.asarray(a, np.float64) / np.linalg.norm(a)
    b = np.asarray(b, np.float64) / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    if c <= -1.0 + 1e-12:
        raise ValueError("antiparallel vectors: the rotation axis is undefined")
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + k + k @ k / (1.0 + c)
