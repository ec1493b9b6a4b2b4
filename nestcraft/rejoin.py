"""Re-joining the patches of a page split, to check independently that the split was needed.

A piece (or one patch of the unfolder's split) whose patch does not fit the printable area is cut into
patches that do ("page" split, see nestcraft.net). Nothing the layout computed is trusted here: the
patches are re-joined along edges they share (the split edges, or old cuts between them), each by the
rigid motion (rotation and translation, no mirror) that lays its copy of a shared edge onto the copy in a
patch already placed, over a spanning tree of the patches (breadth-first from patch 1, shared edges in
sorted order). The two copies of each tree edge must be congruent. If the re-joined patch has no
overlapping faces and its faces and remaining tabs fit the printable area, portrait or landscape, in some
rotation, with `tol.edge_length_mm` to spare on each side, one patch would have done: the split is
reported. (One spanning tree is a witness, not a proof: a split is only reported when it is surely
unneeded.)
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import shapely

from nestcraft.net import Net, Piece
from nestcraft.tolerances import TOL, Tolerances

SWEEP_DEG = 0.05  # rotations tried when testing a fit, besides the hull's side directions


@dataclass(frozen=True)
class Rejoined:
    """The patches of one unit laid out as one patch.

    faces_2d : (F, 3, 2) float64, all faces of the patches, moved rigidly.
    tabs : list of (P, 2) float64, tabs on edges the patches were not re-joined along, moved with their patch.
    shared_edges : sorted vertex pairs shared by two patches (the split edges, and old cuts between them).
    joined_edges : the shared edges re-joined along (a spanning tree of the patches).
    problems : why the patches do not re-join (disconnected, non-congruent shared edges), else empty.
    """

    faces_2d: np.ndarray
    tabs: list
    shared_edges: list
    joined_edges: list
    problems: list


def _sides(piece: Piece) -> dict[tuple[int, int], list[tuple[int, int]]]:
    """Sorted vertex pair -> [(face, corner k)] of the sides k -> k+1 of the patch's faces on that edge."""
    out: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for f, tri in enumerate(np.asarray(piece.faces_3d, np.int64)):
        for k in range(3):
            out.setdefault(tuple(sorted((int(tri[k]), int(tri[(k + 1) % 3])))), []).append((f, k))
    return out


def _copy(piece: Piece, side: tuple[int, int], edge: tuple[int, int]) -> np.ndarray:
    """(2, 2) 2D points of `edge` (lo, hi) on face side `side` of `piece`."""
    f, k = side
    tri = np.asarray(piece.faces_3d, np.int64)[f]
    f2 = np.asarray(piece.faces_2d, float)[f]
    pos = {int(tri[k]): f2[k], int(tri[(k + 1) % 3]): f2[(k + 1) % 3]}
    return np.array([pos[edge[0]], pos[edge[1]]])


