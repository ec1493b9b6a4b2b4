"""Step g as two cached tasks: rays (hit, depth per printed pixel) apart from their colours.

`project_textures` rasterises every piece of a textured group at print resolution and casts one ray per
pixel at each texture structure; its artifact keeps the raw hit and depth, so a new ink or colour re-runs
only `colour_textures` (and the PDF), while a new mode, depth range or resolution re-runs the rays.

Frames: a piece's `vertices_3d` are print millimetres of the fitted, cut papermesh; structure surfaces are
stored in model millimetres. The build scales the model by `mm_per_unit` (unfold) and lays it out at scale 1
(`layout_pieces` is called with `size_mm == model_extent`); the fit step may have shrunk or pushed an inner
papermesh, and the similarity (uniform scale + shift, least squares over its vertices) from the group's
papermesh to its fitted papermesh is applied to the group's texture structures as well.
"""

from __future__ import annotations

import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import xarray as xr

from nestcraft.caching import step_task
from nestcraft.errors import InputError
from nestcraft.net import Piece, net_from_dataset
from nestcraft.store import Store
from nestcraft.tasks.projection.colour import depth_range, mix_inks, to_uint8
from nestcraft.tasks.projection.raster import Raster, rasterize
from nestcraft.tasks.projection.rays import BACK_MM, MODES, Caster, RayField, back_mm, cast, depth_window, mode_rays
from nestcraft.workers import run_logger

DEFAULT_DPI = 300
BLEED_MM = 1.0  # texture past the cut lines


@dataclass(frozen=True)
class Texture:
    """One texture structure in the frame of the pieces (print mm): its surface, mode and depth range."""

    name: str
    caster: Caster
    mode: str = "inflation"
    near_mm: float | None = None
    far_mm: float | None = None


@dataclass(frozen=True)
class Projection:
    """Raw projection of one piece: its raster and, per texture, hit (T, P) bool and depth (T, P) float32 mm."""

    raster: Raster
    hit: np.ndarray
    depth: np.ndarray


def group_of(piece_name: str) -> str:
    """The group a piece belongs to: `brain/top.2` -> `brain`."""
    return re.split(r"[/.]", piece_name, maxsplit=1)[0]


def similarity(source: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray]:
    """(s, t) minimising |s * source + t - target| over corresponding points (V, 3); identity if they differ."""
    X, Y = np.asarray(source, float), np.asarray(target, float)
    if X.shape != Y.shape or len(X) == 0:
        return 1.0, np.zeros(3)
    Xc, Yc = X - X.mean(axis=0), Y - Y.mean(axis=0)
    s = float((Xc * Yc).sum() / max((Xc * Xc).sum(), np.finfo(float).tiny))
    return s, Y.mean(axis=0) - s * X.mean(axis=0)


def to_piece_frame(vertices: np.ndarray, mm_per_unit: float, fit: tuple[float, np.ndarray] = (1.0, np.zeros(3))
                   ) -> np.ndarray:
    """(V, 3) structure vertices (model mm) in the pieces' print mm, after the fit's move of their group."""
    s, t = fit
    return mm_per_unit * (s * np.asarray(vertices, float) + t)


def project_piece(piece: Piece, textures: Sequence[Texture], dpi: float = DEFAULT_DPI,
                  bleed_mm: float = BLEED_MM, back: float = BACK_MM) -> Projection:
    """Rasterise one piece at `dpi` (with bleed) and cast each texture's rays from its pixels (inflation and
    cube rays from `back` mm outside the paper)."""
    raster = rasterize(piece.faces_2d, dpi, bleed_mm)
    hits, depths, fields = [], [], {}
    for tex in textures:
        kind = "cube" if tex.mode == "cube" else "inflation"  # clipping casts the inflation rays
        if kind not in fields:  # one field per kind, shared by its textures (and their start depths)
            fields[kind] = RayField(*mode_rays(kind, piece.vertices_3d, piece.faces_3d, raster.face, raster.bary))
        start, stop = depth_window(tex.mode, tex.near_mm, tex.far_mm, back)
        hit, depth = cast(tex.caster, fields[kind], None, start, stop)
        hits.append(hit)
        depths.append(depth)
    P = len(raster.rows)
    return Projection(raster, np.array(hits, bool).reshape(-1, P), np.array(depths, np.float32).reshape(-1, P))


