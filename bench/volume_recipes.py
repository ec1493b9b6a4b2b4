"""Benchmark and check the Colin27 recipe (head > brain > deep nuclei, + lateral ventricles).

Run: `nice .venv/bin/python bench/volume_recipes.py [--explore]`. Needs Debian's mricron-data
(/usr/share/mricron/templates). Writes a markdown report to stdout: per structure faces, genus, closing,
volume (ml) and seconds; nesting residuals (manifold3d volume of inner - outer, 0 = inside) and minimum
clearances (manifold3d min_gap to the outer shell; median by KD-tree to a dense sample of the outer
surface), and for sibling pairs the overlap volume and gap. `--explore` also sweeps closing radii, the
nuclei offset and the ventricle threshold.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from dataclasses import replace
from pathlib import Path

import manifold3d as m3d
import numpy as np
from scipy.spatial import cKDTree

from nestcraft.errors import MeshError
from nestcraft.tasks.input.volume import VolumeSelection, read_volume, volume_surface

TEMPLATES = Path("/usr/share/mricron/templates")
SAMPLES_PER_MM2 = 20  # about 0.2 mm between sample points
MAX_SAMPLES = 1_000_000
GAP_SEARCH_MM = 10.0
MEDIAN_POINTS = 500

BRAIN = VolumeSelection(above=0, fill="3d", closing_mm=3.0)
AAL = {"thalamus_L": 77, "thalamus_R": 78, "caudate_L": 71, "caudate_R": 72,
       "putamen_L": 73, "putamen_R": 74, "hippocampus_L": 37, "hippocampus_R": 38}
# Neighbouring AAL labels touch (gap 0-0.4 mm); a -0.5 mm offset keeps every pair >= 1.1 mm apart.
NUCLEUS_GROW_MM = -0.5


def nuclei(grow_mm: float = NUCLEUS_GROW_MM) -> dict:
    return {name: ("aal.nii.gz", VolumeSelection(labels=(label,), grow_mm=grow_mm)) for name, label in AAL.items()}


RECIPE = {
    "head": ("ch2.nii.gz", VolumeSelection(above=15, fill="slices", closing_mm=6.0)),
    "brain": ("ch2bet.nii.gz", BRAIN),
} | nuclei()
# Lateral ventricles: dark (CSF) voxels at least 10 mm inside the brain, the component nearest a point
# in each lateral ventricle body (MNI mm). Threshold 38: with 35 the left one keeps genus 2-3 and the
# right genus 1 at every closing (0-12 mm); 38 gives genus 0 for closings 0-3 mm on both sides.
VENTRICLE_SEEDS = {"L": (-12.0, -8.0, 18.0), "R": (10.0, -5.0, 18.0)}


def ventricle(side: str, below: float = 38.0, closing_mm: float = 2.0) -> VolumeSelection:
    return VolumeSelection(below=below, inside=BRAIN, inside_margin_mm=10.0, fill="3d",
                           component_at_mm=VENTRICLE_SEEDS[side], closing_mm=closing_mm)


VENTRICLES = {f"ventricle_{side}": ("ch2bet.nii.gz", ventricle(side)) for side in VENTRICLE_SEEDS}
NUCLEI = list(AAL)


def emit(line: str = "") -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def build(recipe: dict) -> dict:
    """name -> (vertices, faces, report, seconds) for every structure of the recipe."""
    volumes, out = {}, {}
    for name, (file, selection) in recipe.items():
        if file not in volumes:
            volumes[file] = read_volume(TEMPLATES / file)
        start = time.perf_counter()
        vertices, faces, report = volume_surface(volumes[file], selection)
        out[name] = (vertices, faces, report, time.perf_counter() - start)
    return out


def manifold(vertices: np.ndarray, faces: np.ndarray) -> m3d.Manifold:
    mesh = m3d.Mesh(vert_properties=vertices.astype(np.float32), tri_verts=faces.astype(np.uint32))
    solid = m3d.Manifold(mesh)
    assert solid.status() == m3d.Error.NoError, solid.status()
    return solid


def surface_sample(vertices: np.ndarray, faces: np.ndarray, seed: int = 0) -> np.ndarray:
    """Vertices plus area-weighted random points on the faces (SAMPLES_PER_MM2): (V + S, 3)."""
    rng = np.random.default_rng(seed)
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    count = int(min(MAX_SAMPLES, SAMPLES_PER_MM2 * area.sum() / 2))
    pick = rng.choice(len(faces), size=count, p=area / area.sum())
    u, v = rng.random((2, count))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    points = a[pick] + u[:, None] * (b[pick] - a[pick]) + v[:, None] * (c[pick] - a[pick])
    return np.vstack([vertices, points])


def clearance(inner: tuple, outer: tuple, inner_solid: m3d.Manifold, outer_solid: m3d.Manifold
              ) -> tuple[float, str, float]:
    """Minimum distance (mm) from the inner surface to the outer one, how it was found, and the median.

    Minimum: exact, by manifold3d's min_gap between the inner solid and the shell (box - outer), when it
    is below GAP_SEARCH_MM; otherwise by KD-tree from every inner vertex to a dense sample of the outer
    surface (overestimates by at most the sample spacing, ~0.2 mm). Median: over MEDIAN_POINTS seeded
    inner vertices by the KD-tree (queries far from a surface are slow, hence few).
    """
    lo, hi = outer[0].min(axis=0) - 5, outer[0].max(axis=0) + 5
    shell = m3d.Manifold.cube(tuple(hi - lo)).translate(tuple(lo)) - outer_solid
    gap, how = inner_solid.min_gap(shell, GAP_SEARCH_MM), "exact"
    tree = cKDTree(surface_sample(outer[0], outer[1]))
    if gap >= GAP_SEARCH_MM:
        gap, how = float(tree.query(inner[0], workers=1)[0].min()), "KD-tree"
    rng = np.random.default_rng(0)
    pick = rng.choice(len(inner[0]), size=min(MEDIAN_POINTS, len(inner[0])), replace=False)
    distance, _ = tree.query(inner[0][pick], workers=1)
    return gap, how, float(np.median(distance))


def table(meshes: dict) -> None:
    emit("| structure | faces | genus | closing mm (tries) | voxels | volume ml | s |")
    emit("|---|---|---|---|---|---|---|")
    for name, (_, faces, report, seconds) in meshes.items():
        emit(f"| {name} | {len(faces):,} | {report.genus} | {report.closing_mm:g} ({report.closing_tries}) "
             f"| {report.voxels:,} | {report.volume_ml:.2f} | {seconds:.2f} |")


def nesting(meshes: dict, pairs: list[tuple[str, str]]) -> None:
    emit("| outer > inner | residual ml (inner - outer) | min clearance mm | median mm (500 pts) | s |")
    emit("|---|---|---|---|---|")
    solids = {name: manifold(v, f) for name, (v, f, _, _) in meshes.items()}
    for outer, inner in pairs:
        start = time.perf_counter()
        residual = (solids[inner] - solids[outer]).volume() / 1000.0
        low, how, mid = clearance(meshes[inner], meshes[outer], solids[inner], solids[outer])
        seconds = time.perf_counter() - start
        emit(f"| {outer} > {inner} | {residual:.4f} | {low:.2f} ({how}) | {mid:.1f} | {seconds:.2f} |")


def siblings(meshes: dict, names: list[str]) -> None:
    emit("Pairs whose bounding boxes are more than 10 mm apart are left out.\n")
    emit("| pair | overlap ml | min gap mm (manifold3d, search 10) |")
    emit("|---|---|---|")
    solids = {name: manifold(*meshes[name][:2]) for name in names}
    for a, b in itertools.combinations(names, 2):
        (lo_a, hi_a), (lo_b, hi_b) = (np.array([meshes[n][0].min(0), meshes[n][0].max(0)]) for n in (a, b))
        box_gap = float(np.linalg.norm(np.maximum(0, np.maximum(lo_a - hi_b, lo_b - hi_a))))
        if box_gap > 10:
            continue  # bounding boxes more than 10 mm apart: not listed
        overlap = (solids[a] ^ solids[b]).volume() / 1000.0
        gap = solids[a].min_gap(solids[b], GAP_SEARCH_MM)
        shown = f"{gap:.2f}" if gap < GAP_SEARCH_MM else f"> {GAP_SEARCH_MM:g}"
        emit(f"| {a} / {b} | {overlap:.4f} | {shown} |")


def explore() -> None:
    """Closing radii the head and brain need from 0 (auto-increase); ventricle thresholds."""
    emit("\n## Exploration: automatic closing from 0 mm (step 1 mm)\n")
    for file, selection in (("ch2.nii.gz", VolumeSelection(above=15, fill="slices")),
                            ("ch2.nii.gz", VolumeSelection(above=15, fill="3d")),
                            ("ch2bet.nii.gz", VolumeSelection(above=0, fill="3d")),
                            ("ch2bet.nii.gz", VolumeSelection(above=0))):
        volume = read_volume(TEMPLATES / file)
        start = time.perf_counter()
        try:
            _, faces, report = volume_surface(volume, selection)
            emit(f"- {file} {selection.describe()} fill={selection.fill}: genus 0 at closing "
                 f"{report.closing_mm:g} mm after {report.closing_tries} tries, {len(faces):,} faces, "
                 f"{report.volume_ml:.0f} ml, {time.perf_counter() - start:.1f} s")
        except Exception as exc:  # report and go on: this is a sweep
            emit(f"- {file} {selection.describe()} fill={selection.fill}: {type(exc).__name__}: {exc} "
                 f"({time.perf_counter() - start:.1f} s)")
    emit("\n## Exploration: head closing radius (fill=slices)\n")
    volume = read_volume(TEMPLATES / "ch2.nii.gz")
    for closing in (0.0, 3.0, 6.0, 8.0):
        start = time.perf_counter()
        _, faces, report = volume_surface(volume, VolumeSelection(above=15, fill="slices", closing_mm=closing))
        emit(f"- closing {closing:g} mm: {len(faces):,} faces, {report.volume_ml:.0f} ml, "
             f"{time.perf_counter() - start:.1f} s")
    emit("\n## Exploration: nuclei without the offset (grow_mm = 0)\n")
    plain = build(nuclei(0.0))
    table(plain)
    emit("")
    siblings(plain, NUCLEI)
    emit("\n## Exploration: lateral ventricles, threshold x closing (auto-increase off)\n")
    volume = read_volume(TEMPLATES / "ch2bet.nii.gz")
    for side, below in itertools.product(VENTRICLE_SEEDS, (35.0, 38.0, 40.0, 45.0)):
        cells = []
        for closing in (0.0, 1.0, 2.0, 3.0):
            selection = replace(ventricle(side, below, closing), max_closing_mm=closing)
            try:
                _, _, report = volume_surface(volume, selection)
                cells.append(f"{closing:g} mm: genus 0, {report.volume_ml:.1f} ml")
            except MeshError as exc:
                cells.append(f"{closing:g} mm: {exc.problem.split(' even')[0].replace('surface has ', '')}")
        emit(f"- {side}, value < {below:g}: " + "; ".join(cells))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--explore", action="store_true")
    args = parser.parse_args()
    total = time.perf_counter()
    grid = {f: read_volume(TEMPLATES / f) for f in ("ch2.nii.gz", "ch2bet.nii.gz", "aal.nii.gz")}
    ref = grid["ch2.nii.gz"]
    same = all(v.data.shape == ref.data.shape and np.array_equal(v.affine, ref.affine) for v in grid.values())
    emit(f"# Colin27 recipe benchmark\n\nch2, ch2bet and aal on the same grid and affine: {same} "
         f"(shape {grid['ch2.nii.gz'].data.shape}, voxel {grid['ch2.nii.gz'].voxel_mm} mm)\n")
    meshes = build(RECIPE)
    ventricles = build(VENTRICLES)
    table(meshes | ventricles)
    emit("\n## Nesting\n")
    nesting(meshes | ventricles, [("head", "brain")] + [("brain", n) for n in NUCLEI + list(ventricles)])
    emit("\n## Sibling pairs (nuclei and ventricles)\n")
    siblings(meshes | ventricles, NUCLEI + list(ventricles))
    if args.explore:
        explore()
    emit(f"\nTotal {time.perf_counter() - total:.1f} s")


if __name__ == "__main__":
    main()
