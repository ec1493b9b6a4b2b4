"""Depths to ink: one single-hue sequential ramp per process ink (C, M, Y), subtractive mixing, filter previews.

A texture's ink strength falls linearly from `MAX_INK` at its nearest depth to 0 (white paper) at its
farthest, normalised per texture over every piece it is printed on (so both sides of a cut match and
pieces of one group agree). A miss is white. Inks multiply (subtractive mixing): paper reflects
`base * prod(1 - s_k (1 - ink_k))` per RGB channel.

Coloured filters: a red filter passes only red light, so what one sees through it is the red channel.
Cyan absorbs red (it shows dark), magenta and yellow reflect it (they vanish); a green filter isolates
magenta, a blue one yellow. `filter_view` gives that grey image.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

INKS = {"C": (0.0, 1.0, 1.0), "M": (1.0, 0.0, 1.0), "Y": (1.0, 1.0, 0.0)}  # RGB reflectance of full ink
FILTERS = {"red": 0, "green": 1, "blue": 2}
FILTER_OF_INK = {"C": "red", "M": "green", "Y": "blue"}  # the filter under which an ink alone shows
MAX_INK = 0.85  # strongest ink coverage: names and cut lines stay readable on the darkest texture


def depth_range(depths: Iterable[np.ndarray]) -> tuple[float, float]:
    """(nearest, farthest) finite depth over several arrays; (0, 1) when nothing was hit."""
    lo, hi = np.inf, -np.inf
    for d in depths:
        d = np.asarray(d)  # in its own dtype: the extremes of float32 depths are exact as floats
        d = d[np.isfinite(d)]
        if d.size:
            lo, hi = min(lo, float(d.min())), max(hi, float(d.max()))
    if not np.isfinite(lo):
        return 0.0, 1.0
    return lo, hi if hi > lo else lo + 1.0


def ink_strength(hit: np.ndarray, depth: np.ndarray, near: float, far: float) -> np.ndarray:
    """(...) float32 ink coverage in [0, MAX_INK]: MAX_INK at `near`, 0 at `far` and beyond, 0 on a miss."""
    if not far > near:
        raise ValueError(f"the ramp needs far > near, got {near:g}..{far:g}")
    s = np.clip((far - np.nan_to_num(np.asarray(depth, float), nan=far)) / (far - near), 0.0, 1.0)
    return (MAX_INK * np.where(np.asarray(hit, bool), s, 0.0)).astype(np.float32)


def mix_inks(hits: np.ndarray, depths: np.ndarray, inks: Sequence[str], ranges: Sequence[tuple[float, float]],
             base=(1.0, 1.0, 1.0)) -> np.ndarray:
    """(P, 3) float32 `mix` of the ink layers of textures hit (T, P) at depths (T, P), each on its (near, far)
    ramp: the same products, bit for bit, computed per channel on the pixels each texture hits, since a layer is
    exactly 1 where its texture is missed (strength 0) and in a channel its ink does not absorb."""
    hits, depths = np.asarray(hits, bool), np.asarray(depths)
    rgb = np.empty((3, hits.shape[-1]), np.float32)
    rgb[:] = np.asarray(base, np.float32)[:, None]
    for hit, depth, ink, (near, far) in zip(hits, depths, inks, ranges, strict=True):
        on = np.flatnonzero(hit)
        strength = ink_strength(np.ones(len(on), bool), depth[on], near, far)
        if ink not in INKS:
            raise ValueError(f"unknown ink {ink!r}; expected one of {', '.join(INKS)}")
        for c, absorb in enumerate(1.0 - np.asarray(INKS[ink], np.float32)):
            if absorb != 0:
                rgb[c, on] *= 1.0 - strength * absorb
    return rgb.T


def ink_layer(strength: np.ndarray, ink: str) -> np.ndarray:
    """(..., 3) RGB reflectance of one ink at coverage `strength` (...) on white."""
    if ink not in INKS:
        raise ValueError(f"unknown ink {ink!r}; expected one of {', '.join(INKS)}")
    absorb = 1.0 - np.asarray(INKS[ink], np.float32)
    return 1.0 - np.asarray(strength, np.float32)[..., None] * absorb


def mix(layers: Sequence[np.ndarray], base=(1.0, 1.0, 1.0)) -> np.ndarray:
    """(..., 3) subtractive mix: the product of the ink layers on paper of colour `base`."""
    out = np.asarray(base, np.float32)
    for layer in layers:
        out = out * layer
    return out


def filter_view(rgb: np.ndarray, colour: str) -> np.ndarray:
    """(...) what an RGB image (..., 3) looks like through a red, green or blue filter (grey, 0 = black)."""
    if colour not in FILTERS:
        raise ValueError(f"unknown filter {colour!r}; expected one of {', '.join(FILTERS)}")
    return np.asarray(rgb)[..., FILTERS[colour]]


def to_uint8(rgb: np.ndarray) -> np.ndarray:
    """RGB in [0, 1] to uint8, rounded (deterministic); in one float temporary (the same float32 or float64
    steps as `rint(clip(rgb) * 255)`: a Python float scalar keeps the array's dtype)."""
    out = np.clip(rgb, 0.0, 1.0)
    np.multiply(out, 255.0, out=out)
    np.rint(out, out=out)
    return out.astype(np.uint8)
