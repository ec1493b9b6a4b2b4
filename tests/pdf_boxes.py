"""Read a PDF's sheet pages back: every text's ink box and every drawn line, from the content stream itself.

Nothing here uses nestcraft's label code: text boxes come from the text matrix, the current transformation
(rotations included) and the glyph boxes of the font embedded in the PDF (CID -> glyph through its
CIDToGIDMap); lines are the stroked path segments (grown by half their line width, from `w` or an
ExtGState's `/LW`) and the outlines of filled polygons (glue tabs). Face fills (`B`: filled and stroked
with the fill colour, so the seams between triangles do not show) are not lines a label must avoid.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
import shapely
from fontTools.ttLib import TTFont
from pypdf import PdfReader
from pypdf.generic import ContentStream

MM_PER_PT = 25.4 / 72.0


@dataclass
class TextBox:
    text: str
    polygon: np.ndarray  # (4, 2) mm, page frame (y down)
    cap_mm: float  # lowest flat top of its digits and capitals (the cap height as printed), NaN if none


@dataclass
class PageDrawing:
    index: int
    texts: list[TextBox]
    lines: list[tuple[np.ndarray, float]]  # ((2, 2) mm, half width mm)
    fills: list[np.ndarray]  # filled polygon outlines (K, 2) mm

    def header(self) -> str:
        return next((t.text for t in self.texts if t.text.startswith("sheet ")), "")


class _Font:
    def __init__(self, font_dict):
        desc = font_dict["/DescendantFonts"][0].get_object()
        data = desc["/FontDescriptor"]["/FontFile2"].get_object().get_data()
        self.tt = TTFont(io.BytesIO(data))
        cid_map = desc.get("/CIDToGIDMap")
        self.gids = None
        if cid_map is not None and not isinstance(cid_map.get_object(), str):
            raw = cid_map.get_object().get_data()
            self.gids = np.frombuffer(raw, ">u2")
        self.order = self.tt.getGlyphOrder()
        self.upm = float(self.tt["head"].unitsPerEm)
        cmap = self.tt.getBestCmap() or {}
        self.chars = {name: chr(code) for code, name in cmap.items()}

    def glyphs(self, raw: bytes):
        """(name, char or '', advance, (x0, y0, x1, y1) or None) per 2-byte CID, in font units."""
        glyf, hmtx = self.tt["glyf"], self.tt["hmtx"]
        for k in range(0, len(raw) - 1, 2):
            cid = (raw[k] << 8) | raw[k + 1]
            gid = int(self.gids[cid]) if self.gids is not None and cid < len(self.gids) else cid
            name = self.order[gid]
            g = glyf[name]
            box = (g.xMin, g.yMin, g.xMax, g.yMax) if hasattr(g, "xMin") else None
            yield name, self.chars.get(name, ""), hmtx[name][0], box


def _mat(a, b, c, d, e, f) -> np.ndarray:
    return np.array([[a, b, 0.0], [c, d, 0.0], [e, f, 1.0]], float)


def _raw(operand) -> bytes:
    if hasattr(operand, "original_bytes"):
        return operand.original_bytes
    if isinstance(operand, bytes):
        return operand
    return str(operand).encode("latin-1")


def read_pages(path) -> list[PageDrawing]:
    """Every page's texts, stroked segments and fill outlines, in mm with y down."""
    reader = PdfReader(str(path))
    out = []
    for index, page in enumerate(reader.pages):
        height_pt = float(page.mediabox.height)
        fonts = {}
        resources = page["/Resources"].get_object()
        for key, ref in resources.get("/Font", {}).items():
            fonts[key] = _Font(ref.get_object())

        def to_mm(p_user: np.ndarray, ctm: np.ndarray, height_pt: float = height_pt) -> np.ndarray:
            x, y, _ = np.array([p_user[0], p_user[1], 1.0]) @ ctm
            return np.array([x * MM_PER_PT, (height_pt - y) * MM_PER_PT])

        ctm, stack = np.eye(3), []
        width = 1.0
        path: list[list[np.ndarray]] = []
        texts, lines, fills = [], [], []
        font, size, tm = None, 0.0, np.eye(3)
        for operands, op in ContentStream(page.get_contents(), reader).operations:
            if op == b"q":
                stack.append((ctm.copy(), width))
            elif op == b"Q":
                ctm, width = stack.pop()
            elif op == b"cm":
                ctm = _mat(*map(float, operands)) @ ctm
            elif op == b"w":
                width = float(operands[0])
            elif op == b"gs":  # fpdf2's drawing API sets the line width in a graphics state dictionary
                state = resources["/ExtGState"][operands[0]].get_object()
                width = float(state["/LW"]) if "/LW" in state else width
            elif op == b"m":
                path.append([to_mm(np.array(operands, float), ctm)])
            elif op == b"l":
                path[-1].append(to_mm(np.array(operands, float), ctm))
            elif op == b"c":
                path[-1].append(to_mm(np.array(operands[4:6], float), ctm))
            elif op == b"re":
                x, y, w, h = map(float, operands)
                path.append([to_mm(np.array(p), ctm) for p in ((x, y), (x + w, y), (x + w, y + h), (x, y + h))]
                            + [to_mm(np.array((x, y)), ctm)])
            elif op == b"h":
                if path and len(path[-1]) > 1:
                    path[-1].append(path[-1][0])
            elif op in (b"S", b"s"):
                half = 0.5 * width * np.sqrt(abs(np.linalg.det(ctm[:2, :2]))) * MM_PER_PT
                for sub in path:
                    pts = sub + ([sub[0]] if op == b"s" else [])
                    lines += [(np.array([a, b]), half) for a, b in zip(pts[:-1], pts[1:], strict=True)]
                path = []
            elif op in (b"f", b"F", b"f*"):
                fills += [np.array(sub) for sub in path if len(sub) >= 3]
                path = []
            elif op in (b"B", b"B*", b"b", b"b*", b"n"):
                path = []  # face fills (same-colour hairline seams) and clipping paths
            elif op == b"BT":
                tm = np.eye(3)
            elif op == b"Tf":
                font, size = fonts[operands[0]], float(operands[1])
            elif op == b"Td":
                tm = _mat(1, 0, 0, 1, float(operands[0]), float(operands[1])) @ tm
            elif op == b"Tm":
                tm = _mat(*map(float, operands))
            elif op in (b"Tj", b"TJ"):
                assert op == b"Tj", "kerned text (TJ) is not expected"
                texts.append(_text_box(font, size, _raw(operands[0]), tm @ ctm, to_mm))
        out.append(PageDrawing(index, texts, lines, fills))
    return out


