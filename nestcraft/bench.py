"""Benchmarks behind `nestcraft bench ...`: plain function calls (no Prefect), timed with perf_counter."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from nestcraft.catalog import load_entry
from nestcraft.sources import resolve_sources
from nestcraft.tolerances import TOL


def load_entry_surfaces(entry_path: Path) -> tuple[object, dict[str, list[tuple[np.ndarray, np.ndarray]]]]:
    """The entry and its shell surfaces per group, read and checked as the load step does."""
    from nestcraft.tasks.input.load import prepare_surface, read_structure

    entry = load_entry(entry_path)
    paths = resolve_sources(entry, Path(entry_path).resolve().parent)  # None for procedural sources
    groups: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for s in entry.structures:
        if s.role != "shell":
            continue
        v, f, _ = read_structure(paths[s.name], s.source.model_dump())
        surf = prepare_surface(v, f, paths[s.name] or f"{entry.name}: {s.name} (procedural)")
        groups.setdefault(s.group_name, []).append((surf.vertices, surf.faces))
    return entry, groups


def approximate_bench(entry_path: Path, faces: int | None = None) -> list[dict]:
    """Approximate every group of an entry; time, faces and errors per group."""
    from nestcraft.tasks.papermesh.approximate import approximate

    entry, groups = load_entry_surfaces(entry_path)
    all_v = np.concatenate([v for parts in groups.values() for v, _ in parts])
    mm_per_unit = entry.options.size_mm / float(np.ptp(all_v, axis=0).max())
    rows = []
    for group, parts in groups.items():
        offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
        v = np.concatenate([p[0] for p in parts])
        f = np.concatenate([p[1] + o for p, o in zip(parts, offsets, strict=True)])
        budget = faces or entry.face_budget(group)
        t0 = time.perf_counter()
        result = approximate(v, f, budget, mm_per_unit, seed=entry.options.seed,
                             tol=dataclasses.replace(TOL, min_edge_mm=entry.min_edge_mm(group)))
        seconds = time.perf_counter() - t0
        s = result.stats
        rows.append({"group": group, "input_faces": len(f), "faces": s.faces, "seconds": seconds,
                     "mean_pct": 100 * s.mean_error / s.bbox_diag, "hausdorff_pct": 100 * s.hausdorff / s.bbox_diag,
                     "min_angle_deg": s.min_angle_deg, "min_edge_mm": s.min_edge_mm})
    return rows


KORPITSCH_S = {"tiger-112": "65", "bunny-128": "103", "moneybox-196": "324", "bunny-348": "976",
               "pooh-392": "957", "moneybox-392": "2200", "gear-508": "fail", "cat-702": "fail",
               "fish-950": "fail", "mannequin-1376": "fail"}  # WSCG 2020, i7 3.3 GHz; fail = not solved


def unfold_bench(folder: Path, seed: int = 0, workers: int = 2, size_mm: float = 175.0, paper: str = "A4",
                 only: list[str] | None = None):
    """Unfold every mesh of a benchmark folder; yields one row per mesh (faces, seconds, cuts, patches, pages).

    Each mesh is scaled so its largest dimension is `size_mm`, unfolded, and laid out at the largest size at
    which its patch fits one page of `paper`.
    """
    from nestcraft.tasks.input.load import prepare_surface, read_mesh
    from nestcraft.tasks.print.layout import layout
    from nestcraft.tasks.unfold.unfolder import unfold

    for path in sorted(Path(folder).glob("*.off")):
        if only and path.stem not in only:
            continue
        v, f = read_mesh(path)
        surface = prepare_surface(v, f, str(path))
        v = surface.vertices - surface.vertices.min(axis=0)
        v *= size_mm / float(np.ptp(v, axis=0).max())
        t0 = time.perf_counter()
        result = unfold(v, surface.faces, path.stem, seed=seed, workers=workers)
        seconds = time.perf_counter() - t0
        net = layout(result.pieces, paper, None, size_mm, seed=seed)
        s = result.stats
        yield {"mesh": path.stem, "faces": len(surface.faces), "seconds": seconds, "cut_edges": s.n_cut_edges,
               "patches": s.n_patches, "pages": len(net.pages), "fits_mm": net.size_mm,
               "korpitsch_s": KORPITSCH_S.get(path.stem, "")}


def takahashi_mesh(path: Path, size_mm: float = 175.0) -> tuple[np.ndarray, np.ndarray]:
    """A benchmark OFF mesh (vertices, faces), moved to the origin corner and scaled so that its largest extent
    is `size_mm`: the frame bench/unfold.py, bench/pagefit.py, bench/print_pdf.py and the tests use."""
    import trimesh

    m = trimesh.load(str(path), force="mesh", process=False)
    v = np.asarray(m.vertices, float)
    return (v - v.min(axis=0)) * (size_mm / np.ptp(v, axis=0).max()), np.asarray(m.faces, np.int64)
