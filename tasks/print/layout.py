"""Page layout: scale unfolded pieces to real size in mm, split those too big for a page, pack the patches.

Pieces arrive with `faces_2d` in a local frame where 1 unit = 1 mm at a reference size whose largest
model dimension is `model_extent`; the layout scales everything by `size_mm / model_extent`, so tabs and
3D vertices scale with the faces and the patch stays overlap-free. A local frame may be y-up
(counter-clockwise faces have positive area) or y-down; y-up patches are reflected once so that, on the
y-down page, the front shows the outside of the model. Each patch is moved rigidly onto one sheet; only
rotations are used, never mirror images.

Any paper (`tasks.print.paper`: named or custom WxH, a printer margin) and any size: a piece (or a patch of
the unfolder's fallback split, `<name>.k`) whose patch fits the printable area at `size_mm`, portrait or
landscape, stays one patch; one that does not is cut into patches that fit by
`tasks.unfold.pagefit.split_to_fit` ("page" split, recorded on each patch). Only a face larger than the
printable area is an error, naming the largest size at which every face fits. `size_mm=None` keeps the
paper's guarantee: the largest size at which every piece fits as one patch.

Packing is shape-aware (`tasks.packing`: the real outlines on a 1 mm raster, each patch where its lower
edge is highest), with the patch in its minimum-area-rectangle orientation, that turned by 90 degrees,
or the orientation that fits the sheet best; each sheet is portrait or landscape, chosen when it is
opened (portrait first, or landscape first: both are tried). Several orderings are tried (two fixed, a
few shuffled by `seed`) and the packing with the fewest sheets wins. Deterministic for a given seed.
"""

from __future__ import annotations

import copy
import dataclasses
import re
from collections import Counter
from dataclasses import dataclass

import numpy as np
import shapely

from nestcraft.caching import step_task
from nestcraft.errors import UnfoldError
from nestcraft.geometry.measure import edge_lengths
from nestcraft.net import Net, Piece, net_from_dataset, net_to_dataset
from nestcraft.netcheck import check_net, signed_areas_2d, split_groups
from nestcraft.store import Store
from nestcraft.tasks.print.packing import Orientation, orientation, outline, pack, packing_key
from nestcraft.tasks.print.paper import (  # noqa: F401  (re-exported: pdf.py, svg.py and tests import them here)
    DEFAULT_MARGIN_MM,
    FOOTER_MM,
    HEADER_MM,
    MARK_ARM_MM,
    MARK_INSET_MM,
    MARK_R_MM,
    PAPERS,
    PageFrame,
    page_frame,
)
from nestcraft.workers import run_logger

PAPER_MM = {name: p.size for name, p in PAPERS.items()}  # portrait width, height of the named papers
GAP_MM = 3.0  # space between two packed pieces
SWEEP_DEG = 0.05  # coarse orientation sweep for the best fit, refined 25-fold around the best
SHUFFLES = 2  # seeded random orderings tried besides the two fixed ones
LABEL_NUMBER = re.compile(r"^.*?(\d+)$")  # an edge label: optional prefix, then its number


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


def footprint(piece: Piece, usable_sizes: list[tuple[float, float]]) -> Footprint:
    """Outline and candidate orientations of one piece for the usable page areas (w, h) in mm (portrait,
    landscape); `best_fit` is over all of them."""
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
    coarse = np.concatenate([np.radians(np.arange(0.0, 180.0, SWEEP_DEG)), edge_angles,
                             edge_angles + np.pi / 2])
    quarter = np.arange(4) * np.pi / 2  # all four right-angle turns: irregular outlines nest differently
    angles, best_fit = [tight + quarter], 0.0
    for w, h in usable_sizes:
        fit = _fit_scale(hull, coarse, w, h)
        a0 = coarse[int(np.argmax(fit))]
        fine = a0 + np.radians(np.linspace(-SWEEP_DEG, SWEEP_DEG, 51))
        fine_fit = _fit_scale(hull, fine, w, h)
        a_fit = float(fine[int(np.argmax(fine_fit))]) if fine_fit.max() > fit.max() else float(a0)
        angles.append(a_fit + quarter)
        best_fit = max(best_fit, float(fit.max()), float(fine_fit.max()))
    return Footprint(points, np.mod(np.concatenate(angles), 2 * np.pi), best_fit)


def _fit_scale(hull: np.ndarray, angles: np.ndarray, w: float, h: float) -> np.ndarray:
    ext = _extents(hull, angles)
    return np.minimum(w / ext[:, 0], h / ext[:, 1])


def _floor_size(size: float) -> float:
    return float(np.floor(size * 10.0 * (1 + 1e-12)) / 10.0)


