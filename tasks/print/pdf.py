"""The print-ready duplex PDF of a laid-out net (fpdf2, all vector).

Page order: two instruction pages (one sheet: how to print and build, then the legend and sheet index),
then for every layout page a FRONT (faces filled, cut lines, piece names) and a BACK mirrored for
long-edge duplex printing (x' = width - x on a portrait sheet, y' = height - y on a landscape one, which
the printer turns onto portrait paper) with the folds coded as seen from the back, the shaded glue
tabs and the numbers. On the back, i.e. the inside of the model, a fold that is a mountain from the
outside is a valley. Registration crosshairs sit at mirror-symmetric positions so both sides line up
when the sheet is held to the light. Same net, same bytes: fixed creation date, producer and file id.

With projected textures the legend page also lists the inks: per texture structure its ink (a swatch of
the ramp, nearest = strongest), the group it is printed on and the filter that reveals it (red shows cyan,
green magenta, blue yellow), and the instructions say how to look through the filters.
"""

from __future__ import annotations

import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from fpdf import FPDF
from fpdf.drawing import DeviceRGB, PaintedPath
from fpdf.enums import PathPaintRule

from nestcraft.caching import step_task
from nestcraft.errors import InputError, UnfoldError
from nestcraft.net import Net, net_from_dataset
from nestcraft.store import Store
from nestcraft.tasks.print.codes import PieceCode, piece_codes
from nestcraft.tasks.print.guide import draw_guide
from nestcraft.tasks.print.labels import BOLD_PATH, FONT_PATH, legibility_note
from nestcraft.tasks.print.layout import FOOTER_MM, HEADER_MM, MARK_ARM_MM, MARK_R_MM, PAPER_MM, PageFrame
from nestcraft.tasks.print.sheet import Label, SheetPlan, edge_label, mirrored, polylines, sheet_plans
from nestcraft.tasks.print.textures import PieceImage, draw_textures, load_images
from nestcraft.tasks.projection.colour import FILTER_OF_INK, INKS, MAX_INK
from nestcraft.workers import run_logger

FIXED_DATE = datetime(2000, 1, 1, tzinfo=UTC)
INK_STEP_MM = 6.5  # row height of the ink table at full size (10 pt text)
CODE_STEP_MM = 4.6  # row height of the table of piece codes (8.5 pt text, caps over 2 mm)
MIN_CODE_BLOCK_MM = 85.0  # a column block of that table is never narrower (names and sheets stay whole)
PALETTE = ((0.90, 0.94, 1.00), (1.00, 0.93, 0.86), (0.89, 0.97, 0.89), (1.00, 0.91, 0.95),
           (0.96, 0.96, 0.86), (0.91, 0.90, 1.00))  # light face tints, one per piece in turn
TAB_FRONT, TAB_BACK = 0.86, 0.74  # grey of the glue area (distinct from the light fold grey 0.8)
CUT = dict(width=0.25, color=(0.0, 0.0, 0.0), dash=None)
OUTLINE_BACK = dict(width=0.12, color=(0.6, 0.6, 0.6), dash=None)
VALLEY = dict(width=0.25, color=(0.05, 0.25, 0.75), dash=(2.0, 1.2))
MOUNTAIN = dict(width=0.25, color=(0.75, 0.1, 0.1), dash=(2.4, 0.8, 0.3, 0.8))
FLAT = dict(width=0.1, color=(0.8, 0.8, 0.8), dash=None)
LEADER = dict(width=0.15, color=(0.25, 0.25, 0.25), dash=None)  # from a moved number to its edge or tab
INK_NAMES = {"C": "cyan", "M": "magenta", "Y": "yellow"}


@dataclass(frozen=True)
class PdfInfo:
    """What was written: page count, (width, height) mm per page, layout sheets, instruction pages."""

    pages: int
    page_sizes: tuple[tuple[float, float], ...]
    sheets: int
    instruction_pages: int
    guide_pages: int = 0


