"""The faster packing (tasks/print/packing.py) against the former one it replaces: orientations tried lowest
first with the taller ones skipped, page spectra made when next needed, and orderings that stop once they cannot
beat the best so far give the same placements, to the bit."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from scipy.fft import irfft2, next_fast_len, rfft2

from nestcraft.tasks.print import layout as layout_mod
from nestcraft.tasks.print.packing import CELL_MM, Orientation, orientation, pack, packing_key, pad_cells


def _former_best_spot(occupied, spectrum, options, uw: float, uh: float):
    """The former `_best_spot`: every orientation correlated, in index order."""
    best = None
    eps = 1e-9 * max(uw, uh)
    for k, o in enumerate(options):
        r_max = int(np.floor((uh - o.h + eps) / CELL_MM))
        c_max = int(np.floor((uw - o.w + eps) / CELL_MM))
        if r_max < 0 or c_max < 0:
            continue
        if spectrum is None:
            free = np.ones((r_max + 1, c_max + 1), bool)
        else:
            mask = np.conj(rfft2(o.mask.astype(np.float32), s=occupied.shape))
            free = irfft2(spectrum * mask, s=occupied.shape)[:r_max + 1, :c_max + 1] < 0.5
        mh, mw = o.mask.shape
        for j in np.flatnonzero(free):
            r, c = divmod(int(j), free.shape[1])
            if not (occupied[r:r + mh, c:c + mw] & o.mask).any():
                cand = (float(r * CELL_MM + o.h), k, r, c)
                if best is None or (cand[0], cand[3]) < (best[0], best[3]):
                    best = cand
                break
    return best


def _former_pack(options, usables, gap_mm: float, order: list[int], prefer: int = 0):
    """The former `pack`: each page's spectrum after every placement, no early stop."""
    pad = pad_cells(gap_mm)
    grids = [(next_fast_len(int(np.ceil((y1 - y0) / CELL_MM)) + 2 * pad + 4, real=True),
              next_fast_len(int(np.ceil((x1 - x0) / CELL_MM)) + 2 * pad + 4, real=True)) for x0, y0, x1, y1 in usables]
    pages, kinds, spectra, free_cells = [], [], [], []
    out: list = [None] * len(options)
    for i in order:
        spot, page = None, 0
        need = min(int(o.mask.sum()) for o in options[i])
        for page in range(len(pages)):
            if free_cells[page] < need:
                continue
            u = usables[kinds[page]]
            spot = _former_best_spot(pages[page], spectra[page], options[i], u[2] - u[0], u[3] - u[1])
            if spot is not None:
                break
        if spot is None:
            for kind in [prefer] + [k for k in range(len(usables)) if k != prefer]:
                u = usables[kind]
                spot = _former_best_spot(np.zeros(grids[kind], bool), None, options[i], u[2] - u[0], u[3] - u[1])
                if spot is not None:
                    break
            pages.append(np.zeros(grids[kind], bool))
            kinds.append(kind)
            spectra.append(None)
            free_cells.append(grids[kind][0] * grids[kind][1])
            page = len(pages) - 1
        _, k, r, c = spot
        o = options[i][k]
        pages[page][r:r + o.mask.shape[0], c:c + o.mask.shape[1]] |= o.mask
        free_cells[page] = int(pages[page].size - pages[page].sum())
        spectra[page] = rfft2(pages[page].astype(np.float32))
        x0, y0 = usables[kinds[page]][:2]
        out[i] = (page, k, x0 + c * CELL_MM, y0 + r * CELL_MM)
    return out, kinds


def _pieces(seed: int, n: int) -> list[list[Orientation]]:
    """n random outlines (convex and not, 15-110 mm), each in 4 to 8 orientations (right-angle turns among them,
    so that equally tall ones tie)."""
    rng = np.random.default_rng(seed)
    out = []
    for size in rng.uniform(15.0, 110.0, n):
        pts = rng.uniform(0.0, size, (int(rng.integers(3, 7)), 2))
        shape = shapely.Polygon(pts).convex_hull if rng.random() < 0.5 else shapely.MultiPoint(pts).buffer(size / 6)
        a0 = float(rng.uniform(0.0, np.pi))
        angles = [a0 + q * np.pi / 2 for q in range(4)] + [float(a) for a in rng.uniform(0.0, 2 * np.pi,
                                                                                        int(rng.integers(0, 5)))]
        out.append([orientation(shape, a, 3.0) for a in angles])
    return out


USABLES = [(10.0, 22.0, 200.0, 275.0), (10.0, 22.0, 287.0, 188.0)]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_pack_places_as_the_former_pack(seed):
    options = _pieces(seed, 12)
    rng = np.random.default_rng(50 + seed)
    masks: dict = {}
    for prefer in (0, 1):
        for order in (list(range(12)), [int(i) for i in rng.permutation(12)]):
            assert pack(options, USABLES, 3.0, order, prefer, masks) == _former_pack(options, USABLES, 3.0, order,
                                                                                    prefer)


@pytest.mark.parametrize("seed", [0, 1])
def test_an_ordering_stops_only_when_it_cannot_beat(seed):
    """With `beat`, pack gives the full packing when its key is less, None when it is not: every ordering, against
    the keys of the others (so both answers occur)."""
    options = _pieces(10 + seed, 11)
    rng = np.random.default_rng(seed)
    orders = [[int(i) for i in rng.permutation(11)] for _ in range(6)]
    full = [(pack(options, USABLES, 3.0, order, prefer), order, prefer) for order in orders for prefer in (0, 1)]
    keys = [packing_key(*packed, options) for packed, _, _ in full]
    answers = set()
    for packed, order, prefer in full:
        key = packing_key(*packed, options)
        for beat in keys:
            got = pack(options, USABLES, 3.0, order, prefer, beat=beat)
            assert got == (packed if key < beat else None)
            answers.add(got is None)
    assert answers == {True, False}


def test_best_packing_is_the_best_of_all_orderings():
    """_best_packing with early stops picks what the former loop over every full packing picked."""
    options = _pieces(7, 10)
    frames = layout_mod.frames_of("A4")
    got = layout_mod._best_packing(options, frames, seed=3)
    area = np.array([max(o.w * o.h for o in opts) for opts in options])
    tall = np.array([min(o.h for o in opts) for opts in options])
    idx = np.arange(len(options))
    orders = [np.lexsort((idx, -key)) for key in (area, tall)]
    rng = np.random.default_rng(3)
    orders += [rng.permutation(len(options)) for _ in range(layout_mod.SHUFFLES)]
    best, best_key = None, None
    for prefer in range(len(frames)):
        for order in orders:
            packed = _former_pack(options, [f.usable for f in frames], layout_mod.GAP_MM, [int(i) for i in order],
                                  prefer)
            key = packing_key(*packed, options)
            if best_key is None or key < best_key:
                best, best_key = packed, key
    assert got == best
