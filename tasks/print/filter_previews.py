"""Filter previews (PNG): each front sheet as printed and the assembled textured model, unfiltered and as
seen through the red, green and blue filters that reveal the cyan, magenta and yellow inks.

Sheets are drawn at `PREVIEW_DPI` on the page's pixel grid in the order of the PDF front: face fills, the
projected texture images (sampled at each preview pixel centre, shown on their covered pixels: the patch
and its bleed), glue tabs, cut lines. The model is every piece's 3D faces, each face split into n x n
sub-triangles whose colour is the texture at the sub-triangle's centre, found through the face's corners
in `faces_2d` (same face and corner order as `faces_3d`), rendered offscreen (tasks/print/preview.py). A
filter view is one channel of the unfiltered image (`filter_view`): shading multiplies every channel
alike, so the filtered model is the unfiltered render's channel. Same inputs, same bytes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from nestcraft.net import Net, Piece, net_from_dataset
from nestcraft.tasks.print.export import replace_outputs, write_bytes
from nestcraft.tasks.print.pdf import CUT, PALETTE, TAB_FRONT
from nestcraft.tasks.print.sheet import SheetPlan, sheet_plan
from nestcraft.tasks.print.textures import PieceImage, load_images, png_bytes, sample
from nestcraft.tasks.projection.colour import FILTER_OF_INK, FILTERS, filter_view

PREVIEW_DPI = 100  # sheets: about 830 x 1170 px on A4
SUBDIVISION_PER_EXTENT = 250  # model: sub-triangle side about 1/250 of the model's largest dimension
MAX_SUBDIVISION = 48  # at most 48 x 48 sub-triangles per face
MAX_TRIANGLES = 800_000  # the target side grows until the whole model stays under this (llvmpipe memory)
FOLDER = "filters"


def _tint(net: Net, k: int, colours: Mapping[str, str] | None) -> tuple[float, float, float]:
    """A piece's face fill as on the PDF front: the light tint of its colour, else the palette's."""
    colour = (colours or {}).get(net.pieces[k].name)
    if colour:
        rgb = np.array([int(colour.lstrip("#")[i:i + 2], 16) for i in (0, 2, 4)], float) / 255.0
        return tuple(0.55 + 0.45 * rgb)
    return PALETTE[k % len(PALETTE)]


def _rgb255(c) -> tuple[int, int, int]:
    return tuple(int(round(255 * float(v))) for v in c)


def sheet_image(net: Net, page: int, images: Mapping[str, PieceImage] | None = None, dpi: float = PREVIEW_DPI,
                colours: Mapping[str, str] | None = None, plan: SheetPlan | None = None) -> np.ndarray:
    """(H, W, 3) uint8 raster of the front of layout page `page` at `dpi`: fills, textures, tabs, cut lines.

    Pixel (row, col) covers x in [col, col + 1) * 25.4 / dpi mm (y likewise), the texture rasters' grid.
    `plan`: the page's stored plan (`plans.plan_sheets`), whose lines are these; else planned here.
    """
    if plan is None:
        plan = sheet_plan(net, page, labels=False)  # no text is drawn here: the labels' placement is not needed
    k = dpi / 25.4
    W, H = int(round(plan.width * k)), int(round(plan.height * k))

    def xy(points: np.ndarray) -> list[tuple[float, float]]:  # PIL puts pixel centres on integer coordinates
        return [(float(x) * k - 0.5, float(y) * k - 0.5) for x, y in np.asarray(points, float)]

    img = Image.new("RGB", (W, H), (255, 255, 255))
    draw = ImageDraw.Draw(img)
    for piece_index, tris in plan.faces:
        fill = _rgb255(_tint(net, piece_index, colours))
        for tri in tris:
            draw.polygon(xy(tri), fill=fill, outline=fill)
    arr = np.array(img)
    for name in plan.piece_names:
        image = (images or {}).get(name)
        if image is None:
            continue
        h_t, w_t = image.rgb.shape[:2]
        c0, r0 = max(int(np.floor(image.x0 * k)), 0), max(int(np.floor(image.y0 * k)), 0)
        c1 = min(int(np.ceil((image.x0 + w_t * image.px) * k)), W)
        r1 = min(int(np.ceil((image.y0 + h_t * image.px) * k)), H)
        if c1 <= c0 or r1 <= r0:
            continue
        rr, cc = np.mgrid[r0:r1, c0:c1]
        rgb, ok = sample(image, np.stack([(cc.ravel() + 0.5) / k, (rr.ravel() + 0.5) / k], axis=1))
        block = arr[r0:r1, c0:c1].reshape(-1, 3)
        block[ok] = rgb[ok]
        arr[r0:r1, c0:c1] = block.reshape(r1 - r0, c1 - c0, 3)
    img = Image.fromarray(arr)
    draw = ImageDraw.Draw(img)
    for poly in plan.tabs:
        grey = _rgb255((TAB_FRONT,) * 3)
        draw.polygon(xy(poly), fill=grey, outline=grey)
    width = max(1, int(round(CUT["width"] * k)))
    for a, b in plan.cut:
        draw.line(xy(np.array([a, b])), fill=(0, 0, 0), width=width)
    return np.asarray(img, np.uint8)


def subdivision(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A triangle split into n x n congruent sub-triangles, same orientation.

    Returns (K, 3) float64 barycentric points, (T, 3) int64 sub-triangles (rows of those points) and
    (T, 3) float64 barycentric centres of the sub-triangles; T = n * n.
    """
    index, points = {}, []
    for i in range(n + 1):
        for j in range(n + 1 - i):
            index[i, j] = len(points)
            points.append(((n - i - j) / n, i / n, j / n))
    tris = []
    for i in range(n):
        for j in range(n - i):
            tris.append((index[i, j], index[i + 1, j], index[i, j + 1]))
            if i + j < n - 1:
                tris.append((index[i + 1, j], index[i + 1, j + 1], index[i, j + 1]))
    pts, tris = np.array(points, float), np.array(tris, np.int64)
    return pts, tris, pts[tris].mean(axis=1)