def write_pdf(net: Net, path: str | Path, title: str, textures: Mapping[str, np.ndarray] | None = None,
              legend: bool = True, margin_mm: float | None = None,
              images: Mapping[str, PieceImage] | None = None,
              ink_legend: Mapping[str, Sequence[Sequence[str]]] | None = None,
              parents: Mapping[str, str | None] | None = None, guide: bool = False,
              plans: Sequence[SheetPlan] | None = None) -> PdfInfo:
    """Write the duplex PDF of `net` to `path` (from `plans`, the net's sheet plans, when given: stored ones).

    textures : optional piece name -> (F, 3) RGB per face (floats in [0, 1] or integers 0-255) for the front.
    legend : begin with the instruction sheet (two pages, or four when the legend continues on a page of its
        own; an even number, so fronts stay on odd pages).
    margin_mm : the margin the net was laid out with (default: `net.margin_mm`); the header, footer and
        crosshairs go inside it.
    images : optional piece name -> projected texture image (tasks/print/textures.py) for the front, clipped
        to the patch plus its bleed, over the face fills and under the tabs, cut lines and names.
    ink_legend : optional group -> [(texture structure, ink "C" | "M" | "Y")]: the legend page lists each
        structure with its ink swatch, group and revealing filter (with `legend` only).
    parents : optional level -> enclosing level (None for the outermost) for the guide; without it the
        nesting is read from the pieces' bounding boxes.
    guide : add the assembly guide (tasks/print/guide.py: build order, piece previews, patch joins, opened
        levels) after the instruction sheet, an even number of pages (with `legend` only).
    """
    if not net.pages:
        raise UnfoldError("the net has no pages: lay it out first", source=str(path))
    margin_mm = net.margin_mm if margin_mm is None else margin_mm
    colours = _face_colours(net, textures or {})
    inks = _ink_rows(ink_legend)
    plans = sheet_plans(net) if plans is None else list(plans)
    if note := legibility_note(plans, net.size_mm):  # numbers under the 2 mm floor: say so, and what size would do
        run_logger().warning("%s: %s", title, note)
    pdf = _document(title)
    if legend:
        _instructions(pdf, net, plans, title, filters=bool(inks))
        legend_pages = _legend(pdf, plans, inks, piece_codes(net.pieces))
    guide_pages = draw_guide(pdf, net, parents, *net.pages[0]) if legend and guide else 0
    for plan in plans:
        frame = PageFrame(_paper_name(plan.width, plan.height), plan.width, plan.height, float(margin_mm))
        _page(pdf, plan, frame, title, back=False, colours=colours, images=images)
        _page(pdf, plan, frame, title, back=True, colours=colours)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    pdf.output(str(path))
    instruction_pages = 1 + legend_pages if legend else 0
    sizes = [tuple(map(float, net.pages[0]))] * (instruction_pages + guide_pages) + [
        tuple(map(float, pg)) for pg in net.pages for _ in range(2)]
    return PdfInfo(pages=pdf.pages_count, page_sizes=tuple(sizes), sheets=len(plans),
                   instruction_pages=instruction_pages, guide_pages=guide_pages)


def _ink_rows(ink_legend: Mapping[str, Sequence[Sequence[str]]] | None) -> list[tuple[str, str, str]]:
    """(structure, group, ink) rows of the ink legend, in the given order; validates the inks."""
    rows = []
    for group, items in (ink_legend or {}).items():
        for item in items:
            if len(item) != 2 or str(item[1]).upper() not in INKS:
                raise InputError(f"ink_legend[{group!r}]: expected (structure, ink) with ink one of "
                                 f"{', '.join(INKS)}, got {tuple(item)!r}", source="write_pdf ink_legend")
            rows.append((str(item[0]), str(group), str(item[1]).upper()))
    return rows


def _face_colours(net: Net, textures: Mapping[str, np.ndarray]) -> list[np.ndarray]:
    """(F, 3) float RGB in [0, 1] per piece: the texture when given, else the piece's tint."""
    names = {p.name for p in net.pieces}
    unknown = sorted(set(textures) - names)
    if unknown:
        raise InputError(f"textures for unknown pieces {unknown}", source="write_pdf textures")
    out = []
    for k, p in enumerate(net.pieces):
        n = len(p.faces_3d)
        if p.name not in textures:
            out.append(np.tile(PALETTE[k % len(PALETTE)], (n, 1)))
            continue
        rgb = np.asarray(textures[p.name])
        if rgb.shape != (n, 3):
            raise InputError(f"texture of piece {p.name!r} has shape {rgb.shape}, expected ({n}, 3)",
                             source="write_pdf textures")
        out.append(np.clip(rgb / 255.0 if np.issubdtype(rgb.dtype, np.integer) else rgb.astype(float), 0.0, 1.0))
    return out


