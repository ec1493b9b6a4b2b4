"""Fitting a 2D point set into a rectangle in its best rotation: convex hulls, exact fit scales, rectangles.

Used to decide whether a patch (faces and tabs) fits a page's printable area in some rotation (mirror
images are never used) and to measure how compact a patch is (its smallest enclosing rectangle).
"""

from __future__ import annotations

import numpy as np

FIT_REL = 1e-9  # relative round-off allowed when a patch just fits (fits_page)


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Convex hull `(H, 2)` of `points (P, 2)`, counter-clockwise, collinear points dropped (monotone chain)."""
    p = np.asarray(points, float).reshape(-1, 2)
    p = p[np.lexsort((p[:, 1], p[:, 0]))]
    if len(p) > 1:
        p = p[np.concatenate([[True], (np.diff(p, axis=0) != 0).any(axis=1)])]
    if len(p) < 3:
        return p
    pts = p.tolist()

    def chain(seq):
        out: list = []
        for q in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (q[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(q)
        return out

    lower, upper = chain(pts), chain(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def extents(hull: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Width and height `(K,)` of `hull` rotated by each angle (p -> R(angle) p)."""
    c, s = np.cos(angles), np.sin(angles)
    x = hull[:, 0, None] * c - hull[:, 1, None] * s
    y = hull[:, 0, None] * s + hull[:, 1, None] * c
    return np.ptp(x, axis=0), np.ptp(y, axis=0)


def fit_scale(points: np.ndarray, usable_mm: tuple[float, float], is_hull: bool = False) -> tuple[float, float]:
    """Largest factor the points can be scaled by and still fit a `(w, h)` rectangle, and the rotation.

    Width and height of the rotated hull are sinusoids between *breakpoints* (angles where a hull edge
    is horizontal or vertical), concave where positive, so `min(w / W, h / H)` peaks at a breakpoint or
    where `h W = w H`; both are enumerated (period pi). Rotation by `angle` is `p -> R(angle) p`.
    `is_hull` says the points already are a counter-clockwise convex hull.
    """
    w, h = float(usable_mm[0]), float(usable_mm[1])
    hull = np.asarray(points, float) if is_hull else convex_hull(points)
    if len(hull) < 2:
        return np.inf, 0.0
    d = np.roll(hull, -1, axis=0) - hull
    base = np.mod(-np.arctan2(d[:, 1], d[:, 0]), np.pi / 2)
    bp = np.unique(np.mod(np.concatenate([base, base + np.pi / 2]), np.pi))
    t0, t1 = bp, np.append(bp[1:], bp[0] + np.pi)
    mid = 0.5 * (t0 + t1)
    c, s = np.cos(mid), np.sin(mid)
    x = hull[:, 0, None] * c - hull[:, 1, None] * s
    y = hull[:, 0, None] * s + hull[:, 1, None] * c
    d1 = hull[x.argmax(axis=0)] - hull[x.argmin(axis=0)]  # W = d1x cos - d1y sin on the interval
    d2 = hull[y.argmax(axis=0)] - hull[y.argmin(axis=0)]  # H = d2x sin + d2y cos
    cc, ss = h * d1[:, 0] - w * d2[:, 1], -h * d1[:, 1] - w * d2[:, 0]  # h W - w H = cc cos + ss sin
    root = t0 + np.mod(np.arctan2(-cc, ss) - t0, np.pi)
    cand = np.concatenate([bp, root[root <= t1]])
    ww, hh = extents(hull, cand)
    with np.errstate(divide="ignore"):
        fit = np.minimum(np.where(ww > 0, w / ww, np.inf), np.where(hh > 0, h / hh, np.inf))
    k = int(np.argmax(fit))
    return float(fit[k]), float(cand[k])


def fits_page(points_2d: np.ndarray, usable_mm: tuple[float, float]) -> bool:
    """Whether `points_2d (P, 2)` (mm) fit the printable `(w, h)` in some rotation (mirror images not used)."""
    return fit_scale(points_2d, usable_mm)[0] >= 1.0 - FIT_REL


def rect_area(hull: np.ndarray) -> float:
    """Area of the smallest enclosing rectangle of a convex hull `(H, 2)` (at a hull-edge alignment)."""
    if len(hull) < 3:
        return 0.0
    d = np.roll(hull, -1, axis=0) - hull
    ww, hh = extents(hull, -np.arctan2(d[:, 1], d[:, 0]))
    return float((ww * hh).min())


def poly_area(poly: np.ndarray) -> float:
    """Unsigned area of a simple polygon `(P, 2)` (shoelace)."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
