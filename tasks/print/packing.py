"""Shape-aware packing of pieces onto pages (each portrait or landscape) on a 1 mm occupancy raster.

Each piece outline (faces and tabs, united) is grown by half the gap plus one cell and rasterised; two
pieces whose rasters are disjoint are therefore at least `gap_mm` apart, so the raster is conservative
and the exact geometry never overlaps. A piece goes where its lower edge is highest on the first page
that has room (ties: leftmost), found for all positions at once by FFT correlation of its raster with
the page's (the page spectrum is kept between placements). Positions are whole cells; the exact
bounding box always stays inside the usable area.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from PIL import Image, ImageDraw
from scipy.fft import irfft2, next_fast_len, rfft2

CELL_MM = 1.0  # raster resolution


@dataclass(frozen=True)
class Orientation:
    """A piece turned by `angle` (radians): bounding-box size (w, h) mm and its occupancy raster.

    mask : (mh, mw) bool, cells of the grown outline with the bounding-box corner at cell (pad, pad).
    """

    angle: float
    w: float
    h: float
    mask: np.ndarray


def outline(polygons: list[np.ndarray]) -> shapely.Geometry:
    """Union of `polygons` (each (P, 2) mm), the area a piece covers (made in runs of equal length: one
    vectorised call per run instead of one Polygon per face; the same polygons in the same order)."""
    rings = [np.asarray(p, float) for p in polygons if len(p) >= 3]
    parts, start = [], 0
    for k in range(1, len(rings) + 1):
        if k == len(rings) or rings[k].shape != rings[start].shape:
            parts.extend(shapely.polygons(np.stack(rings[start:k])).tolist())
            start = k
    return shapely.union_all(parts)


def pad_cells(gap_mm: float) -> int:
    return int(np.ceil((0.5 * gap_mm + CELL_MM) / CELL_MM)) + 1


def orientation(shape: shapely.Geometry, angle: float, gap_mm: float) -> Orientation:
    """Raster of `shape` (mm, local frame) turned by `angle`, grown by gap/2 + one cell."""
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, s], [-s, c]])
    turned = shapely.transform(shape, lambda xy: xy @ rot)
    x0, y0, x1, y1 = turned.bounds
    pad = pad_cells(gap_mm)
    grown = shapely.transform(turned.buffer(0.5 * gap_mm + CELL_MM, quad_segs=4),
                              lambda xy: (xy - (x0, y0)) / CELL_MM + pad)
    mw = int(np.ceil((x1 - x0) / CELL_MM)) + 2 * pad + 1
    mh = int(np.ceil((y1 - y0) / CELL_MM)) + 2 * pad + 1
    img = Image.new("1", (mw, mh), 0)
    draw = ImageDraw.Draw(img)
    for part in getattr(grown, "geoms", [grown]):
        draw.polygon([tuple(p) for p in np.asarray(part.exterior.coords)], fill=1, outline=1)
    return Orientation(float(angle), float(x1 - x0), float(y1 - y0), np.array(img, bool))


def pack(options: list[list[Orientation]], usables: list[tuple[float, float, float, float]], gap_mm: float,
         order: list[int], prefer: int = 0, masks: dict | None = None, beat: tuple[int, float] | None = None
         ) -> tuple[list[tuple[int, int, float, float]], list[int]] | None:
    """Place pieces in `order` on sheets whose usable area is one of `usables` (x0, y0, x1, y1; the sheet
    portrait, landscape). Returns (page, orientation index, x, y of the bounding-box corner) per piece and
    the usable-area index of each page; a new page takes `usables[prefer]` when the piece that opens it
    fits there, else the first it fits. `masks`: a dict kept between calls with the same `options`, `usables`
    and `gap_mm` (the orientations' spectra, computed once for all the orderings tried).

    `beat`: another packing's `packing_key`; None is returned as soon as this one's key cannot be less (it
    never falls as pieces are added: pages only open and the last page's lowest bottom only sinks), so an
    ordering that has lost stops early."""
    grids = []
    pad = pad_cells(gap_mm)
    for x0, y0, x1, y1 in usables:
        grids.append((next_fast_len(int(np.ceil((y1 - y0) / CELL_MM)) + 2 * pad + 4, real=True),
                      next_fast_len(int(np.ceil((x1 - x0) / CELL_MM)) + 2 * pad + 4, real=True)))
    pages: list[np.ndarray] = []
    kinds: list[int] = []
    spectra: list[np.ndarray | None] = []  # rfft2 of each page's raster, made again when a piece next tries
    # the page after a placement on it
    masks = {} if masks is None else masks  # conj(rfft2) of each orientation's raster per sheet kind
    free_cells: list[int] = []
    out: list = [None] * len(options)
    last = 0.0  # the lowest bottom on the last page, as `packing_key` finds it
    for i in order:
        spot, page, opened = None, 0, False
        need = min(int(o.mask.sum()) for o in options[i])
        for page in range(len(pages)):
            if free_cells[page] < need:
                continue  # cannot hold the piece in any orientation: skip the correlations
            if spectra[page] is None:
                spectra[page] = rfft2(pages[page].astype(np.float32))
            spot = _best_spot(pages[page], spectra[page], options[i], (i, kinds[page]), masks,
                              *_size(usables[kinds[page]]))
            if spot is not None:
                break
        if spot is None:
            tries = [prefer] + [k for k in range(len(usables)) if k != prefer]
            for kind in tries:
                spot = _best_spot(np.zeros(grids[kind], bool), None, options[i], (i, kind), masks,
                                  *_size(usables[kind]))
                if spot is not None:
                    break
            if spot is None:
                raise ValueError(f"pack: piece {i} fits no sheet in any of its orientations")
            pages.append(np.zeros(grids[kind], bool))
            kinds.append(kind)
            spectra.append(None)
            free_cells.append(grids[kind][0] * grids[kind][1])
            page, opened = len(pages) - 1, True
        _, k, r, c = spot
        o = options[i][k]
        mh, mw = o.mask.shape
        pages[page][r:r + mh, c:c + mw] |= o.mask
        free_cells[page] = int(pages[page].size - pages[page].sum())
        spectra[page] = None
        x0, y0 = usables[kinds[page]][:2]
        out[i] = (page, k, x0 + c * CELL_MM, y0 + r * CELL_MM)
        if page == len(pages) - 1:  # the last page: its lowest bottom (a page just opened starts afresh)
            last = out[i][3] + o.h if opened else max(last, out[i][3] + o.h)
        if beat is not None and (len(pages), round(float(last), 6)) >= beat:
            return None
    return out, kinds


def _size(usable: tuple[float, float, float, float]) -> tuple[float, float]:
    return usable[2] - usable[0], usable[3] - usable[1]


def _best_spot(occupied, spectrum, options: list[Orientation], key: tuple, masks: dict, uw: float, uh: float):
    """(lower edge, orientation, row, col) of the highest free position over all orientations, or None;
    among equally high ones the leftmost, then the first orientation.

    Overlap counts for every offset come from one circular FFT correlation on the page grid; the
    offsets searched keep the mask inside the grid, where circular equals linear correlation. The
    orientations are tried lowest first: one taller than the best lower edge so far cannot reach it
    (its lower edge is at least its height) and is skipped, correlation and all.
    """
    best = None
    eps = 1e-9 * max(uw, uh)
    for k in sorted(range(len(options)), key=lambda k: options[k].h):
        o = options[k]
        if best is not None and o.h > best[0]:
            break  # and so are all the taller ones after it
        r_max = int(np.floor((uh - o.h + eps) / CELL_MM))
        c_max = int(np.floor((uw - o.w + eps) / CELL_MM))
        if r_max < 0 or c_max < 0:
            continue
        if spectrum is None:
            free = np.ones((r_max + 1, c_max + 1), bool)
        else:
            if (*key, k) not in masks:
                masks[(*key, k)] = np.conj(rfft2(o.mask.astype(np.float32), s=occupied.shape))
            hits = irfft2(spectrum * masks[(*key, k)], s=occupied.shape)
            free = hits[:r_max + 1, :c_max + 1] < 0.5
        mh, mw = o.mask.shape
        # Lowest bottom first, then leftmost: row-major order, since the bottom (row + h) grows with the row.
        for j in np.flatnonzero(free):  # confirm exactly: float32 FFT counts are only approximate
            r, c = divmod(int(j), free.shape[1])
            if not (occupied[r:r + mh, c:c + mw] & o.mask).any():
                cand = (float(r * CELL_MM + o.h), k, r, c)
                if best is None or (cand[0], cand[3], cand[1]) < (best[0], best[3], best[1]):
                    best = cand
                break
    return best


def packing_key(placement: list[tuple[int, int, float, float]], kinds: list[int],
                options: list[list[Orientation]]) -> tuple[int, float]:
    """(sheets, lowest bottom on the last sheet, rounded to 1e-6 mm) of a packing: the less, the better."""
    pages = len(kinds)
    last = max(p[3] + options[i][p[1]].h for i, p in enumerate(placement) if p[0] == pages - 1)
    return pages, round(float(last), 6)
