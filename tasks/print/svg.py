"""One SVG per layout page for cutting plotters: mm units, a viewBox in mm, one layer (`<g id>`) per tool.

Layers: `cut` (outline, solid), `mountain` and `valley` (as seen from the front, i.e. the outside:
plotters score the printed side), `flat` (folds under TOL.flat_fold_deg, usually left out), `labels`
(edge and tab numbers, piece names) and `marks` (registration crosshairs). Coordinates are written with
fixed precision, so the same net gives the same text.

With projected texture images (tasks/print/textures.py) a page also gets a `textures` layer under all the
others (an Inkscape layer: `inkscape:groupmode="layer"`): one `<image>` per textured piece, its pixels as
base64 PNG at their page position, clipped to the patch outline grown by the bleed (even-odd `clipPath`,
the PDF's clip). Without images the document is exactly the untextured one.
"""

from __future__ import annotations

import base64
from collections.abc import Mapping, Sequence
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from nestcraft.errors import UnfoldError
from nestcraft.net import Net
from nestcraft.tasks.print.layout import MARK_ARM_MM, MARK_R_MM, PAPER_MM, PageFrame
from nestcraft.tasks.print.sheet import PT_MM, Label, SheetPlan, polylines, sheet_plan, sheet_plans
from nestcraft.tasks.print.textures import PieceImage, clip_rings, png_bytes

INKSCAPE_NS = "http://www.inkscape.org/namespaces/inkscape"
XLINK_NS = "http://www.w3.org/1999/xlink"

LAYER_STYLE = {
    "cut": 'stroke="#000000" stroke-width="0.25"',
    "mountain": 'stroke="#c01a1a" stroke-width="0.25" stroke-dasharray="2.4 0.8 0.3 0.8"',
    "valley": 'stroke="#0d40bf" stroke-width="0.25" stroke-dasharray="2 1.2"',
    "flat": 'stroke="#cccccc" stroke-width="0.1"',
}


def _f(v: float) -> str:
    s = f"{float(v):.3f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _path(segments: np.ndarray) -> str:
    """One path of the chained segments: an `M x y L x y ...` run per polyline."""
    if len(segments) == 0:
        return ""
    runs = ["M" + "L".join(f"{_f(x)} {_f(y)}" for x, y in line) for line in polylines(segments)]
    return f'<path d="{" ".join(runs)}"/>'


def _text(label: Label) -> str:
    """A `<text>` whose ink box is centred on the label's centre (baseline origin, rotated about it)."""
    size_mm = label.size_pt * PT_MM
    x, y = label.origin()
    rot = f' transform="rotate({_f(-label.angle_deg)} {_f(x)} {_f(y)})"' if label.angle_deg else ""
    weight = ' font-weight="bold"' if label.bold else ""
    return f'<text x="{_f(x)}" y="{_f(y)}" font-size="{_f(size_mm)}"{weight}{rot}>{escape(label.text)}</text>'



def _textures_layer(plan: SheetPlan, images: Mapping[str, PieceImage]) -> list[str]:
    """`<defs>` with one clip path per textured piece on the page and the `textures` layer of their images."""
    clips, pictures = [], []
    for name, (k, tris) in zip(plan.piece_names, plan.faces, strict=True):
        image = images.get(name)
        if image is None:
            continue
        rings = " ".join("M" + "L".join(f"{_f(x)} {_f(y)}" for x, y in ring) + "Z"
                         for ring in clip_rings(tris, image.bleed_mm))
        clip_id = f"texture-clip-{k}"
        clips.append(f'<clipPath id="{clip_id}" clipPathUnits="userSpaceOnUse">'
                     f'<path d="{rings}" clip-rule="evenodd"/></clipPath>')
        H, W = image.rgb.shape[:2]
        data = base64.b64encode(png_bytes(image.rgb)).decode("ascii")
        pictures.append(f'<image id="texture-{k}" x="{_f(image.x0)}" y="{_f(image.y0)}" width="{_f(W * image.px)}" '
                        f'height="{_f(H * image.px)}" preserveAspectRatio="none" clip-path="url(#{clip_id})" '
                        f'inkscape:label={quoteattr(name)} xlink:href="data:image/png;base64,{data}"/>')
    if not pictures:
        return []
    return (["<defs>" + "".join(clips) + "</defs>",
             '<g id="textures" inkscape:groupmode="layer" inkscape:label="textures">']
            + pictures + ["</g>"])