def _document(title: str) -> FPDF:
    pdf = FPDF(unit="mm", format="A4")
    pdf.set_auto_page_break(False)
    pdf.set_creation_date(FIXED_DATE)
    pdf.set_producer("nestcraft")
    pdf.set_creator("nestcraft")
    pdf.set_title(title)
    pdf.add_font("DejaVu", fname=FONT_PATH)
    pdf.add_font("DejaVu", style="B", fname=BOLD_PATH)
    return pdf


def _rgb255(c) -> tuple[int, int, int]:
    return tuple(int(round(255 * float(v))) for v in c)


def _stroke(pdf: FPDF, segments: np.ndarray, width: float, color, dash) -> None:
    """Stroke (N, 2, 2) segments as one path; `dash` is a dash array in mm or None for solid."""
    if len(segments) == 0:
        return
    path = PaintedPath(x=0, y=0)  # as `pdf.new_path()` makes it, drawn without its deep copy (thousands of lines)
    path.style.paint_rule = PathPaintRule.AUTO
    path.style.stroke_width = width
    path.style.stroke_color = DeviceRGB(*color)
    path.style.fill_color = None
    path.style.auto_close = False
    path.style.stroke_dash_pattern = list(dash) if dash else None
    for line in polylines(segments):
        path.move_to(float(line[0, 0]), float(line[0, 1]))
        for x, y in line[1:].tolist():
            path.line_to(x, y)
    pdf.draw_path(path, copy=False)


def _text(pdf: FPDF, label: Label) -> None:
    """Draw a label with its ink box centred on (x, y): from its baseline origin, rotated about it."""
    pdf.set_font("DejaVu", style="B" if label.bold else "", size=label.size_pt)
    x, y = label.origin()
    if label.angle_deg == 0:
        pdf.text(x, y, label.text)
        return
    with pdf.rotation(label.angle_deg, x, y):
        pdf.text(x, y, label.text)


def _mirror_points(points: np.ndarray, width: float, back: bool, height: float | None = None) -> np.ndarray:
    """Front coordinates as printed on the back of a long-edge duplex sheet: mirrored about the axis along
    the sheet's long edge (x' = width - x on a portrait sheet, y' = height - y on a landscape one, which a
    printer turns onto the portrait paper)."""
    if not back:
        return points
    out = np.array(points, float)
    if height is not None and height < width:
        out[..., 1] = height - out[..., 1]
    else:
        out[..., 0] = width - out[..., 0]
    return out


def _page(pdf: FPDF, plan: SheetPlan, frame: PageFrame, title: str, back: bool,
          colours: list[np.ndarray], images: Mapping[str, PieceImage] | None = None) -> None:
    pdf.add_page(format=(plan.width, plan.height))
    w, h = plan.width, plan.height

    def m(points):
        return _mirror_points(points, w, back, h)

    grey = TAB_BACK if back else TAB_FRONT
    pdf.set_line_width(0.1)
    if not back:
        for piece_index, tris in plan.faces:
            for tri, rgb in zip(tris, colours[piece_index], strict=True):
                c = _rgb255(rgb)
                pdf.set_fill_color(*c)
                pdf.set_draw_color(*c)  # a hairline of the same colour hides seams between triangles
                pdf.polygon([tuple(p) for p in tri], style="DF")
        draw_textures(pdf, plan.piece_names, plan.faces, images)
    pdf.set_fill_color(*_rgb255((grey,) * 3))
    for poly in plan.tabs:
        pdf.polygon([tuple(p) for p in m(poly)], style="F")
    if back:
        _stroke(pdf, m(plan.cut), **OUTLINE_BACK)
        _stroke(pdf, m(plan.flat), **FLAT)
        _stroke(pdf, m(plan.mountain), **VALLEY)  # seen from the inside, mountain and valley swap
        _stroke(pdf, m(plan.valley), **MOUNTAIN)
        _stroke(pdf, m(plan.leaders), **LEADER)
        pdf.set_text_color(0)
        for lab in plan.numbers:
            _text(pdf, mirrored(lab, w, h))
    else:
        _stroke(pdf, plan.cut, **CUT)
        pdf.set_text_color(40)
        for lab in plan.names:
            _text(pdf, lab)
    _frame(pdf, plan, frame, title, back)


