"""Projected textures on the PDF fronts: one raster image per piece, clipped to the patch outline plus bleed.

The image (from `colour_textures`, page frame, `px` mm pixels) is embedded as a JPEG (4:4:4, fixed
quality, so the same image gives the same bytes) inside a clipping path: the union of the patch's faces
grown by the bleed. It is drawn over the face fills and under the tabs, the vector cut lines and the
names, which stay sharp. fpdf2 has no polygon clip, so the path is written with the content-stream
operators `rect_clip` uses (`q ... W* n`, image, `Q`). The SVG sheets embed the same images as PNG under the
same clip (tasks/print/svg.py); the filter previews sample them (`sample`, tasks/print/filter_previews.py).
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from fpdf import FPDF
from PIL import Image

JPEG_QUALITY = 90


@dataclass(frozen=True)
class PieceImage:
    """One piece's texture image: rgb (H, W, 3) uint8, pixel (0, 0)'s top-left corner at (x0, y0) mm, y down,
    `px` mm pixels, shown up to `bleed_mm` past the patch outline."""

    rgb: np.ndarray
    x0: float
    y0: float
    px: float
    bleed_mm: float = 1.0
    covered: np.ndarray | None = None  # (H, W) bool, the pixels of the patch and its bleed (None: all)
    inks: Mapping[str, str] | None = None  # texture name -> ink ("C", "M", "Y") printed on this piece


def image_from_dataset(ds) -> PieceImage:
    """A `texture` artifact (see tasks/projection/step.py, colour_textures) as a PieceImage."""
    covered = ds["covered"].values.astype(bool) if "covered" in ds else None
    inks = dict(ds.attrs["inks"]) if "inks" in ds.attrs else None
    return PieceImage(np.asarray(ds["rgb"].values, np.uint8), float(ds.attrs["x0"]), float(ds.attrs["y0"]),
                      float(ds.attrs["px"]), float(ds.attrs.get("bleed_mm", 1.0)), covered, inks)


def load_images(store, refs: Mapping[str, str] | None) -> dict[str, PieceImage]:
    """Piece name -> PieceImage for the `texture` artifacts `refs` (piece name -> ref)."""
    return {name: image_from_dataset(store.get(ref)) for name, ref in sorted((refs or {}).items())}


def clip_rings(faces_2d: np.ndarray, bleed_mm: float) -> list[np.ndarray]:
    """The rings ((N, 2) float64, page mm) of the patch outline grown by `bleed_mm`: exteriors and holes."""
    tris = shapely.polygons(np.asarray(faces_2d, float))
    area = shapely.union_all(shapely.buffer(tris, 1e-6, join_style="mitre")).buffer(bleed_mm, quad_segs=4)
    polys = getattr(area, "geoms", [area])
    return [np.asarray(r.coords)[:-1] for p in polys if not p.is_empty
            for r in (p.exterior, *p.interiors)]


def sample(image: PieceImage, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The image at page points (P, 2) mm, nearest pixel: (P, 3) uint8 RGB and (P,) bool, on a covered pixel."""
    pts = np.asarray(points, float).reshape(-1, 2)
    H, W = image.rgb.shape[:2]
    col = np.floor((pts[:, 0] - image.x0) / image.px).astype(np.int64)
    row = np.floor((pts[:, 1] - image.y0) / image.px).astype(np.int64)
    ok = (col >= 0) & (col < W) & (row >= 0) & (row < H)
    col, row = np.where(ok, col, 0), np.where(ok, row, 0)
    if image.covered is not None:
        ok &= image.covered[row, col]
    return image.rgb[row, col], ok


def png_bytes(rgb: np.ndarray) -> bytes:
    """PNG of an (H, W, 3) or (H, W) uint8 image, no metadata (same pixels, same bytes)."""
    a = np.ascontiguousarray(rgb, np.uint8)
    buf = io.BytesIO()
    Image.fromarray(a, "RGB" if a.ndim == 3 else "L").save(buf, "PNG", optimize=False, compress_level=6)
    return buf.getvalue()


def jpeg_bytes(rgb: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    """Baseline JPEG of an (H, W, 3) uint8 image, no chroma subsampling, no metadata."""
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb, np.uint8), "RGB").save(buf, "JPEG", quality=quality, subsampling=0,
                                                                     optimize=True)
    return buf.getvalue()


def draw_texture(pdf: FPDF, image: PieceImage, rings: Sequence[np.ndarray]) -> None:
    """Embed `image` at its page position, visible only inside `rings` (even-odd rule)."""
    k, h = pdf.k, pdf.h
    path = []
    for ring in rings:
        pts = [f"{x * k:.2f} {(h - y) * k:.2f}" for x, y in ring]
        path.append(f"{pts[0]} m " + " ".join(f"{p} l" for p in pts[1:]) + " h")
    pdf._out("q " + " ".join(path) + " W* n")  # private: fpdf2 has no public polygon clip
    H, W = image.rgb.shape[:2]
    pdf.image(io.BytesIO(jpeg_bytes(image.rgb)), x=image.x0, y=image.y0, w=W * image.px, h=H * image.px)
    pdf._out("Q")


def draw_textures(pdf: FPDF, piece_names: Sequence[str], faces: Sequence[tuple[int, np.ndarray]],
                  images: Mapping[str, PieceImage] | None) -> None:
    """The texture images of the pieces on one front page (`SheetPlan.piece_names` and `.faces`)."""
    for name, (_, tris) in zip(piece_names, faces, strict=True):
        image = (images or {}).get(name)
        if image is not None:
            draw_texture(pdf, image, clip_rings(tris, image.bleed_mm))