def sheet_svg(net: Net, page: int, margin_mm: float | None = None,
              images: Mapping[str, PieceImage] | None = None, plan: SheetPlan | None = None) -> str:
    """The SVG document of layout page `page` (front frame, not mirrored).

    images : optional piece name -> projected texture image: a `textures` layer under the line layers.
    plan : the page's `sheet_plan`, when already made (`sheet_svgs` plans all pages at once).
    """
    if not 0 <= page < len(net.pages):
        raise UnfoldError(f"page {page} does not exist ({len(net.pages)} pages)", source="sheet_svg")
    plan = plan if plan is not None else sheet_plan(net, page)
    w, h = plan.width, plan.height
    paper = next((k for k, v in PAPER_MM.items() if np.allclose(v, (w, h))), "custom")
    marks = PageFrame(paper, w, h, float(net.margin_mm if margin_mm is None else margin_mm)).registration_marks()
    textures = _textures_layer(plan, images or {})
    ns = f' xmlns:inkscape="{INKSCAPE_NS}" xmlns:xlink="{XLINK_NS}"' if textures else ""
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg"{ns} width="{_f(w)}mm" height="{_f(h)}mm" '
        f'viewBox="0 0 {_f(w)} {_f(h)}">',
        f"<title>{escape(f'sheet {page + 1}: ' + ', '.join(plan.piece_names))}</title>",
    ] + textures
    for layer in ("cut", "mountain", "valley", "flat"):
        lines.append(f'<g id="{layer}" fill="none" stroke-linecap="round" {LAYER_STYLE[layer]}>'
                     f"{_path(getattr(plan, layer))}</g>")
    lines.append(f'<g id="labels" font-family={quoteattr("DejaVu Sans")} fill="#000000">')
    lines += [_text(lab) for lab in plan.numbers]
    lines += [_text(lab) for lab in plan.names]
    lines.append("</g>")
    if len(plan.leaders):
        lines.append(f'<g id="leaders" fill="none" stroke="#404040" stroke-width="0.15">{_path(plan.leaders)}</g>')
    cross = [f'<circle cx="{_f(x)}" cy="{_f(y)}" r="{_f(MARK_R_MM)}"/>'
             f'<path d="M{_f(x - MARK_ARM_MM)} {_f(y)}H{_f(x + MARK_ARM_MM)}M{_f(x)} {_f(y - MARK_ARM_MM)}'
             f'V{_f(y + MARK_ARM_MM)}"/>' for x, y in marks]
    lines.append('<g id="marks" fill="none" stroke="#000000" stroke-width="0.2">' + "".join(cross) + "</g>")
    lines.append("</svg>")
    return "\n".join(lines) + "\n"


def write_svgs(net: Net, directory: str | Path, stem: str = "sheet", margin_mm: float | None = None,
               images: Mapping[str, PieceImage] | None = None) -> list[Path]:
    """Write `<stem>-<n>.svg` (n from 1) per layout page into `directory`; returns the paths.

    images : optional piece name -> projected texture image (`textures.load_images(store, texture_refs)`).
    """
    out_dir = Path(directory)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for page, text in enumerate(sheet_svgs(net, margin_mm, images)):
        path = out_dir / f"{stem}-{page + 1}.svg"
        path.write_text(text, encoding="utf-8")
        paths.append(path)
    return paths


def sheet_svgs(net: Net, margin_mm: float | None = None, images: Mapping[str, PieceImage] | None = None,
               plans: Sequence[SheetPlan] | None = None) -> list[str]:
    """`sheet_svg` of every page, the pages planned together (`sheet_plans`: the net rounded as saved, its
    codes and split groups found once, not once per page), or drawn from the given `plans` (stored ones)."""
    plans = sheet_plans(net) if plans is None else plans
    return [sheet_svg(net, page, margin_mm, images, plan) for page, plan in enumerate(plans)]