def _frame(pdf: FPDF, plan: SheetPlan, frame: PageFrame, title: str, back: bool) -> None:
    """Registration marks, header (sheet and pieces) and footer (scale bar on the front)."""
    pdf.set_draw_color(0)
    pdf.set_line_width(0.2)
    for x, y in frame.registration_marks():
        pdf.circle(float(x), float(y), MARK_R_MM)
        pdf.line(x - MARK_ARM_MM, y, x + MARK_ARM_MM, y)
        pdf.line(x, y - MARK_ARM_MM, x, y + MARK_ARM_MM)
    left = frame.margin + 12.0
    room = frame.width - 2 * left
    side = "back" if back else "front"
    pdf.set_text_color(0)
    pdf.set_font("DejaVu", style="B", size=9)
    pdf.text(left, frame.margin + 4.5, _clip(pdf, f"sheet {plan.page + 1} {side} · {title}", room))
    pdf.set_font("DejaVu", size=8)  # 8 pt: caps over 2 mm, as every text on a sheet
    tags = [f"{plan.codes[n].tag} {n}" if plan.codes else n for n in plan.piece_names]
    pdf.text(left, frame.margin + 9.0, _clip(pdf, "pieces: " + ", ".join(tags), room))
    y = frame.height - frame.margin - FOOTER_MM + 8.0
    if back:
        pdf.text(left, y, _clip(pdf, "back (inside): score and fold here · dashed = valley (towards you), "
                                     "dash-dot = mountain (away) · glue tab N under edge N", room))
        return
    x0 = left
    pdf.set_line_width(0.3)
    pdf.line(x0, y, x0 + 50.0, y)
    for x in (x0, x0 + 50.0):
        pdf.line(x, y - 1.5, x, y + 1.5)
    pdf.text(x0 + 53.0, y + 1.0, _clip(pdf, "50 mm: measure to check the print is at 100 % · cut the solid "
                                            "lines", room - 53.0))


def _clip(pdf: FPDF, text: str, width: float) -> str:
    """`text` shortened with an ellipsis to fit `width` mm in the current font."""
    if pdf.get_string_width(text) <= width:
        return text
    while text and pdf.get_string_width(text + "…") > width:
        text = text[:-1]
    return text + "…"


def _instructions(pdf: FPDF, net: Net, plans: list[SheetPlan], title: str, filters: bool = False) -> None:
    w, h = net.pages[0]
    pdf.add_page(format=(w, h))
    extent = net.size_mm or max(float(np.ptp(np.asarray(p.vertices_3d, float), axis=0).max()) for p in net.pieces)
    pdf.set_xy(20, 22)
    pdf.set_font("DejaVu", style="B", size=20)
    pdf.multi_cell(w - 40, 9, title, align="L")
    pdf.set_font("DejaVu", size=10)
    pdf.set_x(20)
    n_pieces = len({pc.piece for pc in piece_codes(net.pieces).values()})
    patches = f" in {len(net.pieces)} patches" if len(net.pieces) > n_pieces else ""
    pdf.multi_cell(w - 40, 5.5, f"Papercraft of {n_pieces} piece(s){patches} on {len(plans)} sheet(s) "
                                f"(+ this instruction sheet). Assembled size about {extent:.0f} mm.",
                   align="L")
    sections = [
        ("How to print", [
            f"Paper: {_paper_name(w, h)}, 160–220 g/m² card stock; each sheet prints "
            + ("portrait" if all(p[0] <= p[1] for p in net.pages) else
               "as its header says (portrait or landscape: let the printer turn the page, never scale it)")
            + ".",
            "Print double-sided, flip on the LONG edge (long-edge duplex).",
            "Actual size: 100 %, no scaling, no “fit to page”. Measure the 50 mm bar at the bottom of "
            "each front to check.",
            "Hold a printed sheet to the light: the crosshairs in the corners of front and back must "
            "coincide. If not, your printer shifts the back; fold lines may then be slightly off.",
        ]),
        ("How to build", [
            "Front (outside of the model): faces are coloured; cut along the solid black lines, "
            "around the grey glue tabs.",
            "Back (inside): score the fold lines with a blunt blade or an empty ball pen, then fold. "
            "Dashed = valley fold (towards you), dash-dot = mountain fold (away from you), as seen from "
            "the back. Light grey lines are nearly flat: bend them gently or not at all.",
            "Every piece has a short code (e.g. “H1”; the table on the next page says which piece and "
            "level it is), printed on its front. Every cut edge has a number on the back, e.g. “H1 12” "
            "(or just “12” where the code does not fit): glue the grey tab with that number under the "
            "edge with the same number of the same piece. A number with a thin line points to its edge "
            "or tab.",
            "A piece printed in several patches (“H1.1”, “H1.2”) has the numbers of the edges between "
            "them on both patches: glue the patches together first, then close the piece.",
            "Numbers that could be read upside down carry a dot: “6.” and “9.”.",
            "Close the last tabs from the outside with tweezers. When pieces nest inside each other, "
            "build the innermost ones first.",
        ]),
    ]
    if filters:
        sections.append(("Seeing inside: coloured filters", [
            "The coloured textures on the outside are the structures inside, printed in cyan, magenta and "
            "yellow; the nearer a structure lies beneath the paper, the stronger its ink.",
            "Look at a sheet or the built model through a red, green or blue filter (coloured film, "
            "3D glasses): the red filter shows only the cyan structure, the green one the magenta, the "
            "blue one the yellow. The legend on the next page says which structure has which ink.",
        ]))
    for head, items in sections:
        pdf.ln(4)
        pdf.set_x(20)
        pdf.set_font("DejaVu", style="B", size=13)
        pdf.multi_cell(w - 40, 8, head, align="L")
        pdf.set_font("DejaVu", size=10)
        for item in items:
            pdf.set_x(22)
            pdf.multi_cell(w - 44, 5.2, "• " + item, align="L")
            pdf.ln(1)