def frames_of(paper: str, margin_mm: float = DEFAULT_MARGIN_MM) -> list[PageFrame]:
    """The sheet in portrait and landscape (one frame for a square sheet)."""
    frame = page_frame(paper, margin_mm)
    return [frame] if frame.width == frame.height else [frame, frame.turned()]


def max_fitting_size(pieces: list[Piece], paper: str, model_extent: float,
                     margin_mm: float = DEFAULT_MARGIN_MM) -> float:
    """Largest model size in mm (floored to 0.1 mm) at which every piece fits one page as one patch."""
    sizes = [f.usable_size for f in frames_of(paper, margin_mm)]
    _check_extent(model_extent)
    if not pieces:
        raise UnfoldError("no pieces to lay out", source="layout")
    return min(_piece_max_size(footprint(p, sizes), model_extent) for p in units(pieces))


def max_face_size(pieces: list[Piece], paper: str, model_extent: float,
                  margin_mm: float = DEFAULT_MARGIN_MM) -> tuple[float, str, int]:
    """(largest model size in mm, floored to 0.1 mm, at which every face fits the printable area; the piece
    and face that limit it)."""
    sizes = [f.usable_size for f in frames_of(paper, margin_mm)]
    _check_extent(model_extent)
    best = (np.inf, "", -1)
    for p in pieces:
        f2 = np.asarray(p.faces_2d, float)
        a = np.radians(np.arange(0.0, 180.0, SWEEP_DEG))
        x = f2[:, :, 0, None] * np.cos(a) - f2[:, :, 1, None] * np.sin(a)  # (F, 3, A)
        y = f2[:, :, 0, None] * np.sin(a) + f2[:, :, 1, None] * np.cos(a)
        w, h = np.ptp(x, axis=1), np.ptp(y, axis=1)
        fit = np.max([np.minimum(uw / w, uh / h).max(axis=1) for uw, uh in sizes], axis=0)  # (F,)
        f = int(np.argmin(fit))
        size = _floor_size(float(fit[f]) * model_extent)
        if size < best[0]:
            best = (size, p.name, f)
    return best


def units(pieces: list[Piece]) -> list[Piece]:
    """The pieces as laid out one by one: a piece, or a patch of the unfolder's split marked "unfold"."""
    out = []
    for group in split_groups(pieces):
        if len(group) == 1 or group[0].split:
            out += group
        else:
            out += [dataclasses.replace(p, split="unfold", base="", patch=0) for p in group]
    return out


def _piece_max_size(fp: Footprint, model_extent: float) -> float:
    return _floor_size(fp.best_fit * model_extent)


def _check_extent(model_extent: float) -> None:
    if not np.isfinite(model_extent) or model_extent <= 0:
        raise UnfoldError(f"model_extent={model_extent} must be a positive length", source="layout")


def layout(pieces: list[Piece], paper: str = "A4", size_mm: float | None = None, model_extent: float = 1.0,
           margin_mm: float = DEFAULT_MARGIN_MM, seed: int = 0) -> Net:
    """Scale, split where needed, turn and pack pieces onto sheets of `paper`; the Net in page frames (mm).

    `paper` is any spec `parse_paper` takes; `size_mm` is the assembled model's largest dimension, None
    picks `max_fitting_size`. A piece that does not fit a sheet at `size_mm` is split into patches that do;
    raises UnfoldError naming the face and the largest size that fits when a single face is too big.
    """
    frames = frames_of(paper, margin_mm)
    sizes = [f.usable_size for f in frames]
    _check_extent(model_extent)
    if not pieces:
        raise UnfoldError("no pieces to lay out", source="layout")
    todo = units(pieces)
    prints = [footprint(p, sizes) for p in todo]
    if size_mm is None:
        size_mm = min(_piece_max_size(fp, model_extent) for fp in prints)
    if not np.isfinite(size_mm) or size_mm <= 0:
        raise UnfoldError(f"size_mm={size_mm} must be a positive length", source="layout")
    scale = float(size_mm) / float(model_extent)
    patches, prints = _fit_to_pages(todo, prints, scale, frames, model_extent, float(size_mm), seed)
    options = [_orientations(p, fp, scale, frames) for p, fp in zip(patches, prints, strict=True)]
    placement, kinds = _best_packing(options, frames, seed)
    out = [_placed(p, fp, scale, opts[pl[1]].angle, pl[0], pl[2], pl[3])
           for p, fp, opts, pl in zip(patches, prints, options, placement, strict=True)]
    first = frames[0]
    return Net(pages=[(frames[k].width, frames[k].height) for k in kinds], pieces=out,
               margin_mm=float(first.margin), size_mm=float(size_mm), paper=first.paper,
               paper_size_mm=(first.width, first.height), header_mm=HEADER_MM, footer_mm=FOOTER_MM)


