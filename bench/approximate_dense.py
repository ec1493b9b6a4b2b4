"""Benchmark: papermesh approximation of dense structures (1e5-1e6 faces) to 150 faces.

Run with `nice .venv/bin/python bench/approximate_dense.py [name ...]`; prints one line per case.
Targets (issue): <= 5 s per structure on 2 cores, mean distance <= 1 % and Hausdorff <= 5 % of the
bounding-box diagonal, closed genus 0, no self-intersections, angles >= 10 deg, edges >= 5 mm.
The mean/Hausdorff printed here are re-measured independently of the reported stats, with more samples.
"""

from __future__ import annotations

import sys
import time

import nibabel
import numpy as np
import scipy.ndimage as ndi
from skimage import measure

from nestcraft.meshcheck import mesh_report, papermesh_problems
from nestcraft.shapes import bean, bumpy_sphere
from nestcraft.tasks.papermesh.approximate import approximate, surface_distance
from nestcraft.tasks.papermesh.shrinkwrap import icosphere

TEMPLATES = "/usr/share/mricron/templates"
SEEDS = {"brain": (0, 1, 2, 3), "head": (0, 1)}


def two_spheres(level: int = 7):
    V, F = icosphere(level)
    return np.vstack([V * 30, V * 20 + [60, 0, 0]]), np.vstack([F, F + len(V)])


def _mask_surface(img, mask):
    s = np.pad(ndi.gaussian_filter(mask.astype(float), 1), 2)
    V, F, _, _ = measure.marching_cubes(s, 0.5)
    V = (V - 2) @ img.affine[:3, :3].T + img.affine[:3, 3]
    return V, F.astype(np.int64)


def brain():
    img = nibabel.load(f"{TEMPLATES}/ch2bet.nii.gz")
    return _mask_surface(img, np.asarray(img.dataobj) > 0)


def head():
    img = nibabel.load(f"{TEMPLATES}/ch2.nii.gz")
    m = ndi.binary_closing(np.asarray(img.dataobj) > 25, iterations=2)
    for ax in range(3):
        for i in range(m.shape[ax]):
            sl = [slice(None)] * 3
            sl[ax] = i
            m[tuple(sl)] = ndi.binary_fill_holes(m[tuple(sl)])
    lab, _ = ndi.label(ndi.binary_fill_holes(m))
    return _mask_surface(img, lab == np.argmax(np.bincount(lab.ravel())[1:]) + 1)


CASES = {
    "bumpy7": lambda: bumpy_sphere(7),
    "bumpy8": lambda: bumpy_sphere(8),
    "bean7": lambda: bean(7),
    "two_spheres7": lambda: two_spheres(7),
    "brain": brain,
    "head": head,
}


def main(names: list[str]) -> None:
    for name in names or list(CASES):
        V, F = CASES[name]()
        mpu = 200 / np.ptp(V, axis=0).max()
        for seed in SEEDS.get(name, (0,)):
            t = time.perf_counter()
            a = approximate(V, F, 150, mpu, seed=seed)
            wall = time.perf_counter() - t
            s = a.stats
            mean, haus = surface_distance(V, F, a.vertices, a.faces, n_samples=200_000, seed=seed + 7)
            problems = papermesh_problems(mesh_report(a.vertices, a.faces), mpu)
            print(  # noqa: T201
                f"{name:13s} seed={seed} in={len(F):8d} faces  {wall:5.2f} s  out={s.faces} faces  "
                f"mean={100 * mean / s.bbox_diag:.2f}%  haus={100 * haus / s.bbox_diag:.2f}%  "
                f"(stats {100 * s.mean_error / s.bbox_diag:.2f}%/{100 * s.hausdorff / s.bbox_diag:.2f}%)  "
                f"min_angle={s.min_angle_deg:.1f}  min_edge={s.min_edge_mm:.1f} mm  genus={s.genus}  "
                f"SI={s.self_intersections}  problems={list(problems)}",
                flush=True,
            )


if __name__ == "__main__":
    main(sys.argv[1:])
