"""Texture projection (step g): raster, rays per mode, colour ramps and filters, seams, cached tasks, catalog, PDF."""

from __future__ import annotations

import dataclasses
import subprocess
from pathlib import Path

import numpy as np
import pytest
import shapely
import trimesh
import xarray as xr
import yaml
from shapely import Point, Polygon

from nestcraft.caching import Journal
from nestcraft.catalog import load_entry
from nestcraft.errors import CatalogError
from nestcraft.net import Net, Piece, net_to_dataset
from nestcraft.store import Store
from nestcraft.tasks.print.pdf import print_pdf
from nestcraft.tasks.projection.colour import (
    FILTER_OF_INK,
    INKS,
    MAX_INK,
    filter_view,
    ink_layer,
    ink_strength,
    mix,
)
from nestcraft.tasks.projection.raster import barycentric, points_3d, rasterize
from nestcraft.tasks.projection.rays import Caster, cast, cube_rays, cube_sides, depth_window, inflation_rays
from nestcraft.tasks.projection.step import (
    Texture,
    colour_piece,
    colour_textures,
    group_of,
    project_piece,
    project_textures,
    ramp_ranges,
    similarity,
)
from nestcraft.tasks.unfold.unfolder import unfold
from tests.conftest import icosphere


def grid_cube(n: int, size: float) -> tuple[np.ndarray, np.ndarray]:
    """A closed cube of side `size` centred at 0, each side an n x n grid of squares split into two triangles."""
    verts, faces = [], []
    s = np.linspace(-size / 2, size / 2, n + 1)
    for axis in range(3):
        for sign in (1.0, -1.0):
            u, v = [a for a in range(3) if a != axis]
            base = len(verts)
            for i in range(n + 1):
                for j in range(n + 1):
                    p = np.zeros(3)
                    p[axis], p[u], p[v] = sign * size / 2, s[i], s[j]
                    verts.append(p)
            for i in range(n):
                for j in range(n):
                    a, b, c, d = (base + i * (n + 1) + j, base + (i + 1) * (n + 1) + j,
                                  base + (i + 1) * (n + 1) + j + 1, base + i * (n + 1) + j + 1)
                    faces += [(a, b, c), (a, c, d)]
    m = trimesh.Trimesh(np.array(verts), np.array(faces), process=True)
    trimesh.repair.fix_normals(m)
    assert m.is_watertight and m.volume > 0
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def unfolded(V, F, name="piece") -> Piece:
    result = unfold(V, F, name, seed=0, workers=1, max_iterations=400)
    assert len(result.pieces) == 1
    return result.pieces[0]


def sphere_caster(radius: float, centre=(0.0, 0.0, 0.0), subdivisions: int = 4) -> Caster:
    V, F = icosphere(subdivisions, radius, centre)
    return Caster(V, F)


# -- raster ---------------------------------------------------------------------------------------------------
def test_raster_covers_a_triangle_and_its_bleed():
    tri = np.array([[[2.0, 3.0], [22.0, 3.0], [2.0, 13.0]]])  # legs 20 and 10 mm: 100 mm^2
    dpi, bleed = 254.0, 1.0  # 0.1 mm pixels
    r = rasterize(tri, dpi, bleed)
    assert r.px == pytest.approx(0.1)
    assert abs(r.inside.sum() * r.px**2 - 100.0) < 0.5 * (20 + 10 + np.hypot(20, 10)) * r.px  # area within a
    # half-pixel band along the perimeter
    assert r.x0 / r.px == pytest.approx(round(r.x0 / r.px))  # the grid is the page's pixel grid
    outline = Polygon(tri[0])
    centres = r.centres()
    dist = np.array([outline.distance(Point(p)) for p in centres])
    assert (dist[r.inside] < 1e-9).all() and dist.max() <= bleed + r.px
    assert not r.inside[dist > 1e-6].any()
    # every pixel centre within the bleed (less one pixel) of the outline is covered
    H, W = r.shape
    yy, xx = np.mgrid[0:H, 0:W]
    grid = np.stack([r.x0 + (xx.ravel() + 0.5) * r.px, r.y0 + (yy.ravel() + 0.5) * r.px], axis=1)
    near = np.array([outline.distance(Point(p)) <= bleed - r.px for p in grid[::7]])
    covered = r.image(np.ones(len(r.rows), bool), False).ravel()[::7]
    assert covered[near].all()