def _fit_to_pages(todo: list[Piece], prints: list[Footprint], scale: float, frames: list[PageFrame],
                  model_extent: float, size_mm: float, seed: int) -> tuple[list[Piece], list[Footprint]]:
    """Each unit as it is when one of its orientations fits a sheet, else its page-split patches; names
    renumbered `<piece>.1..n` per piece that has several patches."""
    sizes = [f.usable_size for f in frames]
    fits = [bool(_orientations(p, fp, scale, frames, raster=False)) for p, fp in zip(todo, prints, strict=True)]
    if all(fits):
        return todo, prints
    limit, name, face = max_face_size([p for p, ok in zip(todo, fits, strict=True) if not ok],
                                      frames[0].paper, model_extent, frames[0].margin)
    if limit < size_mm:
        areas = ", ".join(f"{uw:g} x {uh:g} mm" for uw, uh in sizes)
        raise UnfoldError(f"face {face} of piece {name!r} does not fit the printable area of {frames[0].paper} "
                          f"({areas}) at size {size_mm:g} mm; the largest size at which every face fits is "
                          f"{limit:.1f} mm", source="layout")
    from nestcraft.tasks.unfold.pagefit import FaceTooBigError, split_to_fit  # only when a patch is too big

    usable = max(sizes, key=lambda s: s[0] * s[1])
    out: list[tuple[Piece, Footprint]] = []
    for unit, fp, ok in zip(todo, prints, fits, strict=True):
        if ok:
            out.append((unit, fp))
            continue
        try:
            parts = split_to_fit(unit, scale, usable, seed=seed)
        except FaceTooBigError as exc:
            raise UnfoldError(f"{exc.problem}; the largest size at which it fits with its tabs is "
                              f"{_floor_size(exc.max_scale * model_extent):.1f} mm", source=exc.source) from None
        for part in parts:
            part = dataclasses.replace(part, split="page", base=unit.base, patch=0, split_from=unit.name)
            pfp = footprint(part, sizes)
            if not _orientations(part, pfp, scale, frames, raster=False):
                raise UnfoldError(f"split_to_fit gave patch {part.name!r} of {unit.name!r} that does not fit "
                                  f"{frames[0].paper} at size {size_mm:g} mm", source="layout")
            out.append((part, pfp))
    out = _unique_new_labels(todo, out)
    counts: dict[str, int] = {}
    for p, _ in out:
        counts[p.base] = counts.get(p.base, 0) + 1
    seen: dict[str, int] = {}
    renamed = []
    for p, fp in out:
        if counts[p.base] > 1:
            seen[p.base] = seen.get(p.base, 0) + 1
            p = dataclasses.replace(p, name=f"{p.base}.{seen[p.base]}", patch=seen[p.base])
        renamed.append((p, fp))
    return [p for p, _ in renamed], [fp for _, fp in renamed]


def _labels(p: Piece) -> set[str]:
    return {str(t.label) for t in p.tabs} | {str(x) for x in p.edge_labels.values()}


def _unique_new_labels(todo: list[Piece], out: list[tuple[Piece, Footprint]]) -> list[tuple[Piece, Footprint]]:
    """Renumber the labels of new cut edges of page splits of the unfolder's patches after every number the
    piece uses: `split_to_fit` sees one patch, so its new numbers may repeat another patch's."""
    by_base: dict[str, list[Piece]] = {}
    for u in todo:
        by_base.setdefault(u.base, []).append(u)
    old = {u.name: _labels(u) for u in todo}
    nxt = {base: 1 + max([int(m[1]) for u in us for lab in _labels(u) if (m := LABEL_NUMBER.match(lab))],
                         default=0) for base, us in by_base.items()}
    renamed = {}
    result = []
    for p, fp in out:
        if p.split != "page" or len(by_base[p.base]) == 1:
            result.append((p, fp))
            continue
        mapping = renamed.setdefault(p.split_from, {})
        for lab in sorted(_labels(p) - old[p.split_from], key=_label_key):
            if lab not in mapping:
                m = LABEL_NUMBER.match(lab)
                mapping[lab] = f"{m[0][:-len(m[1])] if m else ''}{nxt[p.base]}"
                nxt[p.base] += 1
        p = dataclasses.replace(
            p, tabs=[dataclasses.replace(t, label=mapping.get(str(t.label), t.label)) for t in p.tabs],
            edge_labels={e: mapping.get(str(lab), lab) for e, lab in p.edge_labels.items()})
        result.append((p, fp))
    return result


def _label_key(label: str) -> tuple:
    m = LABEL_NUMBER.match(label)
    return (int(m[1]) if m else -1, label)