def ramp_ranges(specs: Sequence[Mapping], depths: Mapping[str, list[np.ndarray]]) -> dict[str, tuple[float, float]]:
    """Per texture name, the (near, far) depths of its ink ramp: clipping's own window, else the range hit."""
    out = {}
    for spec in specs:
        name = spec["name"]
        if spec.get("mode") == "clipping" and spec.get("far_mm") is not None:
            out[name] = (float(spec.get("near_mm") or 0.0), float(spec["far_mm"]))
        else:
            out[name] = depth_range(depths.get(name, []))
    return out


def colour_piece(hit: np.ndarray, depth: np.ndarray, inks: Sequence[str], ranges: Sequence[tuple[float, float]],
                 base=(1.0, 1.0, 1.0)) -> np.ndarray:
    """(P, 3) uint8 RGB of one piece's pixels: each texture's ink ramp, multiplied (subtractive)."""
    return to_uint8(mix_inks(hit, depth, inks, ranges, base))


def fill_covered(image: np.ndarray, covered: np.ndarray, rgb: np.ndarray) -> None:
    """Write the covered pixels' colours `rgb` (P, 3), in row-major order, into `image` (H, W, 3) where
    `covered` (H, W) is nonzero: what `image[covered.astype(bool)] = rgb` writes, a channel at a time by flat
    index (a boolean mask over two of three axes is the slow path)."""
    on = np.flatnonzero(covered)
    flat = image.reshape(-1, 3)
    if len(on) != len(rgb):
        raise ValueError(f"{len(on)} covered pixels but {len(rgb)} colours")
    for c in range(3):
        flat[on, c] = rgb[:, c]


def _raster_attrs(r: Raster) -> dict:
    return {"x0": r.x0, "y0": r.y0, "px": r.px, "shape": list(r.shape)}


# -- Prefect tasks --------------------------------------------------------------------------------------------
@step_task("project", version="2")
def project_textures(net_ref: str, textures: dict[str, list[dict]], mm_per_unit: float, store_url: str,
                     dpi: int = DEFAULT_DPI, bleed_mm: float = BLEED_MM,
                     frames: dict[str, list[str]] | None = None, pieces: list[str] | None = None) -> dict:
    """Cast every texture of every textured group from each printed pixel of its pieces; store hit and depth.

    textures : group -> [{"name", "ref" (a loaded surface), "mode", "near_mm", "far_mm"}] (no inks: colour is
        the next step's).
    frames : group -> [papermesh ref, fitted ref]: the fit's move of that group, applied to its textures.
    pieces : only these pieces of the groups (net patch names, or the piece a patch belongs to: `brain/top`
        takes its page-split patches too), e.g. one call per piece so that the pieces of a big group run in
        parallel workers (`merge_projections` joins their results); each artifact is the same as in a call
        for the whole group.
    """
    logger = run_logger()
    store = Store(store_url)
    net = net_from_dataset(store.get(net_ref))
    only = None if pieces is None else set(pieces)
    if only is not None and (unknown := only - {n for p in net.pieces for n in (p.name, p.base)}):
        raise InputError(f"no piece(s) {', '.join(sorted(unknown))} in the net", f"project_textures {net_ref}")
    t0 = time.perf_counter()
    refs, created, rays = {}, [], 0
    for group, specs in sorted(textures.items()):
        chosen = [p for p in net.pieces
                  if group_of(p.name) == group and (only is None or p.name in only or p.base in only)]
        if not chosen or not specs:
            continue
        fit = (1.0, np.zeros(3))
        if frames and group in frames:
            a, b = (store.get(r)["vertices"].values for r in frames[group])
            fit = similarity(a, b)
        texs = []
        for spec in specs:
            if spec.get("mode", "inflation") not in MODES:
                raise InputError(f"unknown mode {spec.get('mode')!r} (expected {', '.join(MODES)})",
                                 f"texture {spec['name']!r}")
            surface = store.get(spec["ref"])
            V = to_piece_frame(surface["vertices"].values, mm_per_unit, fit)
            texs.append(Texture(spec["name"], Caster(V, surface["faces"].values), spec.get("mode", "inflation"),
                                spec.get("near_mm"), spec.get("far_mm")))
        for piece in chosen:
            pr = project_piece(piece, texs, dpi, bleed_mm, back_mm(net.size_mm))
            rays += pr.hit.size
            covered = pr.raster.image(np.ones(len(pr.raster.rows), np.uint8))
            ds = xr.Dataset(
                {"covered": (("y", "x"), covered),
                 "hit": (("texture", "pixel"), pr.hit.astype(np.uint8)),
                 "depth": (("texture", "pixel"), pr.depth),
                 "inside": (("pixel",), pr.raster.inside.astype(np.uint8))},
                attrs={"piece": piece.name, "group": group, "page": int(piece.page), "dpi": float(dpi),
                       "bleed_mm": float(bleed_mm), "net": net_ref, **_raster_attrs(pr.raster),
                       "textures": [dict(t) for t in specs]})
            refs[piece.name], new = store.put("projection", ds)
            created += [refs[piece.name]] if new else []
    seconds = time.perf_counter() - t0
    logger.info("projected %d textures onto %d pieces: %d rays in %.2f s (%.2g rays/s) at %d dpi",
                sum(len(s) for s in textures.values()), len(refs), rays, seconds, rays / max(seconds, 1e-9), dpi)
    return {"refs": refs, "created": created,
            "stats": {"rays": rays, "seconds": seconds, "rays_per_s": rays / max(seconds, 1e-9), "dpi": dpi}}


