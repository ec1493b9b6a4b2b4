"""Page layout: scale unfolded pieces to real size in mm, turn each for a tight fit and pack them onto pages.

Pieces arrive with `faces_2d` in a local frame where 1 unit = 1 mm at a reference size whose largest
model dimension is `model_extent`; the layout scales everything by `size_mm / model_extent`, so tabs and
3D vertices scale with the faces and the patch stays overlap-free. A local frame may be y-up
(counter-clockwise faces have positive area) or y-down; y-up patches are reflected once so that, on the
y-down page, the front shows the outside of the model. Each piece is moved rigidly (its patches stay
together on one page); only rotations are used, never mirror images.

Packing is shape-aware (`tasks.packing`: the real outlines on a 1 mm raster, each piece where its lower
edge is highest), with the piece in its minimum-area-rectangle orientation, that turned by 90 degrees,
or the orientation that fits the page best; several orderings are tried (two fixed, a few shuffled by
`seed`) and the one with the fewest pages wins. Deterministic for a given seed.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import shapely
from prefect import get_run_logger

from nestcraft.caching import step_task
from nestcraft.errors import UnfoldError
from nestcraft.net import Net, Piece, net_from_dataset, net_to_dataset
from nestcraft.netcheck import check_net, signed_areas_2d
from nestcraft.store import Store
from nestcraft.tasks.print.packing import Orientation, orientation, outline, pack

PAPER_MM = {"A4": (210.0, 297.0), "A3": (297.0, 420.0)}  # portrait width, height
HEADER_MM = 12.0  # band below the top margin: registration marks, sheet number, piece names
FOOTER_MM = 12.0  # band above the bottom margin: registration marks, scale bar, print hint
GAP_MM = 3.0  # space between two packed pieces
MARK_INSET_MM = 5.0  # registration mark centre, from the margin corner
MARK_R_MM, MARK_ARM_MM = 2.5, 4.5  # registration mark: circle radius and half-length of the cross
SWEEP_DEG = 0.25  # coarse orientation sweep for the best fit, refined 25-fold around the best
SHUFFLES = 2  # seeded random orderings tried besides the two fixed ones


@dataclass(frozen=True)
class PageFrame:
    """A portrait sheet and the rectangle pieces may occupy (mm, origin top-left, y down)."""

    paper: str
    width: float
    height: float
    margin: float

    @property
    def usable(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) of the area for pieces, between the header and footer bands."""
        m = self.margin
        return m, m + HEADER_MM, self.width - m, self.height - m - FOOTER_MM

    @property
    def usable_size(self) -> tuple[float, float]:
        x0, y0, x1, y1 = self.usable
        return x1 - x0, y1 - y0

    def registration_marks(self) -> np.ndarray:
        """(4, 2) crosshair centres: TL, TR, BL, BR; symmetric under x' = width - x (duplex)."""
        d = self.margin + MARK_INSET_MM
        return np.array([[d, d], [self.width - d, d], [d, self.height - d], [self.width - d, self.height - d]])


def page_frame(paper: str, margin_mm: float = 10.0) -> PageFrame:
    """The frame of a named paper size; raises UnfoldError for an unknown paper or a margin too large."""
    if paper not in PAPER_MM:
        raise UnfoldError(f"paper {paper!r} is not one of {', '.join(PAPER_MM)}", source="layout")
    w, h = PAPER_MM[paper]
    frame = PageFrame(paper, w, h, float(margin_mm))
    if not 0 <= margin_mm or min(frame.usable_size) <= 0:
        raise UnfoldError(f"margin_mm={margin_mm} leaves no room on {paper}", source="layout")
    return frame


@dataclass(frozen=True)
class Footprint:
    """A piece's outline points in a y-down local frame and its candidate orientations.

    points : (P, 2) float64, all face and tab corners (reference units, y down).
    angles : (K,) float64, candidate rotations in radians, preferred first.
    best_fit : float, the scale factor (page mm per reference unit) at which the piece just fills
        the usable page area in its best orientation.
    """

    points: np.ndarray
    angles: np.ndarray
    best_fit: float


