"""The sheet plans of a laid-out net as one stored artifact, planned once for the PDF, the SVG sheets and the
filter previews.

A plan (`sheet.SheetPlan`: every line by kind and every placed label of a page) depends on the net alone, and
placing its labels is most of the cost of drawing a sheet (1.5 CPU s for Colin27's three sheets). The PDF, the
SVG sheets and the filter previews each planned the same pages again; now the `plan` step plans them once,
beside the texture projection (which the PDF waits for anyway), and recolouring or re-texturing re-runs only
what draws, not the plans. The artifact is exact: arrays as written, label figures as JSON numbers (Python
floats, which JSON gives back bit for bit), so a stored plan draws the same bytes as a fresh one.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import numpy as np
import xarray as xr

from nestcraft.caching import step_task
from nestcraft.net import net_from_dataset
from nestcraft.store import Store
from nestcraft.tasks.print.codes import PieceCode
from nestcraft.tasks.print.labels import Label
from nestcraft.tasks.print.sheet import SheetPlan, sheet_plans
from nestcraft.workers import run_logger

SEGMENTS = ("cut", "mountain", "valley", "flat")


def plans_dataset(plans: Sequence[SheetPlan]) -> xr.Dataset:
    """The plans as one dataset: faces, tab outlines and segments of all pages concatenated (with counts per
    page), the rest (pages, sizes, names, labels, piece codes) as JSON attributes."""
    faces = [a for p in plans for _, a in p.faces]
    tabs = [t for p in plans for t in p.tabs]
    data = {
        "faces": (("face", "corner", "xy"), _stack(faces, (0, 3, 2))),
        "tab_points": (("tab_point", "xy"), _stack(tabs, (0, 2))),
        "tab_lengths": (("tab",), np.array([len(t) for t in tabs], np.int64)),
    }
    for kind in SEGMENTS:
        data[kind] = ((f"{kind}_segment", "end", "xy"), _stack([getattr(p, kind) for p in plans], (0, 2, 2)))
    pages = [{
        "page": p.page, "width": p.width, "height": p.height, "piece_names": list(p.piece_names),
        "face_pieces": [k for k, _ in p.faces], "face_counts": [len(a) for _, a in p.faces], "tabs": len(p.tabs),
        "segments": {kind: len(getattr(p, kind)) for kind in SEGMENTS},
        "names": [_label_record(lab) for lab in p.names], "numbers": [_label_record(lab) for lab in p.numbers],
        "small": p.small, "unfit": p.unfit,
    } for p in plans]
    codes = next((p.codes for p in plans if p.codes is not None), None)
    attrs = {"pages": json.dumps(pages), "codes": json.dumps(
        None if codes is None else {k: [c.name, c.piece, c.level, c.code, c.patch, c.patches]
                                    for k, c in codes.items()})}
    return xr.Dataset(data, attrs=attrs)


def plans_from_dataset(ds: xr.Dataset) -> list[SheetPlan]:
    """`plans_dataset`'s plans back, equal field for field (one piece-code table shared by all pages, as
    `sheet_plans` shares it)."""
    pages = json.loads(ds.attrs["pages"])
    stored_codes = json.loads(ds.attrs["codes"])
    codes = None if stored_codes is None else {k: PieceCode(*v) for k, v in stored_codes.items()}
    faces = ds["faces"].values.astype(np.float64)
    tab_points = ds["tab_points"].values.astype(np.float64)
    tab_ends = np.cumsum(ds["tab_lengths"].values.astype(np.int64))
    segments = {kind: ds[kind].values.astype(np.float64) for kind in SEGMENTS}
    at = {"face": 0, "tab": 0, **{kind: 0 for kind in SEGMENTS}}
    out = []
    for page in pages:
        page_faces = []
        for k, n in zip(page["face_pieces"], page["face_counts"], strict=True):
            page_faces.append((int(k), faces[at["face"]:at["face"] + n]))
            at["face"] += n
        tabs = []
        for t in range(at["tab"], at["tab"] + page["tabs"]):
            tabs.append(tab_points[(tab_ends[t - 1] if t else 0):tab_ends[t]])
        at["tab"] += page["tabs"]
        lines = {}
        for kind in SEGMENTS:
            n = page["segments"][kind]
            lines[kind] = segments[kind][at[kind]:at[kind] + n]
            at[kind] += n
        out.append(SheetPlan(
            page=page["page"], width=page["width"], height=page["height"], piece_names=tuple(page["piece_names"]),
            faces=tuple(page_faces), tabs=tuple(tabs), **lines,
            names=tuple(_label(r) for r in page["names"]), numbers=tuple(_label(r) for r in page["numbers"]),
            small=page["small"], unfit=page["unfit"], codes=codes))
    return out


def _stack(arrays: Sequence[np.ndarray], empty: tuple[int, ...]) -> np.ndarray:
    arrays = [np.asarray(a, np.float64).reshape(-1, *empty[1:]) for a in arrays]
    return np.concatenate(arrays) if arrays else np.zeros(empty)


def _label_record(lab: Label) -> list:
    leader = None if lab.leader is None else [[float(x), float(y)] for x, y in lab.leader]
    return [lab.text, float(lab.x), float(lab.y), float(lab.angle_deg), float(lab.size_pt), bool(lab.bold), leader]


def _label(record: list) -> Label:
    text, x, y, angle, size, bold, leader = record
    return Label(text, x, y, angle, size, bold, None if leader is None else tuple(tuple(p) for p in leader))


def load_plans(store: Store, plans_ref: str | None) -> list[SheetPlan] | None:
    """The stored plans of `plans_ref` (None: none given, the caller plans itself)."""
    return None if plans_ref is None else plans_from_dataset(store.get(plans_ref))


# -- Prefect task ---------------------------------------------------------------------------------------------
@step_task("plan", version="1")
def plan_sheets(net_ref: str, store_url: str) -> dict:
    """Plan every sheet of a laid-out net once (lines and placed labels) and store the plans: the PDF, the SVG
    sheets and the filter previews draw from them."""
    store = Store(store_url)
    plans = sheet_plans(net_from_dataset(store.get(net_ref)))
    ref, created = store.put("plan", plans_dataset(plans))
    run_logger().info("planned %d sheets: %d labels", len(plans), sum(len(p.numbers) + len(p.names) for p in plans))
    return {"ref": ref, "created": [ref] if created else [], "sheets": len(plans)}