def test_pixel_to_3d_is_the_face_map_extrapolated_in_the_bleed():
    rng = np.random.default_rng(3)
    tri2 = np.array([[[0.0, 0.0], [12.0, 1.0], [3.0, 9.0]], [[12.0, 1.0], [14.0, 10.0], [3.0, 9.0]]])
    A, b = rng.normal(size=(3, 2)), rng.normal(size=3)  # one affine map of the plane into 3D
    V = np.array([A @ p + b for p in [tri2[0, 0], tri2[0, 1], tri2[0, 2], tri2[1, 1]]])
    F = np.array([[0, 1, 2], [1, 3, 2]])
    r = rasterize(tri2, 300, 1.0)
    P = points_3d(V, F, r.face, r.bary)
    assert np.allclose(P, r.centres() @ A.T + b, atol=1e-9)
    assert np.allclose(r.bary.sum(axis=1), 1.0)
    assert (r.bary[r.inside] >= -1e-9).all() and (r.bary[~r.inside] < 0).any(axis=1).all()
    counts = np.bincount(r.rows.astype(np.int64) * r.shape[1] + r.cols)
    assert counts.max() == 1  # a pixel samples one face only
    pts = np.array([[1.0, 1.0], [5.0, 5.0]])
    assert np.allclose(barycentric(pts, tri2[[0, 0]]) @ tri2[0], pts)


# -- rays -----------------------------------------------------------------------------------------------------
def test_inflation_rays_are_continuous_and_point_inward():
    V, F = icosphere(2, 30.0)
    face = np.repeat(np.arange(len(F)), 3)
    bary = np.tile(np.eye(3), (len(F), 1))  # each face's three corners
    origins, dirs = inflation_rays(V, F, face, bary)
    assert np.allclose(origins, V[F].reshape(-1, 3))
    radial = -origins / np.linalg.norm(origins, axis=1, keepdims=True)
    assert np.degrees(np.arccos(np.clip((dirs * radial).sum(axis=1), -1, 1))).max() < 2.0
    by_vertex = {}
    for v, d in zip(F.ravel(), dirs, strict=True):  # one direction per vertex, whichever face asks
        assert np.allclose(by_vertex.setdefault(v, d), d, atol=1e-12)