def _rotate(points: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return points @ np.array([[c, s], [-s, c]])


def _extents(hull: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(K, 2) bounding-box width and height of `hull` turned by each angle."""
    c, s = np.cos(angles), np.sin(angles)
    x = hull[:, 0, None] * c[None] - hull[:, 1, None] * s[None]
    y = hull[:, 0, None] * s[None] + hull[:, 1, None] * c[None]
    return np.stack([x.max(0) - x.min(0), y.max(0) - y.min(0)], axis=1)


def y_down(piece: Piece) -> tuple[np.ndarray, list[np.ndarray]]:
    """Faces (F, 3, 2) and tab polygons in a y-down frame; reflects a y-up patch, rejects mixed winding."""
    f2 = np.asarray(piece.faces_2d, float)
    tabs = [np.asarray(t.polygon, float) for t in piece.tabs]
    area = signed_areas_2d(f2)
    if (area > 0).all():
        flip = np.array([1.0, -1.0])
        return f2 * flip, [t * flip for t in tabs]
    if not (area < 0).all():
        raise UnfoldError(f"{int((area > 0).sum())} of {len(area)} faces are wound the other way "
                          "(mirrored or degenerate faces)", source=f"piece {piece.name!r}")
    return f2, tabs


def footprint(piece: Piece, usable_size: tuple[float, float]) -> Footprint:
    """Outline and candidate orientations of one piece for a usable page area (w, h) in mm."""
    f2, tabs = y_down(piece)
    points = np.vstack([f2.reshape(-1, 2)] + [t.reshape(-1, 2) for t in tabs])
    hull = np.asarray(shapely.MultiPoint(points).convex_hull.exterior.coords)[:-1]
    d = np.roll(hull, -1, axis=0) - hull
    edge_angles = np.mod(-np.arctan2(d[:, 1], d[:, 0]), np.pi / 2)  # turn that aligns a hull side with x
    ext = _extents(hull, edge_angles)
    area = ext[:, 0] * ext[:, 1]
    ties = np.flatnonzero(area <= area.min() * (1 + 1e-12))
    best = int(ties[np.argmin(edge_angles[ties])])
    tight = edge_angles[best]
    if ext[best, 0] < ext[best, 1]:  # long side horizontal first (the error message quotes it as w x h)
        tight += np.pi / 2
    w, h = usable_size
    coarse = np.concatenate([np.radians(np.arange(0.0, 180.0, SWEEP_DEG)), edge_angles,
                             edge_angles + np.pi / 2])
    fit = _fit_scale(hull, coarse, w, h)
    a0 = coarse[int(np.argmax(fit))]
    fine = a0 + np.radians(np.linspace(-SWEEP_DEG, SWEEP_DEG, 51))
    fine_fit = _fit_scale(hull, fine, w, h)
    a_fit = float(fine[int(np.argmax(fine_fit))]) if fine_fit.max() > fit.max() else float(a0)
    quarter = np.arange(4) * np.pi / 2  # all four right-angle turns: irregular outlines nest differently
    angles = np.concatenate([tight + quarter, a_fit + quarter])
    return Footprint(points, np.mod(angles, 2 * np.pi), float(max(fit.max(), fine_fit.max())))


def _fit_scale(hull: np.ndarray, angles: np.ndarray, w: float, h: float) -> np.ndarray:
    ext = _extents(hull, angles)
    return np.minimum(w / ext[:, 0], h / ext[:, 1])


def _floor_size(size: float) -> float:
    return float(np.floor(size * 10.0 * (1 + 1e-12)) / 10.0)


def max_fitting_size(pieces: list[Piece], paper: str, model_extent: float, margin_mm: float = 10.0) -> float:
    """Largest model size in mm (floored to 0.1 mm) at which every piece fits on one page."""
    frame = page_frame(paper, margin_mm)
    _check_extent(model_extent)
    if not pieces:
        raise UnfoldError("no pieces to lay out", source="layout")
    return min(_piece_max_size(footprint(p, frame.usable_size), model_extent) for p in pieces)


def _piece_max_size(fp: Footprint, model_extent: float) -> float:
    return _floor_size(fp.best_fit * model_extent)


def _check_extent(model_extent: float) -> None:
    if not np.isfinite(model_extent) or model_extent <= 0:
        raise UnfoldError(f"model_extent={model_extent} must be a positive length", source="layout")


def layout(pieces: list[Piece], paper: str = "A4", size_mm: float | None = None, model_extent: float = 1.0,
           margin_mm: float = 10.0, seed: int = 0) -> Net:
    """Scale, turn and pack pieces onto pages of `paper`; returns the Net in page frames (mm).

    `size_mm` is the assembled model's largest dimension; None picks `max_fitting_size`. Raises
    UnfoldError naming the piece and the largest size that fits when a piece cannot fit a page.
    """
    frame = page_frame(paper, margin_mm)
    _check_extent(model_extent)
    if not pieces:
        raise UnfoldError("no pieces to lay out", source="layout")
    prints = [footprint(p, frame.usable_size) for p in pieces]
    largest = min(_piece_max_size(fp, model_extent) for fp in prints)
    if size_mm is None:
        size_mm = largest
    if not np.isfinite(size_mm) or size_mm <= 0:
        raise UnfoldError(f"size_mm={size_mm} must be a positive length", source="layout")
    scale = float(size_mm) / float(model_extent)
    options = [_orientations(p, fp, scale, frame) for p, fp in zip(pieces, prints, strict=True)]
    for piece, fp, opts in zip(pieces, prints, options, strict=True):
        if not opts:
            ext = _extents(fp.points, fp.angles[:1])[0] * scale
            raise UnfoldError(
                f"piece {piece.name!r} is {max(ext):.1f} x {min(ext):.1f} mm at size {size_mm:g} mm; "
                f"it fits {paper} up to {_piece_max_size(fp, model_extent):.1f} mm "
                f"(all pieces fit up to {largest:.1f} mm)", source="layout")
    placement = _best_packing(options, frame, seed)
    n_pages = 1 + max(pl[0] for pl in placement)
    out = [_placed(p, fp, scale, opts[pl[1]].angle, pl[0], pl[2], pl[3])
           for p, fp, opts, pl in zip(pieces, prints, options, placement, strict=True)]
    return Net(pages=[(frame.width, frame.height)] * n_pages, pieces=out, margin_mm=float(margin_mm),
               size_mm=float(size_mm))


def _orientations(piece: Piece, fp: Footprint, scale: float, frame: PageFrame) -> list[Orientation]:
    """The candidate orientations of a piece that fit the usable area, rasterised for packing."""
    uw, uh = frame.usable_size
    ext = _extents(fp.points, fp.angles) * scale
    eps = 1e-9 * max(uw, uh)
    f2, tabs = y_down(piece)
    shape = None
    seen, out = set(), []
    for a, (w, h) in zip(fp.angles, ext, strict=True):
        key = round(float(np.mod(a, 2 * np.pi)), 9)
        if w <= uw + eps and h <= uh + eps and key not in seen:
            seen.add(key)
            if shape is None:
                shape = outline([t * scale for t in f2] + [t * scale for t in tabs])
            out.append(orientation(shape, float(a), GAP_MM))
    return out


def _best_packing(options: list[list[Orientation]], frame: PageFrame, seed: int):
    """(page, orientation index, x, y) per piece from the ordering that needs the fewest pages."""
    area = np.array([max(o.w * o.h for o in opts) for opts in options])
    tall = np.array([min(o.h for o in opts) for opts in options])
    idx = np.arange(len(options))
    orders = [np.lexsort((idx, -key)) for key in (area, tall)]
    rng = np.random.default_rng(seed)
    orders += [rng.permutation(len(options)) for _ in range(SHUFFLES)]
    best, best_key = None, None
    for order in orders:
        placement = pack(options, frame.usable, GAP_MM, [int(i) for i in order])
        pages = 1 + max(p[0] for p in placement)
        last = max(p[3] + options[i][p[1]].h for i, p in enumerate(placement) if p[0] == pages - 1)
        key = (pages, round(float(last), 6))
        if best_key is None or key < best_key:
            best, best_key = placement, key
    return best


def _placed(piece: Piece, fp: Footprint, scale: float, angle: float, page: int, x: float, y: float) -> Piece:
    """A copy of `piece` scaled by `scale`, turned by `angle` and moved to (x, y) on `page`."""
    f2, tabs = y_down(piece)
    shift = np.array([x, y]) - _rotate(fp.points * scale, angle).min(axis=0)

    def move(p: np.ndarray) -> np.ndarray:
        return _rotate(p.reshape(-1, 2) * scale, angle).reshape(p.shape) + shift

    out = copy.deepcopy(piece)
    out.page = int(page)
    out.vertices_3d = np.asarray(piece.vertices_3d, float) * scale
    out.faces_2d = move(f2)
    for tab, poly in zip(out.tabs, tabs, strict=True):
        tab.polygon = move(poly)
    return out


# -- Prefect task ---------------------------------------------------------------------------------------------
@step_task("layout", version="1")
def layout_pieces(unfold_refs: list[str], paper: str, size_mm: float | None, model_extent: float, seed: int,
                  store_url: str, allow_open: bool = False) -> dict:
    """Lay the unfolded pieces out on pages at real size, verify the net independently, store it."""
    logger = get_run_logger()
    store = Store(store_url)
    pieces = [p for ref in unfold_refs for p in net_from_dataset(store.get(ref)).pieces]
    net = layout(pieces, paper, size_mm, model_extent, seed=seed)
    problems = check_net(net, allow_open=allow_open)
    if problems:
        raise UnfoldError(f"the laid-out net fails its checks: {problems[0]} (and {len(problems) - 1} more)",
                          ", ".join(p.name for p in pieces))
    ref, created = store.put("net", net_to_dataset(net))
    logger.info("%d pieces on %d %s pages at %.1f mm", len(pieces), len(net.pages), paper, net.size_mm)
    return {"ref": ref, "created": [ref] if created else [], "pages": len(net.pages), "size_mm": net.size_mm}