def _motion(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R (2, 2) and translation t with src[0] -> dst[0] and src[1] on the ray dst[0] -> dst[1]."""
    a = np.arctan2(*(dst[1] - dst[0])[::-1]) - np.arctan2(*(src[1] - src[0])[::-1])
    c, s = np.cos(a), np.sin(a)
    rot = np.array([[c, -s], [s, c]])
    return rot, dst[0] - rot @ src[0]


def rejoin(patches: list[Piece], tol: Tolerances = TOL) -> Rejoined:
    """Lay the patches of one unit out as one patch along their shared edges (see the module docstring)."""
    sides = [_sides(p) for p in patches]
    open_edges = [{e for e, s in sd.items() if len(s) == 1} for sd in sides]
    shared: dict[tuple[int, int], list[int]] = {}
    for i, edges in enumerate(open_edges):
        for e in edges:
            shared.setdefault(e, []).append(i)
    split_edges = sorted(e for e, owners in shared.items() if len(owners) == 2)
    motions: dict[int, tuple[np.ndarray, np.ndarray]] = {0: (np.eye(2), np.zeros(2))}
    problems: list[str] = []
    joined: list[tuple[int, int]] = []
    queue = deque([0])
    while queue:
        i = queue.popleft()
        rot_i, t_i = motions[i]
        for e in split_edges:
            if i not in shared[e]:
                continue
            j = shared[e][1] if shared[e][0] == i else shared[e][0]
            if j in motions:
                continue
            dst = _copy(patches[i], sides[i][e][0], e) @ rot_i.T + t_i
            src = _copy(patches[j], sides[j][e][0], e)
            la, lb = np.linalg.norm(dst[1] - dst[0]), np.linalg.norm(src[1] - src[0])
            if abs(la - lb) > tol.edge_length_mm:
                problems.append(f"shared edge ({e[0]}, {e[1]}) of {patches[i].name!r} and {patches[j].name!r} "
                                f"is {la:.3f} vs {lb:.3f} mm long (not congruent)")
            motions[j] = _motion(src, dst)
            joined.append(e)
            queue.append(j)
    missing = [patches[k].name for k in range(len(patches)) if k not in motions]
    if missing:
        problems.append(f"patches {', '.join(map(repr, missing))} share no edge with the others "
                        "(they do not re-join into one patch)")
    joined_set = set(joined)
    faces, tabs = [], []
    for k, p in enumerate(patches):
        rot, t = motions.get(k, (np.eye(2), np.zeros(2)))
        faces.append(np.asarray(p.faces_2d, float) @ rot.T + t)
        tabs += [np.asarray(tab.polygon, float) @ rot.T + t for tab in p.tabs
                 if tuple(sorted(map(int, tab.edge))) not in joined_set]
    return Rejoined(np.concatenate(faces), tabs, split_edges, sorted(joined), problems)


def fitting_rotation(points: np.ndarray, sizes: list[tuple[float, float]], slack: float = 0.0) -> tuple | None:
    """(angle in degrees, width, height, usable size) of a rotation of `points : (P, 2)` whose bounding box
    fits one of `sizes` (w, h) with `slack` to spare on each side, or None. Tries every SWEEP_DEG and the
    directions of the convex hull's sides (a minimal box has a side along one)."""
    pts = np.asarray(points, float).reshape(-1, 2)
    hull = np.asarray(shapely.MultiPoint(pts).convex_hull.exterior.coords)[:-1] if len(pts) >= 3 else pts
    d = np.roll(hull, -1, axis=0) - hull
    sides = -np.arctan2(d[:, 1], d[:, 0])
    angles = np.concatenate([np.radians(np.arange(0.0, 180.0, SWEEP_DEG)), sides, sides + np.pi / 2])
    c, s = np.cos(angles), np.sin(angles)
    x = hull[:, 0, None] * c - hull[:, 1, None] * s
    y = hull[:, 0, None] * s + hull[:, 1, None] * c
    w, h = x.max(0) - x.min(0), y.max(0) - y.min(0)
    for uw, uh in sizes:
        ok = np.flatnonzero((w <= uw - 2 * slack) & (h <= uh - 2 * slack))
        if len(ok):
            k = int(ok[0])
            return float(np.degrees(angles[k]) % 360.0), float(w[k]), float(h[k]), (uw, uh)
    return None


def _faces_overlap(faces_2d: np.ndarray, tol: Tolerances) -> bool:
    shapes = shapely.polygons(faces_2d)
    tree = shapely.STRtree(shapes)
    a, b = tree.query(shapes, predicate="intersects")
    keep = a < b
    if not keep.any():
        return False
    area = shapely.area(shapely.intersection(shapes[a[keep]], shapes[b[keep]]))
    return bool((area > tol.overlap_area_mm2).any())


def page_split_units(net: Net) -> dict[tuple[str, str], list[Piece]]:
    """(piece, unit) -> its "page" patches in net order; the unit is the patch's `split_from`."""
    units: dict[tuple[str, str], list[Piece]] = {}
    for p in net.pieces:
        if p.split == "page":
            units.setdefault((p.base, p.split_from or p.base), []).append(p)
    return units


def check_page_splits(net: Net, tol: Tolerances = TOL) -> list[str]:
    """Violations of the "page" splits of a net: patches that do not re-join, or a split that was not needed."""
    units = page_split_units(net)
    sizes = net.usable_sizes()
    out: list[str] = []
    if units and not sizes:
        return [f"piece {base!r} is split to fit the page, but the net records no paper, margin and bands "
                "to check that against" for base in sorted({b for b, _ in units})]
    for (base, unit), patches in units.items():
        if len(patches) < 2:
            out.append(f"piece {base!r}: {unit!r} is split to fit the page into only one patch "
                       f"({patches[0].name!r})")
            continue
        if not all(np.isfinite(np.asarray(p.faces_2d, float)).all()
                   and all(np.isfinite(np.asarray(t.polygon, float)).all() for t in p.tabs) for p in patches):
            continue  # reported by the piece checks; no re-join from non-finite corners
        joined = rejoin(patches, tol)
        out += [f"piece {base!r}: page split of {unit!r}: {m}" for m in joined.problems]
        if joined.problems:
            continue
        points = np.vstack([joined.faces_2d.reshape(-1, 2)] + [t.reshape(-1, 2) for t in joined.tabs])
        fit = fitting_rotation(points, sizes, tol.edge_length_mm)
        if fit is not None and not _faces_overlap(joined.faces_2d, tol):
            angle, w, h, (uw, uh) = fit
            out.append(f"piece {base!r}: the page split of {unit!r} into {len(patches)} patches was not needed: "
                       f"re-joined it is {w:.1f} x {h:.1f} mm turned {angle:.2f} deg, inside the printable "
                       f"{uw:g} x {uh:g} mm")
    return out
