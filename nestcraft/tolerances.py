"""All numeric tolerances in one frozen dataclass, so no bare epsilons are scattered in the code."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    """Geometric tolerances; lengths in millimetres at print scale unless named otherwise."""

    min_angle_deg: float = 10.0  # smallest triangle angle a papermesh may have (slivers cannot be folded)
    min_edge_mm: float = 5.0  # shortest papermesh edge at print scale
    cut_min_edge_mm: float = 2.0  # shortest edge of a cut piece: a rim chord across a small cavity is short;
    # still foldable, and tabs shrink to fit (tasks/unfold/tabs.py)
    clearance_mm: float = 1.0  # gap between an inner papermesh and its parent at print scale
    cavity_fidelity_mm: float = 1.5  # how far a cavity's rim repair may move it from the grown cavity (it only
    # has to hold its child: the keep-outs still guard the child, the outer and the other cavities)
    mean_error_frac: float = 0.01  # symmetric mean distance / bounding-box diagonal
    hausdorff_frac: float = 0.05  # Hausdorff distance / bounding-box diagonal
    edge_length_mm: float = 0.05  # unfolded edge length vs its 3D length, where patches attach or rejoin
    congruence_rel: float = 1e-7  # the net check: an unfolded edge is its 3D length to this share, plus
    congruence_mm: float = 5e-6  # this (a net saved before 1e-9 mm rounding, `nestcraft-net/1`, is off ~3e-6)
    overlap_area_mm2: float = 1e-6  # area below which two 2D polygons are considered touching, not overlapping
    flat_fold_deg: float = 3.0  # folds flatter than this are drawn light
    weld_frac: float = 1e-8  # vertex welding distance / bounding-box diagonal
    geometric_eps: float = 1e-9  # relative epsilon for predicates on unit-scaled coordinates
    search_slack: float = 1e-12  # relative growth of a proven distance bound or search radius, so that
    # rounding never drops a candidate face pair (exact distance kernels)
    parallel_eps: float = 1e-14  # relative cross term below which two segments count as parallel
    boolean_residual_frac: float = 1e-6  # share of an inner solid's volume that may stick out of its outer in
    # a manifold3d boolean (the solids are stored in float32)
    hull_cos_eps: float = 1e-12  # a facet this close to parallel to a ray from the hull's centre never stops it

    def fidelity_misses(self, mean: float, hausdorff: float, diag: float) -> list[str]:
        """The fidelity tolerances an approximation misses, a line each: its mean and Hausdorff distances to
        the structure, against the structure's bounding-box diagonal (all three in one unit)."""
        out = []
        if mean > self.mean_error_frac * diag:
            out.append(f"mean error {mean / diag:.2%} of the diagonal exceeds {self.mean_error_frac:.0%}")
        if hausdorff > self.hausdorff_frac * diag:
            out.append(f"Hausdorff {hausdorff / diag:.2%} of the diagonal exceeds {self.hausdorff_frac:.0%}")
        return out


TOL = Tolerances()