def _paper_name(w: float, h: float) -> str:
    """`A4` for a named paper in either orientation, else `W x H mm`."""
    return next((k for k, v in PAPER_MM.items() if np.allclose(sorted(v), sorted((w, h)))), f"{w:g} x {h:g} mm")


def _orientation(w: float, h: float) -> str:
    return "landscape" if w > h else "portrait"


def _ink_legend(pdf: FPDF, rows: list[tuple[str, str, str]], y: float, room: float) -> float:
    """The ink table from `y` (mm) within `room` mm of height: swatch, ink, structure, group, filter.
    Returns the y below it."""
    pdf.set_font("DejaVu", style="B", size=13)
    pdf.text(20, y, "Coloured filters")
    y += 7.0
    step = max(3.5, min(INK_STEP_MM, (room - 12.0) / max(len(rows) + 1, 1)))
    size = min(10.0, 1.6 * step)
    cols = (25.0, 47.0, 72.0, 122.0, 160.0)
    pdf.set_font("DejaVu", style="B", size=size)
    for x, head in zip(cols[1:], ("ink", "structure", "printed on", "seen through"), strict=True):
        pdf.text(x, y, head)
    y += step
    pdf.set_font("DejaVu", size=size)
    for structure, group, ink in rows:
        for i in range(6):  # the ramp: full ink (nearest) to paper (farthest)
            strength = MAX_INK * (1.0 - i / 6.0)
            rgb = 1.0 - strength * (1.0 - np.asarray(INKS[ink]))
            pdf.set_fill_color(*_rgb255(rgb))
            pdf.rect(cols[0] + 3.0 * i, y - 0.8 * step + 0.5, 3.0, 0.8 * step - 0.5, style="F")
        pdf.text(cols[1], y - 0.5, INK_NAMES[ink])
        pdf.text(cols[2], y - 0.5, _clip(pdf, structure, cols[3] - cols[2] - 2))
        pdf.text(cols[3], y - 0.5, _clip(pdf, group, cols[4] - cols[3] - 2))
        pdf.text(cols[4], y - 0.5, f"{FILTER_OF_INK[ink]} filter")
        y += step
    return y + 2.0


def code_rows(plans: list[SheetPlan], codes: Mapping[str, PieceCode]) -> list[tuple[str, str, str, str]]:
    """(code, piece, level, sheets) per piece in net order; a split piece lists the sheets its patches are on."""
    rows: dict[str, list] = {}
    for plan in plans:
        for name in plan.piece_names:
            pc = codes[name]
            row = rows.setdefault(pc.piece, [pc.code, pc.piece, pc.level, {}])
            row[3][pc.patch] = plan.page + 1
    out = []
    for code, piece, level, sheets in sorted(rows.values(), key=lambda r: min(
            i for i, n in enumerate(codes) if codes[n].piece == r[1])):
        where = ", ".join(str(k) for k in sorted(set(sheets.values())))  # the guide says which patch is where
        out.append((code, piece, level, where))
    return out