def merge_projections(results: Sequence[Mapping]) -> dict:
    """One `project_textures` result from those of calls on parts of the same groups (e.g. one per piece):
    refs and created joined, rays and seconds summed (seconds: CPU spent, not wall)."""
    refs = {p: r for res in results for p, r in res["refs"].items()}
    rays = sum(res["stats"]["rays"] for res in results)
    seconds = sum(res["stats"]["seconds"] for res in results)
    dpis = {res["stats"]["dpi"] for res in results}
    if len(dpis) > 1:
        raise ValueError(f"merge_projections: results at different resolutions {sorted(dpis)}")
    return {"refs": dict(sorted(refs.items())), "created": [r for res in results for r in res["created"]],
            "stats": {"rays": rays, "seconds": seconds, "rays_per_s": rays / max(seconds, 1e-9),
                      "dpi": dpis.pop() if dpis else DEFAULT_DPI}}


@step_task("colour", version="1")
def colour_textures(projection_refs: dict[str, str], inks: dict[str, str], store_url: str) -> dict:
    """Colour the raw projections: each texture's depths on its ink's ramp (normalised per texture over all
    pieces), inks multiplied; one RGB image per piece, covering the patch and its bleed."""
    logger = run_logger()
    store = Store(store_url)
    raws = {p: store.get(r) for p, r in sorted(projection_refs.items())}
    depths: dict[str, list[np.ndarray]] = {}
    specs: dict[str, dict] = {}
    for ds in raws.values():
        for k, spec in enumerate(ds.attrs["textures"]):
            specs[spec["name"]] = spec
            depths.setdefault(spec["name"], []).append(ds["depth"].values[k])
    missing = sorted(set(specs) - set(inks))
    if missing:
        raise InputError(f"no ink for texture(s) {', '.join(missing)}", "colour_textures")
    ranges = ramp_ranges(list(specs.values()), depths)
    refs, created = {}, []
    for piece, ds in raws.items():
        names = [s["name"] for s in ds.attrs["textures"]]
        rgb = colour_piece(ds["hit"].values, ds["depth"].values, [inks[n] for n in names], [ranges[n] for n in names])
        image = np.full(ds["covered"].shape + (3,), 255, np.uint8)  # white where nothing is covered
        fill_covered(image, ds["covered"].values, rgb)
        out = xr.Dataset({"rgb": (("y", "x", "rgb"), image),
                          "covered": ds["covered"]},
                         attrs={"piece": piece, "projection": projection_refs[piece],
                                **{k: ds.attrs[k] for k in ("page", "x0", "y0", "px", "bleed_mm")},
                                "inks": {n: inks[n] for n in names}, "ranges_mm": {n: list(ranges[n]) for n in names}})
        refs[piece], new = store.put("texture", out)
        created += [refs[piece]] if new else []
    logger.info("coloured %d pieces (%s)", len(refs), ", ".join(f"{n}: {inks[n]}" for n in sorted(specs)))
    return {"refs": refs, "created": created, "ranges_mm": {n: list(r) for n, r in ranges.items()}}
