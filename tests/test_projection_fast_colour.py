"""Colour per channel on the pixels hit gives the former bytes: `mix_inks` equals the product of whole ink
layers (`mix` of `ink_layer(ink_strength(...))`, the former `colour_piece`) bit for bit, and the colour
step's image holds each covered pixel's RGB where the projection's `covered` grid says (white elsewhere)."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from nestcraft.store import Store
from nestcraft.tasks.projection.colour import depth_range, ink_layer, ink_strength, mix, mix_inks, to_uint8
from nestcraft.tasks.projection.step import colour_piece, colour_textures


def ref_colour(hit, depth, inks, ranges, base=(1.0, 1.0, 1.0)) -> np.ndarray:
    """The former `colour_piece` before `to_uint8`: every ink's whole (P, 3) layer, multiplied."""
    layers = [ink_layer(ink_strength(h, d, lo, hi), ink)
              for h, d, ink, (lo, hi) in zip(hit, depth, inks, ranges, strict=True)]
    return mix(layers, base) * np.ones((hit.shape[1], 1), np.float32)


def textures(T: int, P: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(T, P) hits and float32 depths as a projection stores them: NaN on a miss, some hits before the
    ramp's near end and past its far end, some exactly at them."""
    rng = np.random.default_rng(seed)
    hit = rng.random((T, P)) < 0.6
    depth = rng.uniform(-4.0, 9.0, (T, P)).astype(np.float32)
    depth[:, ::97] = 0.0
    depth[:, 1::97] = 6.0
    return hit, np.where(hit, depth, np.nan).astype(np.float32)


@pytest.mark.parametrize("inks", [["C"], ["M", "Y"], ["C", "M", "Y"], ["Y", "C", "C"], []])
@pytest.mark.parametrize("base", [(1.0, 1.0, 1.0), (0.93, 0.81, 0.66)])
def test_mix_inks_is_the_product_of_whole_layers(inks, base):
    hit, depth = textures(len(inks), 5000, len(inks))
    ranges = [(0.0, 6.0), (-3.0, 7.5), (1.25, 1.5)][:len(inks)]
    got, want = mix_inks(hit, depth, inks, ranges, base), ref_colour(hit, depth, inks, ranges, base)
    assert got.dtype == want.dtype == np.float32 and got.shape == want.shape == (5000, 3)
    assert got.tobytes() == np.ascontiguousarray(want).tobytes()
    assert np.array_equal(colour_piece(hit, depth, inks, ranges, base), to_uint8(want))
    if inks:
        assert (got < np.asarray(base, np.float32)).any()  # some ink shows


def test_mix_inks_refuses_what_the_layers_refused():
    hit, depth = textures(1, 10, 0)
    with pytest.raises(ValueError, match="unknown ink"):
        mix_inks(hit, depth, ["K"], [(0.0, 1.0)])
    with pytest.raises(ValueError, match="far > near"):
        mix_inks(hit, depth, ["C"], [(2.0, 2.0)])


def test_depth_range_is_the_float64_range():
    _, depth = textures(2, 3000, 3)
    with_inf = depth[1].copy()
    with_inf[5] = np.inf
    lo, hi = depth_range([depth[0], with_inf])
    d = np.concatenate([depth[0], with_inf]).astype(float)
    d = d[np.isfinite(d)]
    assert (lo, hi) == (float(d.min()), float(d.max())) and type(lo) is float
    assert depth_range([np.full(4, np.nan, np.float32)]) == (0.0, 1.0)


def test_the_colour_step_image_puts_each_pixel_where_it_was_covered(tmp_path):
    store = Store(tmp_path / "store.zarr")
    rng = np.random.default_rng(4)
    covered = rng.random((23, 31)) < 0.4
    P = int(covered.sum())
    hit, depth = textures(2, P, 5)
    spec = [{"name": "a", "mode": "inflation"}, {"name": "b", "mode": "inflation"}]
    ds = xr.Dataset({"covered": (("y", "x"), covered.astype(np.uint8)),
                     "hit": (("texture", "pixel"), hit.astype(np.uint8)), "depth": (("texture", "pixel"), depth),
                     "inside": (("pixel",), np.ones(P, np.uint8))},
                    attrs={"piece": "g/top", "group": "g", "page": 0, "dpi": 300.0, "bleed_mm": 1.0, "net": "net/x",
                           "x0": 0.0, "y0": 0.0, "px": 0.1, "shape": [23, 31], "textures": spec})
    ref, _ = store.put("projection", ds)
    out = colour_textures.fn(projection_refs={"g/top": ref}, inks={"a": "C", "b": "M"}, store_url=store.url)
    image = store.get(out["refs"]["g/top"])["rgb"].values
    ranges = [tuple(out["ranges_mm"][n]) for n in ("a", "b")]
    want = to_uint8(ref_colour(hit, depth, ["C", "M"], ranges))
    assert image.shape == (23, 31, 3) and image.dtype == np.uint8
    assert np.array_equal(image[covered], want)  # row-major pixel order, as the projection lists them
    assert (image[~covered] == 255).all()