def _text_box(font: _Font, size: float, raw: bytes, m: np.ndarray, to_mm) -> TextBox:
    k = size / font.upm
    pen, lo, hi, caps, chars = 0.0, [np.inf, np.inf], [-np.inf, -np.inf], [], []
    for _, ch, adv, box in font.glyphs(raw):
        chars.append(ch)
        if box is not None:
            lo = [min(lo[0], pen + box[0] * k), min(lo[1], box[1] * k)]
            hi = [max(hi[0], pen + box[2] * k), max(hi[1], box[3] * k)]
            if ch.isdigit() or ch.isupper():
                caps.append(box[3] * k)
        pen += adv * k
    corners = [(lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1])]
    poly = np.array([_apply(m, c, to_mm) for c in corners])
    scale = np.sqrt(abs(np.linalg.det(m[:2, :2])))  # text space to points (rotation keeps lengths)
    cap = min(caps) * scale * MM_PER_PT if caps else float("nan")
    return TextBox("".join(chars), poly, cap)


def _apply(m: np.ndarray, p, to_mm) -> np.ndarray:
    x, y, _ = np.array([p[0], p[1], 1.0]) @ m
    return to_mm(np.array([x, y]), np.eye(3))


def overlaps(page: PageDrawing, shrink_mm: float = 0.02) -> list[str]:
    """Every text box that touches another text box, a stroked line (with its width) or a fill outline."""
    boxes = [shapely.Polygon(t.polygon).buffer(-shrink_mm, join_style="mitre") for t in page.texts]
    lines = [shapely.LineString(seg).buffer(half, cap_style="flat") if half > 0 else shapely.LineString(seg)
             for seg, half in page.lines if np.linalg.norm(seg[1] - seg[0]) > 1e-9]
    lines += [shapely.LinearRing(f) for f in page.fills if len(np.unique(np.round(f, 6), axis=0)) >= 3]
    tree_boxes, tree_lines = shapely.STRtree(boxes), shapely.STRtree(lines)
    out = []
    for i, box in enumerate(boxes):
        if box.is_empty:
            continue
        for j in tree_boxes.query(box, predicate="intersects"):
            if j > i:
                out.append(f"page {page.index + 1}: {page.texts[i].text!r} overlaps {page.texts[j].text!r}")
        for j in tree_lines.query(box, predicate="intersects"):
            out.append(f"page {page.index + 1}: {page.texts[i].text!r} crosses a line or tab outline "
                       f"{np.round(np.asarray(lines[j].centroid.coords[0]), 1).tolist()}")
    return out