def _code_table(pdf: FPDF, plans: list[SheetPlan], codes: Mapping[str, PieceCode], y: float, w: float,
                bottom: float) -> None:
    """The table of piece codes (code, piece, level, sheet) from `y` down to `bottom`, in as many column
    blocks as it needs (8.5 pt, caps over 2 mm)."""
    rows = code_rows(plans, codes)
    pdf.set_font("DejaVu", style="B", size=13)
    pdf.text(20, y, "Sheets and pieces")
    pdf.set_font("DejaVu", size=9)
    pdf.text(20, y + 5.0, "code: printed on the piece’s front and with each of its edge numbers on the back")
    y += 11.0
    step = CODE_STEP_MM
    per_block = max(int((bottom - y) // step) - 1, 1)
    blocks = -(-len(rows) // per_block)
    width = (w - 40.0) / blocks
    cols = (0.0, 0.14, 0.55, 0.80) if blocks == 1 else (0.0, 0.12, 0.45, 0.68)
    heads = ("code", "piece", "level", "sheets")
    for b in range(blocks):
        x0 = 20.0 + b * width
        pdf.set_font("DejaVu", style="B", size=8.5)
        for frac, head in zip(cols, heads, strict=True):
            pdf.text(x0 + frac * width, y, head)
        pdf.set_font("DejaVu", size=8.5)
        for r, row in enumerate(rows[b * per_block:(b + 1) * per_block]):
            yy = y + (r + 1) * step
            for c, (frac, text) in enumerate(zip(cols, row, strict=True)):
                nxt = cols[c + 1] if c + 1 < len(cols) else 1.0
                pdf.text(x0 + frac * width, yy, _clip(pdf, text, (nxt - frac) * width - 1.5))


def _legend(pdf: FPDF, plans: list[SheetPlan], inks: list[tuple[str, str, str]] | None = None,
            codes: Mapping[str, PieceCode] | None = None) -> int:
    """The legend page (line styles, tabs, numbers, crosshair), then the ink table and the table of piece codes.
    Where those two do not fit below the line styles at full size (a landscape page, many inks), they go on a
    page of their own, followed by a blank page so that the sheets still start on a front. Returns the pages
    added (1 or 3)."""
    w, h = plans[0].width, plans[0].height
    pdf.add_page(format=(w, h))
    pdf.set_xy(20, 22)
    pdf.set_font("DejaVu", style="B", size=16)
    pdf.multi_cell(w - 40, 8, "Legend", align="L")
    y = 42.0
    rows = [(CUT, "cut (front)"), (VALLEY, "valley fold: towards you (back)"),
            (MOUNTAIN, "mountain fold: away from you (back)"), (FLAT, "nearly flat fold (back)")]
    pdf.set_font("DejaVu", size=10)
    for style, text in rows:
        _stroke(pdf, np.array([[[25.0, y], [65.0, y]]]), **style)
        pdf.text(72, y + 1.3, text)
        y += 9.0
    pdf.set_fill_color(*_rgb255((TAB_BACK,) * 3))
    pdf.polygon([(25, y + 4), (65, y + 4), (60, y - 2), (30, y - 2)], style="F")
    _stroke(pdf, np.array([[[25.0, y + 4], [65.0, y + 4]]]), **VALLEY)
    _text(pdf, Label("H1 12", 45.0, y + 1.0, 0.0, 8.0))
    pdf.set_font("DejaVu", size=10)
    pdf.text(72, y + 2.3, "glue tab (shaded) with its number: glue under edge “H1 12”")
    y += 12.0
    tri = np.array([[25.0, y + 12], [65.0, y + 12], [45.0, y - 2]])
    pdf.set_fill_color(*_rgb255(PALETTE[0]))
    pdf.polygon([tuple(p) for p in tri], style="F")
    _stroke(pdf, np.array([[tri[0], tri[1]], [tri[1], tri[2]], [tri[2], tri[0]]]), **OUTLINE_BACK)
    _text(pdf, edge_label(tri, 0, ("H1 12", "12")))
    pdf.set_font("DejaVu", size=10)
    pdf.text(72, y + 7.3, "edge number, inside the face along its cut edge (back)")
    y += 20.0
    pdf.set_draw_color(0)
    pdf.set_line_width(0.2)
    pdf.circle(45.0, y, MARK_R_MM)
    pdf.line(45.0 - MARK_ARM_MM, y, 45.0 + MARK_ARM_MM, y)
    pdf.line(45.0, y - MARK_ARM_MM, 45.0, y + MARK_ARM_MM)
    pdf.text(72, y + 1.3, "crosshair: front and back coincide when held to the light")
    y += 16.0
    pdf.set_y(h - 30)
    pdf.set_x(20)
    pdf.set_font("DejaVu", size=8)
    pdf.multi_cell(w - 40, 4.5, f"Top and bottom bands of each sheet ({HEADER_MM:g} and {FOOTER_MM:g} mm "
                                "inside the margin) hold the sheet number, the pieces and the crosshairs.",
                   align="L")
    rows = len(code_rows(plans, codes))
    ink_mm = 7.0 + INK_STEP_MM * (len(inks) + 1) + 8.0 if inks else 0.0  # the ink table at its full size
    table_mm = 11.0 + CODE_STEP_MM * (-(-rows // max(int((w - 40.0) // MIN_CODE_BLOCK_MM), 1)) + 1)
    added = 1
    if y + ink_mm + table_mm > h - 32.0:  # no room at full size: both tables on a page of their own
        pdf.add_page(format=(w, h))
        pdf.set_xy(20, 22)
        pdf.set_font("DejaVu", style="B", size=16)
        pdf.multi_cell(w - 40, 8, "Legend (continued)", align="L")
        y, added = 42.0, 3
    if inks:
        y = _ink_legend(pdf, inks, y, 12.0 + INK_STEP_MM * (len(inks) + 1)) + 6.0
    _code_table(pdf, plans, codes, y, w, h - 32.0)
    if added == 3:
        pdf.add_page(format=(w, h))
        pdf.set_font("DejaVu", size=9)
        pdf.text(20, 26, "(this page is left blank: the sheets follow)")
    return added



# -- Prefect task ---------------------------------------------------------------------------------------------
@step_task("pdf", version="1")
def print_pdf(net_ref: str, title: str, store_url: str, colours: dict[str, str] | None = None,
              texture_refs: dict[str, str] | None = None,
              ink_legend: dict[str, list[tuple[str, str]]] | None = None,
              parents: dict[str, str | None] | None = None, guide: bool = False,
              plans_ref: str | None = None) -> dict:
    """Write the duplex PDF of a laid-out net and store its bytes (same net, same bytes).

    `colours` maps piece names to '#rrggbb' fills of their faces: recolouring re-runs only this step.
    `texture_refs` maps piece names to projected texture images (`colour_textures` refs) for the fronts.
    `ink_legend` maps groups to their [(texture structure, ink)] for the legend page's filter table (only
    with `texture_refs`). `parents` (level -> enclosing level) and `guide`: the assembly guide pages (see
    `write_pdf`). `plans_ref`: the net's stored sheet plans (`plans.plan_sheets`), else they are planned here.
    """
    from nestcraft.tasks.print.plans import load_plans

    logger = run_logger()
    store = Store(store_url)
    net = net_from_dataset(store.get(net_ref))
    textures = {}
    for piece in net.pieces:
        colour = (colours or {}).get(piece.name)
        if colour:
            rgb = np.array([int(colour.lstrip("#")[i:i + 2], 16) for i in (0, 2, 4)], np.float64) / 255.0
            textures[piece.name] = np.tile(0.55 + 0.45 * rgb, (len(piece.faces_3d), 1))  # light: print-friendly
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "net.pdf"
        info = write_pdf(net, path, title, textures=textures, images=load_images(store, texture_refs),
                         ink_legend=ink_legend if texture_refs else None, parents=parents, guide=guide,
                         plans=load_plans(store, plans_ref))
        data = np.frombuffer(path.read_bytes(), dtype=np.uint8)
    import xarray as xr  # at first use: `write_pdf` alone needs no xarray

    ds = xr.Dataset({"pdf": (("byte",), data)},
                    attrs={"name": title, "net": net_ref, "pages": info.pages, "sheets": info.sheets,
                           "guide_pages": info.guide_pages,
                           "page_sizes": [list(s) for s in info.page_sizes]})
    ref, created = store.put("pdf", ds)
    logger.info("%s: %d pages (%d guide, %d sheets, duplex), %.0f kB", title, info.pages, info.guide_pages,
                info.sheets, len(data) / 1024)
    return {"ref": ref, "created": [ref] if created else [], "pages": info.pages, "sheets": info.sheets,
            "instruction_pages": info.instruction_pages, "guide_pages": info.guide_pages}
