"""The unfolded net: the hand-off between unfolding, layout, PDF/SVG and the `nestcraft-net/2` JSON export.

All lengths are millimetres at print scale. A piece is one closed papermesh; its patch is laid flat
in the frame of the page it sits on (origin top-left, y down, as in the PDF). A piece that does not
unfold into one patch, or whose patch does not fit a page, is given as several `Piece` objects, its
patches, named `<piece>.1` .. `<piece>.<n>`, each saying which piece it belongs to (`base`), its index
(`patch`) and why the piece was split (`split`: "unfold", the unfolder found no single overlap-free
patch; "page", the patch did not fit the printable area, `split_from` names the unit it was cut from).

Format `nestcraft-net/2` (written) and `nestcraft-net/1` (still read):

- `/2` groups patches under their piece: `pieces: [{name, patches: [{name, patch, split, split_from, page,
  vertices_3d, faces_3d, faces_2d, cuts, tabs, folds, edge_labels}]}]`; a piece that is one patch has one
  entry with `patch: 1, split: null`. `edge_labels` lists `[a, b, label]` per cut edge (the number printed
  on both sides). The sheet is recorded: `paper: {name, size_mm, margin_mm, header_mm, footer_mm}` (null
  before layout) and, per page, `size_mm` (this sheet's orientation: portrait or landscape) and
  `usable_mm` (x0, y0, x1, y1, the area patches must stay in).
- Migration from `/1`: `/1` has a flat `pieces` list of patches (fields as in a `/2` patch, without
  `patch`, `split`, `split_from`, `edge_labels`) and no `paper`. `from_json` reads it as `/2`: a patch named
  `<piece>.<k>` whose siblings share its `vertices_3d` becomes patch k of a piece split by the unfolder
  ("unfold"); `edge_labels` are taken from the tabs; the usable area is unknown (checks use the page).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

FORMAT = "nestcraft-net/2"
FORMAT_V1 = "nestcraft-net/1"
SPLIT_REASONS = ("unfold", "page")
# Numbers are written to 1e-9 mm: at 1e-6 mm, the short (0.1-1 mm) edges of a saved net differed from their 3D
# faces by up to 1.7e-6 relative (a strict congruence check failed 6 of 36 benchmark nets); doubles hold ~1e-13 mm.
DECIMALS = 9
_PATCH_NAME = re.compile(r"^(?P<base>.+)\.(?P<k>[1-9][0-9]*)$")  # `<piece>.<k>`: patch k of a split piece


@dataclass
class Tab:
    """One glue tab on a cut edge: `edge` is the mesh edge as a vertex pair, `polygon` its outline in 2D."""

    edge: tuple[int, int]
    polygon: np.ndarray  # (P, 2) float64, page frame, mm
    label: str


@dataclass
class Fold:
    """One uncut edge: mountain or valley from the sign of the dihedral angle."""

    edge: tuple[int, int]
    kind: str  # "mountain" | "valley"
    angle_deg: float  # fold angle, 0 = flat


@dataclass
class Piece:
    """One connected patch of a piece (a closed papermesh): the whole piece, or one patch of a split piece.

    `base` is the piece's name ("" = derive: the name, or `<piece>` of a `<piece>.<k>` patch when `split`
    is set), `patch` its index 1..n (0 = derive), `split` None | "unfold" | "page", `split_from` the unit
    a "page" patch was cut from (the piece, or the unfolder's patch as it was named).
    """

    name: str
    page: int
    vertices_3d: np.ndarray  # (V, 3) float64, mm
    faces_3d: np.ndarray  # (F, 3) int64
    faces_2d: np.ndarray  # (F, 3, 2) float64, same face and corner order as faces_3d, page frame
    cuts: np.ndarray  # (C, 2) int64, vertex pairs
    tabs: list[Tab] = field(default_factory=list)
    folds: list[Fold] = field(default_factory=list)
    edge_labels: dict[tuple[int, int], str] = field(default_factory=dict)  # cut edge (sorted pair) -> label
    split: str | None = None
    base: str = ""
    patch: int = 0
    split_from: str = ""

    def __post_init__(self) -> None:
        m = _PATCH_NAME.match(self.name) if self.split else None
        if not self.base:
            self.base = m["base"] if m else self.name
        if not self.patch:
            self.patch = int(m["k"]) if m else 1


@dataclass
class Net:
    """All pieces of a model and the pages they are laid out on."""

    pages: list[tuple[float, float]]  # (width_mm, height_mm) per page, in that sheet's orientation
    pieces: list[Piece]
    margin_mm: float = 10.0  # page margin the layout used (header, footer and crosshairs sit in it)
    size_mm: float | None = None  # the assembled model's largest dimension, when laid out
    paper: str | None = None  # paper name as laid out ("A4", "250x350"), None before layout
    paper_size_mm: tuple[float, float] | None = None  # the paper's (width, height) as named (portrait for names)
    header_mm: float | None = None  # bands inside the margin kept free of patches (None: unknown, /1)
    footer_mm: float | None = None

    def usable(self, page: int) -> tuple[float, float, float, float] | None:
        """(x0, y0, x1, y1) of the area patches must stay in on `page`, or None when not recorded."""
        if self.header_mm is None or self.footer_mm is None:
            return None
        w, h = self.pages[page]
        m = self.margin_mm
        return m, m + self.header_mm, w - m, h - m - self.footer_mm

    def usable_sizes(self) -> list[tuple[float, float]]:
        """(w, h) of the printable area of the paper, portrait then landscape; [] when not recorded."""
        if self.paper_size_mm is None or self.header_mm is None or self.footer_mm is None:
            return []
        m, bands = self.margin_mm, self.header_mm + self.footer_mm
        return [(a - 2 * m, b - 2 * m - bands) for a, b in (self.paper_size_mm, self.paper_size_mm[::-1])]

    def to_json(self) -> dict:
        """The `nestcraft-net/2` document (plain JSON types); patches grouped under their piece."""
        groups: dict[str, list[Piece]] = {}
        for p in self.pieces:
            groups.setdefault(p.base, []).append(p)
        paper = None if self.paper is None else {
            "name": self.paper,
            "size_mm": None if self.paper_size_mm is None else [float(x) for x in self.paper_size_mm],
            "margin_mm": float(self.margin_mm), "header_mm": _num(self.header_mm),
            "footer_mm": _num(self.footer_mm)}
        return {
            "format": FORMAT,
            "units": "mm",
            "paper": paper,
            "pages": [{"size_mm": [float(w), float(h)], "usable_mm": _box(self.usable(k))}
                      for k, (w, h) in enumerate(self.pages)],
            "margin_mm": float(self.margin_mm),
            "model_size_mm": _num(self.size_mm),
            "pieces": [{"name": base, "patches": [_patch_json(p) for p in patches]}
                       for base, patches in groups.items()],
        }

    def save(self, path: str | Path) -> None:
        """Write the JSON export (deterministic: fixed key order, rounded to 1e-9 mm)."""
        Path(path).write_text(json.dumps(_rounded(self.to_json()), indent=1))

    @classmethod
    def from_json(cls, doc: dict) -> Net:
        """Read a `nestcraft-net/2` or `nestcraft-net/1` document (see the module docstring)."""
        fmt = doc.get("format")
        if fmt == FORMAT_V1:
            return _from_v1(doc)
        if fmt != FORMAT:
            raise ValueError(f"not a {FORMAT} (or {FORMAT_V1}) document (format={fmt!r})")
        pieces = [_patch_from_json(p, piece["name"]) for piece in doc["pieces"] for p in piece["patches"]]
        paper = doc.get("paper") or {}
        size = paper.get("size_mm")
        return cls(pages=[tuple(pg["size_mm"]) for pg in doc["pages"]], pieces=pieces,
                   margin_mm=float(doc.get("margin_mm", 10.0)), size_mm=doc.get("model_size_mm"),
                   paper=paper.get("name"), paper_size_mm=None if size is None else tuple(size),
                   header_mm=paper.get("header_mm"), footer_mm=paper.get("footer_mm"))

    @classmethod
    def load(cls, path: str | Path) -> Net:
        return cls.from_json(json.loads(Path(path).read_text()))

    def as_saved(self) -> Net:
        """This net as its JSON export reads back (every number rounded to 1e-9 mm; idempotent), so what is
        drawn from it is what anyone drawing from the saved `.net.json` gets, to the last label."""
        return Net.from_json(_rounded(self.to_json()))


def _num(x: float | None) -> float | None:
    return None if x is None else float(x)


def _box(box) -> list[float] | None:
    return None if box is None else [float(x) for x in box]


def _patch_json(p: Piece) -> dict:
    return {
        "name": p.name,
        "patch": int(p.patch),
        "split": p.split,
        "split_from": p.split_from or None,
        "page": int(p.page),
        "vertices_3d": np.asarray(p.vertices_3d, float).tolist(),
        "faces_3d": np.asarray(p.faces_3d, int).tolist(),
        "faces_2d": np.asarray(p.faces_2d, float).tolist(),
        "cuts": np.asarray(p.cuts, int).reshape(-1, 2).tolist(),
        "tabs": [{"edge": [int(t.edge[0]), int(t.edge[1])], "polygon": np.asarray(t.polygon, float).tolist(),
                  "label": t.label} for t in p.tabs],
        "folds": [{"edge": [int(f.edge[0]), int(f.edge[1])], "kind": f.kind, "angle_deg": float(f.angle_deg)}
                  for f in p.folds],
        "edge_labels": [[int(a), int(b), str(lab)] for (a, b), lab in sorted(p.edge_labels.items())],
    }


def _patch_from_json(p: dict, base: str, split: str | None = None) -> Piece:
    tabs = [Tab(tuple(t["edge"]), np.asarray(t["polygon"], float), t["label"]) for t in p["tabs"]]
    split = p.get("split", split)
    if split is not None and split not in SPLIT_REASONS:
        raise ValueError(f"patch {p['name']!r}: split={split!r}, expected one of {SPLIT_REASONS} or null")
    labels = p.get("edge_labels")
    return Piece(
        name=p["name"],
        page=p["page"],
        vertices_3d=np.asarray(p["vertices_3d"], float).reshape(-1, 3),
        faces_3d=np.asarray(p["faces_3d"], np.int64).reshape(-1, 3),
        faces_2d=np.asarray(p["faces_2d"], float).reshape(-1, 3, 2),
        cuts=np.asarray(p["cuts"], np.int64).reshape(-1, 2),
        tabs=tabs,
        folds=[Fold(tuple(f["edge"]), f["kind"], f["angle_deg"]) for f in p["folds"]],
        edge_labels=({(int(a), int(b)): str(lab) for a, b, lab in labels} if labels is not None
                     else {tuple(sorted(map(int, t.edge))): t.label for t in tabs}),
        split=split, base=base, patch=int(p.get("patch") or 0), split_from=p.get("split_from") or "",
    )


def _from_v1(doc: dict) -> Net:
    """A `nestcraft-net/1` document as a Net: `<piece>.<k>` patches sharing vertices are an unfold split."""
    raw = doc["pieces"]
    by_base: dict[str, list[dict]] = {}
    for p in raw:
        m = _PATCH_NAME.match(p["name"])
        if m:
            by_base.setdefault(m["base"], []).append(p)
    split_names = set()
    for group in by_base.values():
        ks = sorted(int(_PATCH_NAME.match(p["name"])["k"]) for p in group)
        if len(group) >= 2 and ks == list(range(1, len(group) + 1)) and all(
                p["vertices_3d"] == group[0]["vertices_3d"] for p in group):
            split_names |= {p["name"] for p in group}
    pieces = []
    for p in raw:
        if p["name"] in split_names:
            pieces.append(_patch_from_json(p, _PATCH_NAME.match(p["name"])["base"], "unfold"))
        else:
            pieces.append(_patch_from_json(p, p["name"]))
    return Net(pages=[tuple(pg["size_mm"]) for pg in doc["pages"]], pieces=pieces,
               margin_mm=float(doc.get("margin_mm", 10.0)), size_mm=doc.get("model_size_mm"))


def _rounded(obj):
    if isinstance(obj, float):
        return round(obj, DECIMALS) + 0.0
    if isinstance(obj, list):
        return [_rounded(x) for x in obj]
    if isinstance(obj, dict):
        return {k: _rounded(v) for k, v in obj.items()}
    return obj


# -- store form: one xarray Dataset per net, arrays per piece (no JSON blobs) ---------------------------------
FOLD_KINDS = ("mountain", "valley")


def net_to_dataset(net: Net):
    """The net as an xarray Dataset: variables `p<k>_<field>` per piece, ragged tabs padded with NaN."""
    import xarray as xr

    data, attrs = {}, {"format": FORMAT, "pages": [list(map(float, p)) for p in net.pages],
                       "margin_mm": float(net.margin_mm), "size_mm": net.size_mm, "paper": net.paper,
                       "paper_size_mm": None if net.paper_size_mm is None else [float(x) for x in net.paper_size_mm],
                       "header_mm": _num(net.header_mm), "footer_mm": _num(net.footer_mm), "pieces": []}
    for k, p in enumerate(net.pieces):
        pre = f"p{k}_"
        n_pts = max([len(t.polygon) for t in p.tabs], default=0)
        polys = np.full((len(p.tabs), n_pts, 2), np.nan)
        for i, t in enumerate(p.tabs):
            polys[i, : len(t.polygon)] = t.polygon
        data.update({
            pre + "vertices_3d": ((pre + "vertex", "xyz"), np.asarray(p.vertices_3d, np.float64)),
            pre + "faces_3d": ((pre + "face", "corner"), np.asarray(p.faces_3d, np.int64)),
            pre + "faces_2d": ((pre + "face", "corner", "uv"), np.asarray(p.faces_2d, np.float64)),
            pre + "cuts": ((pre + "cut", "pair"), np.asarray(p.cuts, np.int64).reshape(-1, 2)),
            pre + "tab_edges": ((pre + "tab", "pair"), np.array([t.edge for t in p.tabs], np.int64).reshape(-1, 2)),
            pre + "tab_polygons": ((pre + "tab", pre + "tab_point", "uv"), polys),
            pre + "fold_edges": ((pre + "fold", "pair"),
                                 np.array([f.edge for f in p.folds], np.int64).reshape(-1, 2)),
            pre + "fold_kind": ((pre + "fold",), np.array([FOLD_KINDS.index(f.kind) for f in p.folds], np.int8)),
            pre + "fold_angle": ((pre + "fold",), np.array([f.angle_deg for f in p.folds], np.float64)),
        })
        attrs["pieces"].append({"name": p.name, "page": int(p.page), "tab_labels": [t.label for t in p.tabs],
                                "base": p.base, "patch": int(p.patch), "split": p.split,
                                "split_from": p.split_from,
                                "edge_labels": [[int(a), int(b), str(lab)] for (a, b), lab
                                                in sorted(p.edge_labels.items())]})
    return xr.Dataset(data, attrs=attrs)


def net_from_dataset(ds) -> Net:
    """Inverse of `net_to_dataset`."""
    pieces = []
    for k, meta in enumerate(ds.attrs["pieces"]):
        pre = f"p{k}_"
        polys = ds[pre + "tab_polygons"].values
        tabs = [Tab(tuple(int(x) for x in e), poly[~np.isnan(poly).any(axis=1)], label)
                for e, poly, label in zip(ds[pre + "tab_edges"].values, polys, meta["tab_labels"], strict=True)]
        folds = [Fold(tuple(int(x) for x in e), FOLD_KINDS[int(kind)], float(a))
                 for e, kind, a in zip(ds[pre + "fold_edges"].values, ds[pre + "fold_kind"].values,
                                       ds[pre + "fold_angle"].values, strict=True)]
        labels = meta.get("edge_labels")
        pieces.append(Piece(name=meta["name"], page=int(meta["page"]),
                            vertices_3d=ds[pre + "vertices_3d"].values, faces_3d=ds[pre + "faces_3d"].values,
                            faces_2d=ds[pre + "faces_2d"].values, cuts=ds[pre + "cuts"].values,
                            tabs=tabs, folds=folds,
                            edge_labels=({(int(a), int(b)): str(lab) for a, b, lab in labels} if labels is not None
                                         else {tuple(sorted(map(int, t.edge))): t.label for t in tabs}),
                            split=meta.get("split"), base=meta.get("base", ""), patch=int(meta.get("patch", 0)),
                            split_from=meta.get("split_from", "")))
    a = ds.attrs
    return Net(pages=[tuple(p) for p in a["pages"]], pieces=pieces, margin_mm=float(a.get("margin_mm", 10.0)),
               size_mm=a.get("size_mm"), paper=a.get("paper"),
               paper_size_mm=None if a.get("paper_size_mm") is None else tuple(a["paper_size_mm"]),
               header_mm=a.get("header_mm"), footer_mm=a.get("footer_mm"))