def test_cube_rays_take_the_best_matching_side():
    V, F = grid_cube(2, 40.0)
    sides = cube_sides(V, F)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    assert np.allclose(np.abs(n).max(axis=1), np.abs(n[np.arange(len(F)), sides // 2]))
    face = np.arange(len(F))
    origins, dirs = cube_rays(V, F, face, np.full((len(F), 3), 1 / 3))
    axis = sides // 2
    assert np.allclose(np.abs(origins[face, axis]), 20.0) and np.allclose(np.abs(dirs).sum(axis=1), 1.0)
    assert (np.sign(origins[face, axis]) == -np.sign(dirs[face, axis])).all()  # into the box


def test_cast_depth_misses_and_sections():
    caster = sphere_caster(10.0, subdivisions=5)
    o = np.array([[-30.0, 0, 0], [-30.0, 0, 0], [-30.0, 15.0, 0], [-5.0, 0, 0]])
    d = np.array([[1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0]])
    hit, depth = cast(caster, o[:1], d[:1], 0.0, np.inf)
    assert hit[0] and depth[0] == pytest.approx(20.0, abs=0.01)
    hit, depth = cast(caster, o, d, 0.0, 19.0)  # stops short of the sphere: a miss
    assert not hit[:3].any() and np.isnan(depth[:3]).all()
    assert hit[3] and depth[3] == 0.0  # starts inside: the section, at the start depth
    hit, depth = cast(caster, o[:1], d[:1], 25.0, 40.0)  # clipped: the ray starts at 25 mm, inside the ball
    assert hit[0] and depth[0] == 25.0
    with pytest.raises(ValueError, match="near_mm < far_mm"):
        depth_window("clipping", 5.0, 3.0)


# -- projection geometry --------------------------------------------------------------------------------------
SIDE, RADIUS, DPI = 60.0, 10.0, 100.0  # a 60 mm cube of 3 x 3 squares per side, a 10 mm ball in the middle


@pytest.fixture(scope="module")
def cube_piece() -> Piece:
    return unfolded(*grid_cube(3, SIDE), "cube")


def test_cube_mode_projects_a_disc_on_each_side(cube_piece):
    pr = project_piece(cube_piece, [Texture("ball", sphere_caster(RADIUS), "cube")], dpi=DPI, bleed_mm=0.0)
    r = pr.raster
    origins, _ = cube_rays(cube_piece.vertices_3d, cube_piece.faces_3d, r.face, r.bary)
    sides = cube_sides(cube_piece.vertices_3d, cube_piece.faces_3d)[r.face]
    hit = pr.hit[0]
    for side in range(6):
        on = sides == side
        axis = side // 2
        radial = np.linalg.norm(np.delete(origins[on], axis, axis=1), axis=1)  # from the side's centre
        assert hit[on].any()
        assert radial[hit[on]].max() == pytest.approx(RADIUS, abs=2 * r.px)
        assert radial[~hit[on]].min() == pytest.approx(RADIUS, abs=2 * r.px)
        assert np.allclose(pr.depth[0][on & hit].min(), SIDE / 2 - RADIUS, atol=0.05)
    tri = cube_piece.vertices_3d[cube_piece.faces_3d]
    for f in range(len(tri)):  # faces whose square keeps off the disc see nothing
        a = cube_sides(cube_piece.vertices_3d, cube_piece.faces_3d)[f] // 2
        nearest = Polygon(np.delete(tri[f], a, axis=1)).distance(Point(0.0, 0.0))
        if nearest > RADIUS + 2 * r.px:
            assert not hit[r.face == f].any()


def test_clipping_shows_only_the_depth_window(cube_piece):
    ball = sphere_caster(RADIUS)
    depth_to_ball = SIDE / 2 - RADIUS  # 20 mm below the middle of each side
    shallow = project_piece(cube_piece, [Texture("ball", ball, "clipping", 0.0, depth_to_ball - 5)], dpi=50)
    assert not shallow.hit.any()
    deep = project_piece(cube_piece, [Texture("ball", ball, "clipping", 0.0, depth_to_ball + 5)], dpi=50)
    assert deep.hit.any() and np.nanmin(deep.depth) >= depth_to_ball - 0.05
    cut = project_piece(cube_piece, [Texture("ball", ball, "clipping", depth_to_ball + 2, 40.0)], dpi=50)
    section = cut.depth[cut.hit] == depth_to_ball + 2  # the ball cut open at near_mm: its section, full ink
    assert section.sum() > 100 and (cut.depth[cut.hit] >= depth_to_ball + 2).all()


def test_both_sides_of_every_cut_edge_show_the_same_colours():
    V, F = icosphere(1, 40.0)
    piece = unfolded(V, F, "ball")
    egg = trimesh.creation.icosphere(4, radius=1.0)
    egg.vertices = egg.vertices * [22.0, 15.0, 10.0] + [6.0, -4.0, 3.0]  # off centre: depths vary everywhere
    tex = [Texture("egg", Caster(egg.vertices, egg.faces), "inflation")]
    pr = project_piece(piece, tex, dpi=150, bleed_mm=1.0)
    ranges = ramp_ranges([{"name": "egg", "mode": "inflation"}], {"egg": [pr.depth[0]]})
    rgb = pr.raster.image(colour_piece(pr.hit, pr.depth, ["C"], [ranges["egg"]]), 0).astype(int)
    covered = pr.raster.image(np.ones(len(pr.raster.rows), bool), False)
    r, diffs = pr.raster, []
    F3, F2 = np.asarray(piece.faces_3d), np.asarray(piece.faces_2d)
    for a, b in np.asarray(piece.cuts):
        sides = []
        for f in np.flatnonzero(np.isin(F3, [a, b]).sum(axis=1) == 2):
            ia, ib = int(np.flatnonzero(F3[f] == a)[0]), int(np.flatnonzero(F3[f] == b)[0])
            sides.append((F2[f, ia], F2[f, ib]))
        assert len(sides) == 2
        for t in np.linspace(0.05, 0.95, 19):
            px = [np.floor(((pa + t * (pb - pa)) - (r.x0, r.y0)) / r.px).astype(int) for pa, pb in sides]
            assert all(covered[y, x] for x, y in px)  # the bleed covers the pixels along the cut line
            diffs.append(np.abs(rgb[px[0][1], px[0][0]] - rgb[px[1][1], px[1][0]]).max())
    diffs = np.array(diffs)
    # corresponding points differ by at most a pixel's offset: the ramp changes < 3 % of full ink per pixel here
    assert len(diffs) > 100 and diffs.max() <= 8 and diffs.mean() < 2


# -- colour ---------------------------------------------------------------------------------------------------
def test_ramp_nearer_is_stronger_white_at_the_far_end():
    depth = np.array([0.0, 5.0, 10.0, 12.0, np.nan])
    hit = np.array([True, True, True, True, False])
    s = ink_strength(hit, depth, 0.0, 10.0)
    assert s[0] == pytest.approx(MAX_INK) and s[1] == pytest.approx(MAX_INK / 2) and (s[2:] == 0).all()
    for ink, rgb in INKS.items():
        layer = ink_layer(s, ink)
        assert np.allclose(layer[2:], 1.0)  # white paper
        assert np.allclose(layer[0], 1.0 - MAX_INK * (1.0 - np.array(rgb)))
        assert (np.diff(layer[:3], axis=0) >= 0).all()  # one hue, monotone


def test_filters_isolate_one_ink_each():
    V, F = grid_cube(3, SIDE)
    piece = unfolded(V, F, "cube")
    balls = {"C": sphere_caster(8.0, (-15.0, 0.0, 0.0)), "M": sphere_caster(8.0, (0.0, 0.0, 10.0)),
             "Y": sphere_caster(8.0, (15.0, 5.0, -5.0))}
    pr = project_piece(piece, [Texture(k, c, "inflation") for k, c in balls.items()], dpi=50)
    ranges = ramp_ranges([{"name": k} for k in balls], {k: [pr.depth[i]] for i, k in enumerate(balls)})
    inks = list(balls)
    layers = {k: ink_layer(ink_strength(pr.hit[i], pr.depth[i], *ranges[k]), k) for i, k in enumerate(inks)}
    everything = mix(list(layers.values()))
    assert np.allclose(everything, colour_piece(pr.hit, pr.depth, inks, [ranges[k] for k in inks]) / 255, atol=0.003)
    for ink, layer in layers.items():
        view = filter_view(everything, FILTER_OF_INK[ink])
        assert np.array_equal(view, filter_view(layer, FILTER_OF_INK[ink]))  # only that ink shows through it
        assert view.min() < 1 - 0.8 * MAX_INK and view.max() == 1.0  # and keeps its contrast
        for other in set(inks) - {ink}:
            assert np.ptp(filter_view(layer, FILTER_OF_INK[other])) == 0  # while it vanishes under the others


# -- frames ---------------------------------------------------------------------------------------------------
def test_similarity_undoes_a_shrink_about_the_centroid():
    V, _ = icosphere(2, 30.0, (5.0, 1.0, -2.0))
    c = V.mean(axis=0)
    s, t = similarity(V, c + 0.8 * (V - c) + [1.0, 0, 0])
    assert s == pytest.approx(0.8) and np.allclose(s * V + t, c + 0.8 * (V - c) + [1.0, 0, 0])
    assert group_of("brain/top.2") == "brain" and group_of("thalamus") == "thalamus"


# -- cached tasks ---------------------------------------------------------------------------------------------
def _surface(V, F) -> xr.Dataset:
    return xr.Dataset({"vertices": (("vertex", "xyz"), np.asarray(V, float)),
                       "faces": (("face", "corner"), np.asarray(F, np.int64))})


def test_an_ink_re_runs_only_colouring_a_mode_re_runs_the_rays(prefect_harness, tmp_path, cube_piece):
    store = Store(tmp_path / "store.zarr")
    net = Net(pages=[(297.0, 420.0)], pieces=[dataclasses.replace(cube_piece, name="box/top")])
    net_ref, _ = store.put("net", net_to_dataset(net))
    ball_ref, _ = store.put("surface", _surface(*icosphere(3, 5.0, (0.0, 0.0, float(tmp_path.stat().st_ino % 7)))))
    journal = Journal(store)

    def build(ink: str, mode: str):
        tex = {"box": [{"name": "ball", "ref": ball_ref, "mode": mode, "near_mm": None, "far_mm": None}]}
        raw = journal.run(project_textures, "box", net_ref=net_ref, textures=tex, mm_per_unit=2.0,
                          store_url=store.url, dpi=60)
        col = journal.run(colour_textures, "box", projection_refs=raw["refs"], inks={"ball": ink},
                          store_url=store.url)
        return raw, col

    raw_c, col_c = build("C", "inflation")
    raw_m, col_m = build("M", "inflation")
    assert [r.cached for r in journal.records] == [False, False, True, False]
    assert raw_c["refs"] == raw_m["refs"] and col_c["refs"] != col_m["refs"]
    cyan, magenta = (store.get(c["refs"]["box/top"])["rgb"].values for c in (col_c, col_m))
    assert (cyan[..., 0] < 255).any() and (cyan[..., 1:] == 255).all()  # cyan absorbs red only
    assert (magenta[..., 1] < 255).any() and (magenta[..., [0, 2]] == 255).all()
    raw = store.get(raw_c["refs"]["box/top"])
    assert 0 < raw["hit"].values.sum() < raw["hit"].size  # mm_per_unit 2: a 10 mm ball, seen from the 60 mm cube
    build("M", "cube")
    assert [r.cached for r in journal.records[-2:]] == [False, False]
    pdf = journal.run(print_pdf, "box", net_ref=net_ref, title="box", store_url=store.url,
                      texture_refs=col_m["refs"])
    data = store.get(pdf["ref"])["pdf"].values.tobytes()
    assert pdf["pages"] == 4 and data.count(b"/DCTDecode") == 1  # one image, on the front
    a_ref, _ = store.put("surface", _surface(*grid_cube(3, SIDE)))  # the fit shrank this group to half size
    b_ref, _ = store.put("surface", _surface(grid_cube(3, SIDE)[0] * 0.5, grid_cube(3, SIDE)[1]))
    tex = {"box": [{"name": "ball", "ref": ball_ref, "mode": "inflation", "near_mm": None, "far_mm": None}]}
    shrunk = journal.run(project_textures, "box", net_ref=net_ref, textures=tex, mm_per_unit=2.0,
                         store_url=store.url, dpi=60, frames={"box": [a_ref, b_ref]})
    hits = [store.get(r["refs"]["box/top"])["hit"].values.sum() for r in (raw_m, shrunk)]
    assert 0 < hits[1] < hits[0] / 2  # the ball shrank with its group: a quarter of the area, less the rim


# -- catalog --------------------------------------------------------------------------------------------------
def _entry(tmp_path, textures: list[dict], shell: dict | None = None) -> Path:
    ball = {"procedural": "ellipsoid", "radii_mm": [30, 30, 30]}
    small = {"procedural": "ellipsoid", "radii_mm": [5, 5, 5]}
    doc = {"name": "tex", "title": "t", "provenance": "p", "licence": "CC0", "procedural": True,
           "structures": [{"name": "skin", "source": ball, **(shell or {})}]
           + [{"name": f"t{k}", "source": small, "group": "skin", "role": "texture", **t}
              for k, t in enumerate(textures)]}
    path = tmp_path / "tex.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.mark.parametrize("textures, shell, message", [
    ([{"ink": "C"}, {"ink": "M"}, {"ink": "Y"}], {"detail": True, "ink": "C"},
     r"group 'skin' has 4 textures \(skin, t0, t1, t2\); at most 3"),
    ([{"ink": "C"}, {"ink": "c"}], None, r"structures\[2\]\.ink: C is already the ink of 't0' on group 'skin'"),
    ([{"ink": "C", "mode": "sideways"}], None, r"structures\[1\]\.mode: Input should be 'inflation', 'clipping'"),
    ([{"ink": "C", "mode": "clipping", "near_mm": 5, "far_mm": 3}], None,
     r"structures\[1\]: `near_mm`..`far_mm` is an empty or negative depth range \(5 to 3 mm\)"),
    ([{"ink": "C", "mode": "clipping", "near_mm": -1, "far_mm": 3}], None,
     r"structures\[1\]\.near_mm: Input should be greater than or equal to 0"),
    ([{"ink": "C", "mode": "clipping"}], None, r"structures\[1\]: `far_mm` is required with `mode: clipping`"),
    ([{"ink": "C", "far_mm": 3}], None, r"structures\[1\]: `far_mm` applies only to `mode: clipping`"),
    ([{}], None, r"structures\[1\]: `ink` is required on a texture"),
    ([], {"ink": "C"}, r"structures\[0\]: `ink` applies only to `role: texture` or a shell with `detail: true`"),
    ([{"ink": "Q"}], None, r"structures\[1\]\.ink: Input should be 'C', 'M' or 'Y'"),
])
def test_bad_texture_fields_are_one_line_errors(tmp_path, textures, shell, message):
    path = _entry(tmp_path, textures, shell)
    with pytest.raises(CatalogError, match=message) as err:
        load_entry(path)
    assert "\n" not in str(err.value) and str(err.value).startswith(str(path))


def test_texture_fields_and_defaults(tmp_path):
    entry = load_entry(_entry(tmp_path, [{"ink": "m"}, {"ink": "Y", "mode": "clipping", "far_mm": 4}],
                              {"detail": True, "ink": "C", "mode": "cube"}))
    assert [(s.name, s.ink, s.projection_mode) for s in entry.textures("skin")] == \
        [("skin", "C", "cube"), ("t0", "M", "inflation"), ("t1", "Y", "clipping")]
    assert entry.options.dpi == 300 and entry.options.bleed_mm == 1.0


def test_catalog_validate_exits_2_on_a_bad_texture(tmp_path):
    from typer.testing import CliRunner

    from nestcraft.cli import app

    _entry(tmp_path, [{"ink": "C"}, {"ink": "C"}])
    result = CliRunner().invoke(app, ["catalog", "validate", str(tmp_path)])
    assert result.exit_code == 2 and "structures[2].ink" in result.output


# -- PDF ------------------------------------------------------------------------------------------------------
def test_front_carries_the_texture_clipped_to_the_patch_under_the_lines(tmp_path, cube_piece):
    from PIL import Image

    from nestcraft.tasks.print.layout import layout
    from nestcraft.tasks.print.pdf import write_pdf
    from nestcraft.tasks.print.textures import image_from_dataset

    scale = 0.75  # the 60 mm cube's net fits A3 up to 53 mm
    net = layout([dataclasses.replace(cube_piece, name="box")], "A3", size_mm=scale * SIDE, model_extent=SIDE)
    piece = net.pieces[0]
    radius = scale * 0.45 * SIDE  # a disc over most of each side, crossed by cut lines
    pr = project_piece(piece, [Texture("ball", sphere_caster(radius), "cube")], dpi=150, bleed_mm=1.0)
    rgb = colour_piece(pr.hit, pr.depth, ["M"], [(0.0, 1000.0)])  # a long ramp: discs of nearly full ink
    image = pr.raster.image(rgb, 255)
    ds = xr.Dataset({"rgb": (("y", "x", "rgb"), image)},
                    attrs={"x0": pr.raster.x0, "y0": pr.raster.y0, "px": pr.raster.px, "bleed_mm": 1.0})
    paths = [tmp_path / f"{k}.pdf" for k in range(2)]
    for path in paths:
        write_pdf(net, path, "tex", legend=False, images={"box": image_from_dataset(ds)})
    assert paths[0].read_bytes() == paths[1].read_bytes()  # same net, same bytes
    assert paths[0].stat().st_size < 2_000_000
    subprocess.run(["pdftoppm", "-r", "150", "-f", "1", "-l", "2", "-png", str(paths[0]), str(tmp_path / "p")],
                   check=True)
    front, back = (np.asarray(Image.open(f).convert("RGB")).astype(int) for f in sorted(tmp_path.glob("p-*.png")))
    magenta = (front[..., 1] < 120) & (front[..., 0] > 180) & (front[..., 2] > 180)
    px_mm = 25.4 / 150
    assert abs(magenta.sum() * px_mm**2 - 6 * np.pi * radius**2) < 0.1 * 6 * np.pi * radius**2  # six discs
    outline = shapely.union_all(shapely.polygons(piece.faces_2d)).buffer(1e-6)
    ys, xs = np.nonzero(magenta)
    pts = shapely.points((xs + 0.5) * px_mm, (ys + 0.5) * px_mm)
    assert shapely.contains(outline.buffer(1.0 + 2 * px_mm), pts).all()  # nothing beyond patch and bleed
    whole = shapely.union_all([outline] + [shapely.Polygon(t.polygon) for t in piece.tabs])
    line = np.asarray(shapely.get_coordinates(shapely.segmentize(whole.exterior, 0.5)))  # the cut line, sampled
    ij = np.floor(line / px_mm).astype(int)
    on_disc = [(i, j) for i, j in ij if magenta[j - 6:j + 7, i - 6:i + 7].any()]
    dark = [front[j - 1:j + 2, i - 1:i + 2].max(axis=2).min() for i, j in on_disc]
    assert len(on_disc) > 10 and np.mean(np.array(dark) < 90) > 0.9  # the cut line is drawn over the texture
    assert not ((back[..., 1] < 120) & (back[..., 0] > 180)).any()  # the back is unchanged: no texture


def test_rays_start_behind_the_paper_in_proportion_to_the_print_size():
    """A structure poking out of its papermesh by a share of the model shows at every print size: the rays'
    start behind the paper scales with the size (3 mm at 85 mm), never below BACK_MM."""
    from nestcraft.tasks.projection.rays import BACK_MM, back_mm, depth_window

    assert back_mm(85.0) == pytest.approx(3.0)
    assert back_mm(180.0) == pytest.approx(3.0 * 180.0 / 85.0)
    assert back_mm(20.0) == BACK_MM and back_mm(None) == BACK_MM
    assert depth_window("inflation", back=back_mm(180.0)) == (-back_mm(180.0), np.inf)
    assert depth_window("cube", back=back_mm(180.0))[0] == -back_mm(180.0)
    assert depth_window("clipping", 1.0, 4.0, back=back_mm(180.0)) == (1.0, 4.0)  # clipping starts at near_mm