def _orientations(piece: Piece, fp: Footprint, scale: float, frames: list[PageFrame],
                  raster: bool = True) -> list[Orientation]:
    """The candidate orientations of a piece that fit the usable area of a sheet, portrait or landscape,
    rasterised for packing (`raster=False`: only whether any fits, as a list of None)."""
    sizes = [f.usable_size for f in frames]
    ext = _extents(fp.points, fp.angles) * scale
    shape = None
    seen, out = set(), []
    for a, (w, h) in zip(fp.angles, ext, strict=True):
        key = round(float(np.mod(a, 2 * np.pi)), 9)
        fits = any(w <= uw + 1e-9 * max(uw, uh) and h <= uh + 1e-9 * max(uw, uh) for uw, uh in sizes)
        if fits and key not in seen:
            seen.add(key)
            if not raster:
                return [None]
            if shape is None:
                f2, tabs = y_down(piece)
                shape = outline([t * scale for t in f2] + [t * scale for t in tabs])
            out.append(orientation(shape, float(a), GAP_MM))
    return out


def _best_packing(options: list[list[Orientation]], frames: list[PageFrame], seed: int):
    """((page, orientation index, x, y) per patch, frame index per page) from the ordering and sheet
    orientation preference that need the fewest sheets."""
    area = np.array([max(o.w * o.h for o in opts) for opts in options])
    tall = np.array([min(o.h for o in opts) for opts in options])
    idx = np.arange(len(options))
    orders = [np.lexsort((idx, -key)) for key in (area, tall)]
    rng = np.random.default_rng(seed)
    orders += [rng.permutation(len(options)) for _ in range(SHUFFLES)]
    usable = [f.usable for f in frames]
    best, best_key = None, None
    masks: dict = {}  # the orientations' spectra, shared by every ordering
    for prefer in range(len(frames)):
        for order in orders:  # an ordering stops once it cannot beat the best so far (pack's `beat`)
            packed = pack(options, usable, GAP_MM, [int(i) for i in order], prefer, masks, beat=best_key)
            if packed is None:
                continue
            key = packing_key(*packed, options)
            if best_key is None or key < best_key:
                best, best_key = packed, key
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


def area_used(net: Net) -> float:
    """Share of the sheets' printable area covered by patches: sum of patch areas (faces and tabs united)
    over the sum of the sheets' usable areas (the page itself when the net records no usable area)."""
    if not net.pages:
        return 0.0
    covered = sum(outline([np.asarray(t, float) for t in p.faces_2d] + [np.asarray(t.polygon, float)
                                                                        for t in p.tabs]).area
                  for p in net.pieces)
    total = 0.0
    for k, (w, h) in enumerate(net.pages):
        box = net.usable(k) or (0.0, 0.0, w, h)
        total += (box[2] - box[0]) * (box[3] - box[1])
    return float(covered / total)


# -- Prefect task ---------------------------------------------------------------------------------------------
@step_task("layout", version="2")
def layout_pieces(unfold_refs: list[str], paper: str, size_mm: float | None, model_extent: float, seed: int,
                  store_url: str, allow_open: bool = False, margin_mm: float = DEFAULT_MARGIN_MM) -> dict:
    """Lay the unfolded pieces out on sheets at real size (split where a page is too small), verify the net
    independently, store it; reports sheets, patches and the share of the printable area used."""
    logger = run_logger()
    store = Store(store_url)
    pieces = [p for ref in unfold_refs for p in net_from_dataset(store.get(ref)).pieces]
    net = layout(pieces, paper, size_mm, model_extent, margin_mm=margin_mm, seed=seed)
    problems = check_net(net, allow_open=allow_open)
    if problems:
        raise UnfoldError(f"the laid-out net fails its checks: {problems[0]} (and {len(problems) - 1} more)",
                          ", ".join(p.name for p in pieces))
    ref, created = store.put("net", net_to_dataset(net))
    used = area_used(net)
    n_pieces = len({p.base for p in net.pieces})
    landscape = sum(w > h for w, h in net.pages)
    logger.info("%d pieces in %d patches on %d %s sheets (%d landscape) at %.1f mm, %.0f %% of the printable "
                "area used", n_pieces, len(net.pieces), len(net.pages), net.paper, landscape, net.size_mm,
                100 * used)
    return {"ref": ref, "created": [ref] if created else [], "pages": len(net.pages), "sheets": len(net.pages),
            "patches": len(net.pieces), "area_used": used, "size_mm": net.size_mm,
            "piece_patches": dict(Counter(p.base for p in net.pieces)),  # patches per piece, after page splits
            "cut_edges": cut_edge_count(net),
            "min_edge_mm": float(min(edge_lengths(p.vertices_3d, p.faces_3d).min() for p in net.pieces))}


def cut_edge_count(net) -> int:
    """Cut edges of the printed net: the unfolder's and those of page splits, each once (the patches of one
    piece share its vertex numbering, and a split edge is a cut of both of its patches)."""
    return len({(p.base, *sorted((int(a), int(b)))) for p in net.pieces for a, b in np.asarray(p.cuts)})
