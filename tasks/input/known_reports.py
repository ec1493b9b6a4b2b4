"""Mesh reports already taken in this process, found again by the bytes of the surface they describe.

`volume_surface` checks its genus-0 surface with `mesh_report` (the full input report) and `prepare_surface`
needs that same report for the same arrays a moment later: the second `mesh_report` (1.9 CPU s on Colin27's
372 k-face head) is looked up here instead. The key is a sha256 of the vertices' and faces' dtypes, shapes
and bytes (0.01 s on the head), so a surface changed in between, or any other surface, is never matched:
a report is a function of exactly those bytes.
"""

from __future__ import annotations

import hashlib

import numpy as np

from nestcraft.meshcheck import MeshReport

MAX_KEPT = 4  # a load reads one surface and prepares it at once; a few spare entries cost nothing

_REPORTS: dict[str, MeshReport] = {}


def surface_key(vertices: np.ndarray, faces: np.ndarray) -> str:
    """sha256 of a surface as `mesh_report` reads it: (V, 3) float64 vertices and (F, 3) int64 faces."""
    h = hashlib.sha256()
    for a in (np.asarray(vertices, np.float64).reshape(-1, 3), np.asarray(faces, np.int64).reshape(-1, 3)):
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape};".encode())
        h.update(a.view(np.uint8).reshape(-1))
    return h.hexdigest()


def remember(vertices: np.ndarray, faces: np.ndarray, report: MeshReport) -> None:
    """Keep `report` (= `mesh_report(vertices, faces)`) for these bytes; the oldest of `MAX_KEPT` goes."""
    key = surface_key(vertices, faces)
    _REPORTS.pop(key, None)
    while len(_REPORTS) >= MAX_KEPT:
        _REPORTS.pop(next(iter(_REPORTS)))
    _REPORTS[key] = report


def recall(vertices: np.ndarray, faces: np.ndarray) -> MeshReport | None:
    """The report remembered for a surface with exactly these bytes, else None."""
    if not _REPORTS:
        return None
    return _REPORTS.get(surface_key(vertices, faces))
