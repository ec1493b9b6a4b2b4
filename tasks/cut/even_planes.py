"""Which planes the cut tries first (issue 12): those that cut every child evenly.

A child cut near its tip rests in a shallow bowl of the bottom piece once the lid is lifted, and tilts or rolls
out of it. Colin27's brain at 180 mm: its best-ranked planes left 14-17 % of the thalamus and the left
striatum in the bottom piece (they tilted 12-24 degrees and toppled), while planes tilted 33-44 degrees
towards the back cut all five children at 33 % or more; the cut along one of them stands.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

EVEN_SHARE = 0.3  # planes that cut some child by less than this share of it on one side are tried last


def cut_shares(children: list[tuple[np.ndarray, np.ndarray]], normal: np.ndarray, point: np.ndarray) -> float:
    """The smallest share of a child's extent along `normal` on either side of the plane through `point`."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    c = float(n @ np.asarray(point, float))
    spans = np.array([[float((v @ n).min()), float((v @ n).max())] for v, _ in children])
    return float((np.minimum(c - spans[:, 0], spans[:, 1] - c) / np.maximum(np.ptp(spans, axis=1), 1e-300)).min())


def even_first(D: np.ndarray, children: list[tuple[np.ndarray, np.ndarray]],
               point: np.ndarray | Callable[[np.ndarray], np.ndarray], share: float = EVEN_SHARE) -> list[int]:
    """Indices of the ranked directions in rank order, except that planes cutting some child by less than `share`
    of its extent on one side come after all others (a plane that misses a child keeps its place: it fails at
    once). A child cut near its tip rests in a shallow bowl of the bottom piece once the lid is lifted, and
    tilts or rolls out of it (Colin27's thalamus at 180 mm: 15 % of it in the bowl, tilted 12 to 24 degrees;
    the best planes cut all five children at 33 % or more)."""
    return list(even_order(D, children, point, share))


def even_order(D: np.ndarray, children: list[tuple[np.ndarray, np.ndarray]],
               point: np.ndarray | Callable[[np.ndarray], np.ndarray], share: float = EVEN_SHARE) -> Iterator[int]:
    """`even_first`'s order, each direction judged only when the walk reaches it: a search that has found its
    planes among the first directions never judges the rest (each judgement places the plane, `point(d)`)."""
    later = []
    for i, d in enumerate(D):
        s = cut_shares(children, d, point(d) if callable(point) else point) if np.linalg.norm(d) > 0 else 0.0
        if 0.0 < s < share:
            later.append(i)
        else:
            yield i
    yield from later
