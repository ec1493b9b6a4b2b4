"""The assembly guide: pages after the instructions that say, without the software, what to glue first.

Built from the net alone: piece names are `level` or `level/piece`, patches of a split piece `<piece>.<k>`,
and every piece carries its `vertices_3d` in one model frame at print scale, so pieces can be drawn where
they sit in the model. `parents` (level -> enclosing level or None) gives the nesting; without it a level's
parent is the smallest other level whose bounding box holds its bounding box.

Order: innermost levels first (deepest, then in net order). Per level: a preview of each piece with its
code and sheet, for a split piece which patches join along which edge numbers (glue them first), and for a
level with children a picture of it opened (the lid lifted, its children in place) with what goes inside.
Renders are offscreen pyrender (tasks/print/preview.py) at fixed sizes and views, each picture one mesh (faces
in a fixed order, so depth ties never depend on pyrender's node order): the same net gives the same pages.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from nestcraft.net import Net, Piece
from nestcraft.netcheck import split_groups
from nestcraft.tasks.print.codes import PieceCode, level_of, piece_codes

PIECE_PX = (240, 180)  # preview of one piece
OPEN_PX = (480, 360)  # an opened level with its children
PATCH_TINTS = ((0.95, 0.75, 0.55), (0.55, 0.75, 0.95), (0.6, 0.9, 0.6), (0.95, 0.6, 0.75), (0.85, 0.85, 0.5))
LEVEL_TINTS = ((0.91, 0.76, 0.63), (0.85, 0.63, 0.63), (0.0, 0.72, 0.92), (0.95, 0.8, 0.3), (0.55, 0.8, 0.5),
               (0.75, 0.6, 0.9))


@dataclass
class GuidePiece:
    """One piece of a level: its code, name, sheets, mesh (all patches) and the joins between its patches."""

    code: str
    name: str
    sheets: list[int]  # 1-based sheet of each patch
    vertices: np.ndarray  # (V, 3) float64, model frame, mm
    faces: np.ndarray  # (F, 3) int64
    patch_of_face: np.ndarray  # (F,) int64, 0-based patch of each face
    joins: list[tuple[str, str, list[str]]] = field(default_factory=list)  # (patch, patch, edge numbers)


@dataclass
class GuideStep:
    """One level in build order: its pieces and its children (levels to put inside before closing it)."""

    level: str
    pieces: list[GuidePiece]
    children: list[str]
    parent: str | None


def level_pieces(net: Net, codes: Mapping[str, PieceCode]) -> dict[str, list[GuidePiece]]:
    """Level -> its pieces (split pieces merged over their patches), in net order."""
    out: dict[str, list[GuidePiece]] = {}
    for group in split_groups(net.pieces):
        pc = codes[group[0].name]
        faces = np.concatenate([np.asarray(p.faces_3d, np.int64) for p in group])
        patch = np.concatenate([np.full(len(p.faces_3d), k, np.int64) for k, p in enumerate(group)])
        gp = GuidePiece(pc.code, pc.piece, [int(p.page) + 1 for p in group],
                        np.asarray(group[0].vertices_3d, float), faces, patch, _joins(group, codes))
        out.setdefault(pc.level, []).append(gp)
    return out


def _joins(group: list[Piece], codes: Mapping[str, PieceCode]) -> list[tuple[str, str, list[str]]]:
    """(patch, patch, edge numbers) for every pair of patches of a split piece that share cut edges."""
    if len(group) < 2:
        return []
    holder: dict[tuple[int, int], list[int]] = {}
    for k, p in enumerate(group):
        for a, b in np.asarray(p.cuts, np.int64).reshape(-1, 2).tolist():
            holder.setdefault((min(a, b), max(a, b)), []).append(k)
    label = {tuple(sorted((int(t.edge[0]), int(t.edge[1])))): t.label for p in group for t in p.tabs}
    pairs: dict[tuple[int, int], list[str]] = {}
    for e, ks in sorted(holder.items()):
        if len(ks) == 2 and ks[0] != ks[1] and e in label:
            pairs.setdefault((min(ks), max(ks)), []).append(label[e])
    tag = [codes[p.name].tag for p in group]
    return [(tag[i], tag[j], sorted(nums, key=lambda s: (len(s), s))) for (i, j), nums in sorted(pairs.items())]


def infer_parents(levels: Mapping[str, list[GuidePiece]]) -> dict[str, str | None]:
    """Level -> the smallest other level whose bounding box contains its own (None for outermost)."""
    boxes = {}
    for lv, pieces in levels.items():
        pts = np.concatenate([p.vertices[np.unique(p.faces)] for p in pieces])
        boxes[lv] = (pts.min(axis=0), pts.max(axis=0))
    out: dict[str, str | None] = {}
    for lv, (lo, hi) in boxes.items():
        holders = [(float(np.prod(h - lw)), other) for other, (lw, h) in boxes.items()
                   if other != lv and np.all(lw <= lo + 1e-6) and np.all(h >= hi - 1e-6)]
        out[lv] = min(holders)[1] if holders else None
    return out


def build_order(levels: list[str], parents: Mapping[str, str | None]) -> list[str]:
    """Levels innermost first: deepest first, then in the given order."""
    def depth(lv: str) -> int:
        d, seen = 0, {lv}
        while parents.get(lv) is not None and parents[lv] not in seen:
            lv = parents[lv]
            seen.add(lv)
            d += 1
        return d
    return sorted(levels, key=lambda lv: (-depth(lv), levels.index(lv)))


def guide_steps(net: Net, parents: Mapping[str, str | None] | None = None) -> list[GuideStep]:
    """The build steps of a net (see the module docstring)."""
    codes = piece_codes(net.pieces)
    levels = level_pieces(net, codes)
    known = dict(parents) if parents is not None else infer_parents(levels)
    tree = {lv: (known.get(lv) if known.get(lv) in levels else None) for lv in levels}
    order = build_order(list(levels), tree)
    return [GuideStep(lv, levels[lv], [c for c in order if tree[c] == lv], tree[lv]) for lv in order]


def _descendants(step: GuideStep, steps: Mapping[str, GuideStep]) -> list[GuidePiece]:
    out = []
    for c in step.children:
        out += steps[c].pieces + _descendants(steps[c], steps)
    return out


def lid_and_base(pieces: list[GuidePiece]) -> tuple[list[GuidePiece], list[GuidePiece], np.ndarray]:
    """(lid pieces, base pieces, unit lift direction) of an opened level: the base is `bottom` (else the
    lowest piece), the lid the rest, lifted from the base's centre towards the lid's."""
    def centre(p: GuidePiece) -> np.ndarray:
        return p.vertices[np.unique(p.faces)].mean(axis=0)
    base = [p for p in pieces if p.name.rsplit("/", 1)[-1] == "bottom"] or [min(pieces, key=lambda p: centre(p)[2])]
    lid = [p for p in pieces if p not in base]
    d = (np.mean([centre(p) for p in lid], axis=0) - np.mean([centre(p) for p in base], axis=0)) if lid else \
        np.array([0.0, 0.0, 1.0])
    n = float(np.linalg.norm(d))
    return lid, base, (d / n if n > 1e-9 else np.array([0.0, 0.0, 1.0]))


def _to_z(d: np.ndarray) -> np.ndarray:
    """(3, 3) rotation taking unit vector d to +z."""
    z = np.array([0.0, 0.0, 1.0])
    v, c = np.cross(d, z), float(d @ z)
    if np.linalg.norm(v) < 1e-9:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1 + c)


def render_piece(piece: GuidePiece, tint) -> np.ndarray:
    """(H, W, 3) uint8 preview of one piece; patches of a split piece in different tints."""
    from nestcraft.tasks.print.preview import PreviewMesh, render

    fc = None
    if int(piece.patch_of_face.max(initial=0)) > 0:
        fc = (np.asarray([PATCH_TINTS[k % len(PATCH_TINTS)] for k in piece.patch_of_face]) * 255).astype(np.uint8)
    mesh = PreviewMesh(piece.vertices, piece.faces, (1.0, 1.0, 1.0) if fc is not None else tuple(tint),
                       face_colours=fc)
    return render([mesh], size=PIECE_PX, fill=1.1)


def render_opened(step: GuideStep, steps: Mapping[str, GuideStep], tints: Mapping[str, tuple]) -> np.ndarray:
    """(H, W, 3) uint8 picture of a level opened: base and children in place seen from above the cut, the
    lid lifted and set aside."""
    from nestcraft.tasks.print.preview import render

    lid, base, d = lid_and_base(step.pieces)
    rot = _to_z(d)
    pts = np.concatenate([p.vertices[np.unique(p.faces)] for p in step.pieces])
    size = float(np.ptp(pts, axis=0).max())
    side = rot.T @ np.array([-np.sin(np.radians(50.0)), np.cos(np.radians(50.0)), 0.0])  # across the view
    lift = 0.6 * size * d + 1.05 * size * side  # the lid lifted and set aside, the inside in view
    parts = [(p.vertices @ rot.T, p.faces, tints[step.level]) for p in base]
    parts += [(p.vertices @ rot.T, p.faces, tints[level_of(p.name)]) for p in _descendants(step, steps)]
    parts += [((p.vertices + lift) @ rot.T, p.faces, tints[step.level]) for p in lid]
    return render([one_mesh(parts)], size=OPEN_PX, azimuth_deg=50.0, elevation_deg=55.0, fill=1.15)


def one_mesh(parts: list[tuple[np.ndarray, np.ndarray, tuple]]):
    """One PreviewMesh of (vertices, faces, tint) parts, tints as per-face colours, faces in the given order
    (`preview.merged`: depth ties go to the earlier part every time, so the same net gives the same picture)."""
    from nestcraft.tasks.print.preview import PreviewMesh, merged

    return merged([PreviewMesh(np.asarray(v, float), np.asarray(f, np.int64), tuple(t)) for v, f, t in parts])


def level_tints(steps: list[GuideStep]) -> dict[str, tuple[float, float, float]]:
    """One tint per level, outermost first in the palette."""
    return {s.level: LEVEL_TINTS[k % len(LEVEL_TINTS)] for k, s in enumerate(reversed(steps))}


def sections(steps: list[GuideStep]) -> list[tuple[str, list[GuideStep]]]:
    """Steps grouped for the pages: consecutive levels without children and with the same parent make one
    section ("inside brain: thalamus, ..."), every other level its own."""
    out: list[tuple[str, list[GuideStep]]] = []
    for st in steps:
        last = out[-1][1] if out else None
        if last and not st.children and not last[-1].children and last[-1].parent == st.parent:
            last.append(st)
        else:
            out.append(("", [st]))
    titled = []
    for _, group in out:
        names = ", ".join(f"{st.level} ({'/'.join(p.code for p in st.pieces)})" for st in group)
        inside = f"inside {group[0].parent}: " if len(group) > 1 and group[0].parent else ""
        titled.append((inside + names, group))
    return titled


def step_lines(step: GuideStep, steps: Mapping[str, GuideStep]) -> list[str]:
    """The written instructions of one step."""
    lines = []
    for p in step.pieces:
        sheets = sorted(set(p.sheets))
        where = f"sheet {sheets[0]}" if len(sheets) == 1 else "sheets " + ", ".join(map(str, sheets))
        if p.joins:
            lines.append(f"{p.code} ({p.name}, {where}) is printed in {len(p.sheets)} patches: glue them "
                         "together first, tab under edge with the same number:")
            lines += [f"    {a} + {b}: edges {', '.join(nums)}" for a, b, nums in p.joins]
            lines.append(f"    then fold and close {p.code}.")
        else:
            lines.append(f"{p.code} ({p.name}, {where}): cut, fold and close it (tabs under edges with the "
                         "same number).")
    if step.children:
        kids = ", ".join(f"{c} ({'/'.join(q.code for q in steps[c].pieces)})" for c in step.children)
        lid, base, _ = lid_and_base(step.pieces)
        lines.append(f"Put {kids} into {' + '.join(q.code for q in base)} as in the picture"
                     + (f", then close it with {' + '.join(q.code for q in lid)}." if lid else "."))
    return lines


def draw_guide(pdf, net: Net, parents: Mapping[str, str | None] | None, width: float, height: float,
               font: str = "DejaVu") -> int:
    """Add the guide pages to an fpdf2 document (an even number, so sheet fronts stay on odd pages).

    Returns how many pages were added.
    """
    steps = guide_steps(net, parents)
    by_level = {s.level: s for s in steps}
    tints = level_tints(steps)
    first = pdf.pages_count
    margin, cell_w = 15.0, 42.0
    cell_h = cell_w * PIECE_PX[1] / PIECE_PX[0]
    open_w = min(110.0, width - 2 * margin)
    open_h = open_w * OPEN_PX[1] / OPEN_PX[0]

    def new_page() -> float:
        pdf.add_page(format=(width, height))
        pdf.set_font(font, style="B", size=16)
        pdf.text(margin, margin + 6, "Assembly guide" + (" (continued)" if pdf.pages_count > first + 1 else ""))
        return margin + 14.0

    y = new_page()
    pdf.set_font(font, size=9)
    pdf.set_xy(margin, y)
    pdf.multi_cell(width - 2 * margin, 4.6, "Build the innermost levels first, one step after the other. Each "
                   "piece is named by its code on its front (and with every edge number on the back).", align="L")
    y = pdf.get_y() + 3.0
    per_row = max(int((width - 2 * margin + 4.0) // (cell_w + 4.0)), 1)
    for n, (title, group) in enumerate(sections(steps), 1):
        pieces = [(st, p) for st in group for p in st.pieces]
        lines = [line for st in group for line in step_lines(st, by_level)]
        if group[0].parent is not None:
            lines.append(f"{'They go' if len(group) > 1 else 'It goes'} inside {group[0].parent} (a later step).")
        opened = [st for st in group if st.children]
        need = 9.0 + -(-len(pieces) // per_row) * (cell_h + 7.0) + 4.6 * len(lines) + (open_h + 4.0) * len(opened)
        if y + min(need, height - 2 * margin - 20) > height - margin:
            y = new_page()
        pdf.set_font(font, style="B", size=12)
        pdf.text(margin, y + 4.5, _fit(pdf, f"Step {n}: {title}", width - 2 * margin))
        y += 8.0
        for k, (st, p) in enumerate(pieces):
            if k and k % per_row == 0:
                y += cell_h + 7.0
            if y + cell_h + 7.0 > height - margin:
                y = new_page()
            x = margin + (k % per_row) * (cell_w + 4.0)
            pdf.image(_pil(render_piece(p, tints[st.level])), x=x, y=y, w=cell_w, h=cell_h)
            pdf.set_font(font, style="B", size=9)
            pdf.text(x, y + cell_h + 4.0, _fit(pdf, f"{p.code} {p.name}", cell_w))
        y += cell_h + 7.0
        pdf.set_font(font, size=9)
        for line in lines:
            indent = 4.0 if line.startswith(" ") else 0.0
            room = width - 2 * margin - indent
            if y + 4.6 * np.ceil(pdf.get_string_width(line.strip()) / room + 0.05) > height - margin:
                y = new_page()
                pdf.set_font(font, size=9)
            pdf.set_xy(margin + indent, y)
            pdf.multi_cell(room, 4.6, line.strip(), align="L")
            y = pdf.get_y()
        for st in opened:
            if y + open_h + 4.0 > height - margin:
                y = new_page()
            pdf.image(_pil(render_opened(st, by_level, tints)), x=margin, y=y + 1.0, w=open_w, h=open_h)
            pdf.set_font(font, size=8)
            pdf.text(margin + open_w + 3.0, y + 6.0, f"{st.level} opened, the lid set aside:")
            for k, c in enumerate(st.children):
                pdf.set_fill_color(*(int(round(255 * v)) for v in tints[c]))
                pdf.rect(margin + open_w + 3.0, y + 9.0 + 5.0 * k, 3.0, 3.0, style="F")
                pdf.text(margin + open_w + 7.5, y + 11.6 + 5.0 * k, c)
            y += open_h + 4.0
        y += 3.0
    if (pdf.pages_count - first) % 2:
        pdf.add_page(format=(width, height))
        pdf.set_font(font, size=9)
        pdf.text(margin, margin + 6, "(this page is left blank: the sheets follow)")
    return pdf.pages_count - first


def _fit(pdf, text: str, width: float) -> str:
    """`text` cut with an ellipsis to `width` mm in the current font."""
    if pdf.get_string_width(text) <= width:
        return text
    while text and pdf.get_string_width(text + "…") > width:
        text = text[:-1]
    return text + "…"


def _pil(image: np.ndarray):
    from PIL import Image

    return Image.fromarray(np.ascontiguousarray(image))
