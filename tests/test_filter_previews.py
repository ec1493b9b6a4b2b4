"""Filter previews of a textured net (sheets and model, through red, green and blue), the SVG textures
layer and the PDF's ink legend.

The net: a 40 mm icosphere unfolded into one piece on A3, with a cyan ball near its +y side and a magenta
ball near its +x side, projected by the real step tasks (clipping within 20 mm of the surface, so each
ball shows only on its own side).
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import xarray as xr
from PIL import Image

from nestcraft.caching import Journal
from nestcraft.net import net_to_dataset
from nestcraft.store import Store
from nestcraft.tasks.print.filter_previews import export_filter_previews, filters_for, model_image, subdivision
from nestcraft.tasks.print.layout import layout
from nestcraft.tasks.print.pdf import print_pdf, write_pdf
from nestcraft.tasks.print.svg import sheet_svg, write_svgs
from nestcraft.tasks.print.textures import load_images
from nestcraft.tasks.projection.raster import points_3d, rasterize
from nestcraft.tasks.projection.step import colour_textures, project_textures
from tests.conftest import icosphere
from tests.pdf_pages import page_texts
from tests.test_projection import unfolded

RADIUS = 40.0
BALLS = {"vessels": ("C", (0.0, 25.0, 0.0)), "nerve": ("M", (25.0, 0.0, 0.0))}  # texture -> (ink, centre)
INKS = {name: ink for name, (ink, _) in BALLS.items()}
LEGEND = {"ball": [("vessels", "C"), ("nerve", "M")]}


def _surface(V, F) -> xr.Dataset:
    return xr.Dataset({"vertices": (("vertex", "xyz"), np.asarray(V, float)),
                       "faces": (("face", "corner"), np.asarray(F, np.int64))})


@pytest.fixture(scope="module")
def textured(tmp_path_factory):
    """(store, net, net ref, texture refs): the ball on A3 at its own size, cyan and magenta textures."""
    root = tmp_path_factory.mktemp("filters")
    store = Store(root / "store.zarr")
    piece = dataclasses.replace(unfolded(*icosphere(1, RADIUS), "ball"), name="ball")
    net = layout([piece], "A3", size_mm=2 * RADIUS, model_extent=2 * RADIUS)
    net_ref, _ = store.put("net", net_to_dataset(net))
    journal = Journal(store, direct=True)
    specs = []
    for name, (_, centre) in BALLS.items():
        ref, _ = store.put("surface", _surface(*icosphere(3, 10.0, centre)))
        specs.append({"name": name, "ref": ref, "mode": "clipping", "near_mm": 0.0, "far_mm": 20.0})
    raw = journal.run(project_textures, "ball", net_ref=net_ref, textures={"ball": specs}, mm_per_unit=1.0,
                      store_url=store.url, dpi=150)
    col = journal.run(colour_textures, "ball", projection_refs=raw["refs"], inks=INKS, store_url=store.url)
    assert set(col["refs"]) == {"ball"}
    return store, net, net_ref, col["refs"], root


@pytest.fixture(scope="module")
def previews(textured):
    store, net, net_ref, refs, root = textured
    files = export_filter_previews(store, net_ref, refs, root / "out")
    return root / "out" / "filters", files


def _png(path) -> np.ndarray:
    return np.asarray(Image.open(path)).astype(int)


def test_previews_exist_and_are_deterministic(textured, previews):
    store, net, net_ref, refs, root = textured
    folder, files = previews
    names = [f.name for f in files]
    assert names == ["sheet-1.png", "sheet-1-red.png", "sheet-1-green.png", "sheet-1-blue.png",
                     "model.png", "model-red.png", "model-green.png", "model-blue.png"]
    again = export_filter_previews(store, net_ref, refs, root / "again", inks=INKS)
    assert [f.name for f in again] == [n for n in names if not n.endswith("-blue.png")]  # C, M: red, green
    for f in again:
        assert f.read_bytes() == (folder / f.name).read_bytes()  # same inputs, same bytes
    assert export_filter_previews(store, net_ref, {}, root / "again") == []  # no textures: none, stale ones go
    assert not list((root / "again" / "filters").glob("*.png"))
    assert filters_for({"a": "Y"}) == ["blue"]


def _regions(sheet: np.ndarray):
    """Masks of clearly cyan and clearly magenta pixels of an unfiltered sheet (pure: the other ink absent)."""
    r, g, b = sheet[..., 0], sheet[..., 1], sheet[..., 2]
    cyan = (r < 150) & (g > 245) & (b > 245)
    magenta = (g < 150) & (r > 245) & (b > 245)
    return cyan, magenta


def test_filters_reveal_one_ink_each_on_the_sheet(textured, previews):
    _, net, *_ = textured
    folder, _ = previews
    sheet = _png(folder / "sheet-1.png")
    assert sorted(sheet.shape[:2]) == [1169, 1654] and sheet.shape[2] == 3  # A3 at 100 dpi, either way up
    cyan, magenta = _regions(sheet)
    assert cyan.sum() > 500 and magenta.sum() > 500
    red, green, blue = (_png(folder / f"sheet-1-{c}.png") for c in ("red", "green", "blue"))
    assert red.ndim == 2 and red.shape == sheet.shape[:2]
    assert red[cyan].max() < 150 and red[magenta].min() > 245  # red: cyan dark, magenta gone (near white)
    assert green[magenta].max() < 150 and green[cyan].min() > 245  # green: magenta dark, cyan gone
    assert blue[cyan | magenta].min() > 245  # no yellow: the blue filter shows neither
    # each ink sits where its ball is: map the sheet's pixels back onto the sphere through the faces
    piece = net.pieces[0]
    r = rasterize(piece.faces_2d, 100, 0.0)
    rows, cols = r.rows + round(r.y0 / r.px), r.cols + round(r.x0 / r.px)
    p3 = points_3d(piece.vertices_3d, piece.faces_3d, r.face, r.bary)
    for mask, (_, centre) in ((cyan, BALLS["vessels"]), (magenta, BALLS["nerve"])):
        on = mask[rows, cols]
        assert on.sum() > 0.9 * mask.sum()  # (nearly) all of it on the patch
        axis = int(np.argmax(centre))
        assert (p3[on, axis] > 0.5 * RADIUS).all()  # on the side facing its ball
    dark_lines = (sheet.max(axis=2) < 60)
    assert dark_lines.sum() > 1000  # the cut lines are drawn over everything


def test_model_preview_shows_the_inks_and_the_filters_split_them(previews):
    folder, _ = previews
    model = _png(folder / "model.png")
    r, g, b = model[..., 0], model[..., 1], model[..., 2]
    cyan = (g - r > 60) & (b - r > 60)
    magenta = (r - g > 60) & (b - g > 60)
    assert cyan.sum() > 300 and magenta.sum() > 300  # both balls' inks face the camera
    red, green = _png(folder / "model-red.png"), _png(folder / "model-green.png")
    assert np.array_equal(red, r) and np.array_equal(green, g)
    assert red[cyan].mean() + 60 < red[magenta].mean()  # red: cyan darker than magenta
    assert green[magenta].mean() + 60 < green[cyan].mean()


def test_subdivision_tiles_the_triangle():
    for n in (1, 2, 5):
        pts, tris, centres = subdivision(n)
        assert len(tris) == n * n and len(pts) == (n + 1) * (n + 2) // 2
        tri2 = pts[:, 1:]  # (b1, b2) as plane coordinates: the unit right triangle, area 1/2
        e1, e2 = tri2[tris[:, 1]] - tri2[tris[:, 0]], tri2[tris[:, 2]] - tri2[tris[:, 0]]
        area = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        assert np.allclose(area, 0.5 / n**2)  # same orientation, congruent
        assert np.allclose(centres.sum(axis=1), 1.0)


def test_svg_textures_layer(textured, tmp_path):
    store, net, *_ = textured
    refs = textured[3]
    images = load_images(store, refs)
    plain = sheet_svg(net, 0)
    assert plain == sheet_svg(net, 0, images={}) and "inkscape" not in plain and "<image" not in plain
    text = sheet_svg(net, 0, images=images)
    assert text == sheet_svg(net, 0, images=images)  # deterministic
    root = ET.fromstring(text)
    ns = {"s": "http://www.w3.org/2000/svg", "ink": "http://www.inkscape.org/namespaces/inkscape",
          "xlink": "http://www.w3.org/1999/xlink"}
    layers = root.findall("s:g", ns)
    assert [g.get("id") for g in layers][:2] == ["textures", "cut"]  # under the cut and fold layers
    tex = layers[0]
    assert tex.get(f"{{{ns['ink']}}}groupmode") == "layer" and tex.get(f"{{{ns['ink']}}}label") == "textures"
    imgs = tex.findall("s:image", ns)
    assert len(imgs) == len(images) == 1
    href = imgs[0].get(f"{{{ns['xlink']}}}href")
    assert href.startswith("data:image/png;base64,")
    clip = imgs[0].get("clip-path")
    clip_id = clip[len("url(#"):-1]
    assert root.find(f".//s:clipPath[@id='{clip_id}']/s:path", ns) is not None
    paths = write_svgs(net, tmp_path, images=images)
    assert paths[0].read_text() == text
    plain_paths = write_svgs(net, tmp_path / "plain")
    assert plain_paths[0].read_bytes() == plain.encode()  # untextured: unchanged bytes


def _pdf_text(path) -> list[str]:
    return page_texts(path)


def test_pdf_legend_names_each_structure_and_its_filter(textured, tmp_path):
    store, net, net_ref, refs, _ = textured
    images = load_images(store, refs)
    write_pdf(net, tmp_path / "plain.pdf", "ball", images=images)
    write_pdf(net, tmp_path / "legend.pdf", "ball", images=images, ink_legend=LEGEND)
    plain, text = _pdf_text(tmp_path / "plain.pdf"), _pdf_text(tmp_path / "legend.pdf")
    assert "filter" not in (plain[0] + plain[1]).lower()
    legend = next(t for t in text if "Coloured filters" in t)  # the legend page, or its continuation
    rows = {line.split()[1]: line for line in legend.splitlines() if line.split()[:1] in (["cyan"], ["magenta"])}
    assert set(rows) == {"vessels", "nerve"}
    assert "ball" in rows["vessels"] and "red filter" in rows["vessels"]
    assert "ball" in rows["nerve"] and "green filter" in rows["nerve"]
    assert "filter" in text[0].lower()  # the instructions point to the legend
    result = Journal(store, direct=True).run(print_pdf, "ball", net_ref=net_ref, title="ball", store_url=store.url,
                                             texture_refs=refs, ink_legend=LEGEND)
    (tmp_path / "task.pdf").write_bytes(store.get(result["ref"])["pdf"].values.tobytes())
    assert "red filter" in _pdf_text(tmp_path / "task.pdf")[1]


def test_a_users_own_png_in_the_filters_folder_is_kept(textured, tmp_path):
    """Re-exporting removes only previews nestcraft wrote there, never a user's file of the same pattern."""
    store, net, net_ref, refs, root = textured
    folder = tmp_path / "filters"
    folder.mkdir()
    (folder / "my-notes.png").write_bytes(b"not a preview")
    written = export_filter_previews(store, net_ref, refs, tmp_path)
    assert written and all(f.exists() for f in written)
    export_filter_previews(store, net_ref, {}, tmp_path)  # no textures now: the old previews go
    assert not any(f.exists() for f in written)
    assert (folder / "my-notes.png").read_bytes() == b"not a preview"


def test_model_preview_shows_the_textured_levels_not_an_untextured_shell_around_them(textured):
    """An untextured outer piece enclosing the textured ball is left out of the model preview (it would hide
    the textures); the render is that of the textured ball alone."""
    store, net, net_ref, refs, root = textured
    images = load_images(store, refs)
    shell = dataclasses.replace(net.pieces[0], name="shell", vertices_3d=net.pieces[0].vertices_3d * 1.5)
    wrapped = dataclasses.replace(net, pieces=[*net.pieces, shell])
    alone = model_image(net, images)
    assert np.array_equal(model_image(wrapped, images), alone)
    assert not np.array_equal(model_image(wrapped, {}), model_image(net, {}))  # untextured: every piece shows
