"""`weld_marched` (tasks/input/volume.py) gives the same arrays as `weld` on marching-cubes output."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage as ndi
from skimage import measure

from nestcraft.geometry.topology import weld
from nestcraft.tasks.input.volume import weld_marched

AFFINES = {
    "identity": np.eye(4),
    "mni-1mm": np.array([[-1.0, 0, 0, 90], [0, 1, 0, -126], [0, 0, 1, -72], [0, 0, 0, 1]]),
    "oblique": np.array([[0.9, 0.2, 0, 3], [-0.1, 1.1, 0.05, -7], [0, 0.3, 2.5, 11], [0, 0, 0, 1]]),
}


def _reference(index_vertices, faces, origin, affine):
    ijk = index_vertices.astype(np.float64) + origin
    return weld(ijk @ affine[:3, :3].T + affine[:3, 3], faces.astype(np.int64))


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("affine", list(AFFINES))
def test_weld_marched_equals_weld(seed, affine, monkeypatch):
    import nestcraft.tasks.input.volume as volume

    def no_weld(*args, **kwargs):
        raise AssertionError("the KD-tree weld ran: the fast path should have been taken")

    monkeypatch.setattr(volume, "weld", no_weld)  # the reference below calls topology.weld directly
    rng = np.random.default_rng(seed)
    field = ndi.gaussian_filter(rng.random((24, 30, 20)), 1.5).astype(np.float32)
    level = float(np.median(field))
    field[np.abs(field - level) < 1e-7] = level + 1e-7  # as `_mesh` nudges samples off the level
    verts, faces, _, _ = measure.marching_cubes(np.pad(field, 1, constant_values=field.min()), level,
                                                allow_degenerate=False)
    origin = np.array([3, -5, 11])
    got_v, got_f = weld_marched(verts, faces, origin, AFFINES[affine])
    want_v, want_f = _reference(verts, faces, origin, AFFINES[affine])
    assert len(got_f) > 100
    np.testing.assert_array_equal(got_v, want_v)
    np.testing.assert_array_equal(got_f, want_f)
    assert got_f.dtype == np.int64


def test_weld_marched_falls_back_when_vertices_may_merge():
    # A vertex exactly on a grid point (no nudge) and a repeated face, unused vertices: weld decides.
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1e-12], [0.5, 0, 1]], np.float32)
    faces = np.array([[0, 1, 2], [3, 1, 2], [2, 1, 0]])
    got = weld_marched(verts, faces, np.zeros(3, int), np.eye(4))
    want = _reference(verts, faces, np.zeros(3, int), np.eye(4))
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)
    assert len(got[1]) == 1  # merged onto one face, the duplicate dropped


def test_weld_marched_drops_repeated_faces_and_unused_vertices_like_weld():
    verts = np.array([[0.5, 0, 0], [0, 0.5, 0], [0, 0, 0.5], [2, 2.5, 2], [0, 3, 0.25]], np.float32)
    faces = np.array([[0, 1, 2], [2, 1, 0], [0, 0, 1], [1, 2, 0]])  # vertex 3 and 4 unused
    got = weld_marched(verts, faces, np.array([1, 2, 3]), AFFINES["mni-1mm"])
    want = _reference(verts, faces, np.array([1, 2, 3]), AFFINES["mni-1mm"])
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)
    assert len(got[0]) == 3 and len(got[1]) == 1