def face_subdivisions(pieces: Sequence[Piece], extent: float) -> list[np.ndarray]:
    """Per piece, (F,) int64 number of splits n per face side: sides about extent / SUBDIVISION_PER_EXTENT,
    at most MAX_SUBDIVISION, coarser until the model has at most MAX_TRIANGLES sub-triangles."""
    longest = [np.linalg.norm(np.asarray(p.faces_2d, float) - np.roll(np.asarray(p.faces_2d, float), 1, axis=1),
                              axis=2).max(axis=1) for p in pieces]
    target = max(float(extent), 1e-9) / SUBDIVISION_PER_EXTENT
    while True:
        ns = [np.clip(np.ceil(L / target), 1, MAX_SUBDIVISION).astype(np.int64) for L in longest]
        if sum(int((n * n).sum()) for n in ns) <= MAX_TRIANGLES or all((n == 1).all() for n in ns):
            return ns
        target *= 1.25


def textured_faces(piece: Piece, image: PieceImage | None, n_per_face: np.ndarray,
                   fill=(255, 255, 255)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One piece's 3D faces split per `n_per_face` (F,), each sub-triangle coloured from `image` at its centre.

    Returns vertices (K, 3) float64, faces (T, 3) int64 and colours (T, 3) uint8 (`fill` where the image has
    no pixel, and everywhere without an image).
    """
    V3 = np.asarray(piece.vertices_3d, float)[np.asarray(piece.faces_3d, np.int64)]  # (F, 3, 3)
    F2 = np.asarray(piece.faces_2d, float)  # (F, 3, 2)
    verts, faces, colours, base = [], [], [], 0
    for n in np.unique(n_per_face):
        which = np.flatnonzero(n_per_face == n)
        pts, tris, centres = subdivision(int(n))
        p3 = np.einsum("kb,fbd->fkd", pts, V3[which]).reshape(-1, 3)
        t = (tris[None] + len(pts) * np.arange(len(which))[:, None, None]).reshape(-1, 3) + base
        rgb = np.tile(np.asarray(fill, np.uint8), (len(t), 1))
        if image is not None:
            c2 = np.einsum("tb,fbd->ftd", centres, F2[which]).reshape(-1, 2)
            got, ok = sample(image, c2)
            rgb[ok] = got[ok]
        verts.append(p3)
        faces.append(t)
        colours.append(rgb)
        base += len(p3)
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(colours)


def model_image(net: Net, images: Mapping[str, PieceImage] | None = None,
                colours: Mapping[str, str] | None = None, size: tuple[int, int] = (800, 600)) -> np.ndarray:
    """(H, W, 3) uint8 render of the assembled textured levels, every face coloured from its piece's texture
    image. Only the textured pieces are shown when there are any: an untextured outer level (Colin27's head)
    would hide the textured brain inside it; without textures every piece shows, in its tint."""
    from nestcraft.tasks.print.preview import PreviewMesh, render

    pts = np.concatenate([np.asarray(p.vertices_3d, float) for p in net.pieces])
    extent = float(np.ptp(pts, axis=0).max())
    shown = {p.name for p in net.pieces if p.name in (images or {})} or {p.name for p in net.pieces}
    meshes = []
    for k, (piece, n) in enumerate(zip(net.pieces, face_subdivisions(net.pieces, extent), strict=True)):
        if piece.name not in shown:
            continue
        image = (images or {}).get(piece.name)
        if image is None:
            n = np.ones_like(n)
        V, F, rgb = textured_faces(piece, image, n, fill=_rgb255(_tint(net, k, colours)))
        meshes.append(PreviewMesh(V, F, (1.0, 1.0, 1.0), face_colours=rgb))
    return render(meshes, size)


def filters_for(inks: Mapping[str, str] | None) -> list[str]:
    """The filters to preview: those revealing the given inks (texture name -> ink), else all three."""
    if not inks:
        return list(FILTERS)
    unknown = sorted(set(inks.values()) - set(FILTER_OF_INK))
    if unknown:
        raise ValueError(f"inks: unknown ink(s) {', '.join(unknown)}; expected one of {', '.join(FILTER_OF_INK)}")
    wanted = {FILTER_OF_INK[i] for i in inks.values()}
    return [f for f in FILTERS if f in wanted]


def filter_preview_pngs(net: Net, images: Mapping[str, PieceImage], filters: Sequence[str],
                        colours: Mapping[str, str] | None = None, dpi: float = PREVIEW_DPI,
                        part: str | None = None, plans: Sequence[SheetPlan] | None = None) -> dict[str, bytes]:
    """PNG bytes by file name: `sheet-<n>.png` per layout page and `model.png`, each followed by
    `<stem>-<filter>.png` per filter (`part` "sheets" or "model": only those, e.g. in two workers; `plans`: the
    net's stored sheet plans, else each page is planned here)."""
    out = {}
    views = []
    if part in (None, "sheets"):
        views += [(f"sheet-{page + 1}", lambda page=page: sheet_image(net, page, images, dpi, colours,
                                                                               None if plans is None else plans[page]))
                  for page in range(len(net.pages))]
    if part in (None, "model"):
        views.append(("model", lambda: model_image(net, images, colours)))
    for stem, make in views:
        rgb = make()
        out[f"{stem}.png"] = png_bytes(rgb)
        out.update({f"{stem}-{f}.png": png_bytes(filter_view(rgb, f)) for f in filters})
    return out


def write_filter_previews(net: Net, images: Mapping[str, PieceImage], folder: Path, filters: Sequence[str],
                          colours: Mapping[str, str] | None = None, dpi: float = PREVIEW_DPI) -> list[Path]:
    """`sheet-<n>.png` per layout page and `model.png`, each with `<stem>-<filter>.png` per filter."""
    return [write_bytes(folder / name, data)
            for name, data in filter_preview_pngs(net, images, filters, colours, dpi).items()]


def filter_pngs(store, net_ref: str, texture_refs: Mapping[str, str] | None, *,
                inks: Mapping[str, str] | None = None, colours: Mapping[str, str] | None = None,
                dpi: float = PREVIEW_DPI, part: str | None = None, plans_ref: str | None = None) -> dict[str, bytes]:
    """`filter_preview_pngs` of a build's net and textures (none without textures; `plans_ref`: the net's
    stored sheet plans, `plans.plan_sheets`)."""
    if not texture_refs:
        return {}
    from nestcraft.tasks.print.plans import load_plans

    net = net_from_dataset(store.get(net_ref))
    plans = load_plans(store, plans_ref) if part in (None, "sheets") else None
    return filter_preview_pngs(net, load_images(store, texture_refs), filters_for(inks), colours, dpi, part, plans)


def filter_previews_job(store_url: str, net_ref: str, texture_refs: Mapping[str, str] | None, **kwargs
                        ) -> dict[str, bytes]:
    """`filter_pngs` on the store at `store_url`: what a worker renders while the PDF is printed."""
    from nestcraft.store import Store

    return filter_pngs(Store(store_url), net_ref, texture_refs, **kwargs)


def export_filter_previews(store, net_ref: str, texture_refs: Mapping[str, str] | None, out_dir: Path, *,
                           inks: Mapping[str, str] | None = None, colours: Mapping[str, str] | None = None,
                           dpi: float = PREVIEW_DPI, pngs: Mapping[str, bytes] | None = None) -> list[Path]:
    """The filter previews of a build in `out_dir/filters/` (stale ones that an earlier export wrote go).

    texture_refs : piece name -> `texture` artifact ref, i.e. `colour_textures(...)["refs"]`; none: no
        previews (and an old `filters/` folder is emptied).
    inks : texture name -> ink ("C", "M", "Y"), e.g. the `inks` given to `colour_textures`: only the filters
        revealing those inks are written (None: red, green and blue).
    colours : piece name -> '#rrggbb', the face tints of `print_pdf`, for untextured faces.
    pngs : what `filter_pngs` gave for these arguments (in a worker); else drawn here.
    """
    folder = Path(out_dir) / FOLDER
    if pngs is None:
        pngs = filter_pngs(store, net_ref, texture_refs, inks=inks, colours=colours, dpi=dpi)
    files = [write_bytes(folder / name, data) for name, data in pngs.items()]
    if folder.is_dir():  # only previews an earlier export wrote (and nobody edited) go; a user's own PNG stays
        replace_outputs(folder, "*.png", files)
    return files
