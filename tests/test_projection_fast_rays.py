"""Casting from a shared ray field gives the former bytes: hit and depth equal bit for bit to the former
`cast` (kept here as the reference) for inflation, clipping and cube windows, in chunks or not, with rays
starting inside, outside and missing the structure."""

from __future__ import annotations

import numpy as np
import pytest

from nestcraft.tasks.projection import rays
from nestcraft.tasks.projection.raster import rasterize
from nestcraft.tasks.projection.rays import Caster, RayField, cast, mode_rays
from tests.conftest import icosphere


def ref_first_hits(caster: Caster, origins: np.ndarray, directions: np.ndarray):
    """The former `Caster.first_hits`: float32 copies per chunk, hits written through masks."""
    n = len(origins)
    face, t = np.full(n, -1, np.int64), np.full(n, np.inf)
    for s in range(0, n, rays.CHUNK):
        o = (origins[s:s + rays.CHUNK] - caster.shift).astype(np.float32)
        d = directions[s:s + rays.CHUNK].astype(np.float32)
        out = caster.scene.run(o, d, output=1)
        hit = out["geomID"] >= 0
        face[s:s + rays.CHUNK][hit] = out["primID"][hit]
        t[s:s + rays.CHUNK][hit] = out["tfar"][hit]
    return face, t


def ref_cast(caster, origins, directions, start, stop):
    """The former `cast`."""
    o = np.asarray(origins, float) + start * np.asarray(directions, float)
    face, t = ref_first_hits(caster, o, np.asarray(directions, float))
    hit = face >= 0
    leaving = np.zeros(len(face), bool)
    leaving[hit] = np.einsum("pj,pj->p", caster.normals[face[hit]], directions[hit]) > 0
    depth = np.where(leaving, start, start + t)
    hit &= depth <= stop
    return hit, np.where(hit, depth, np.nan).astype(np.float32)


@pytest.fixture(scope="module")
def scene():
    """A 12 mm ball papermesh's pixels (a flat patch mapped onto its faces is enough: a grid of faces) and
    two structures: a ball inside it (rays start inside and outside it) and one off to the side (misses)."""
    V, F = icosphere(2, 12.0)
    rng = np.random.default_rng(0)
    face = np.sort(rng.integers(0, len(F), 30000)).astype(np.int32)  # runs of faces, as a raster's
    b = rng.random((len(face), 3))
    bary = b / b.sum(axis=1, keepdims=True)
    inner = Caster(*icosphere(3, 10.5))
    aside = Caster(*icosphere(2, 4.0, (14.0, 3.0, -2.0)))
    return V, F, face, np.asfortranarray(bary), [inner, aside]


def assert_same(got, want):
    for a, b in zip(got, want, strict=True):
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes()  # NaN misses included


@pytest.mark.parametrize("mode,start,stop", [("inflation", -3.0, np.inf), ("clipping", 0.0, 2.0),
                                             ("clipping", 1.0, 6.0), ("cube", -3.0, np.inf)])
def test_a_shared_field_casts_what_the_former_cast_did(scene, mode, start, stop):
    V, F, face, bary, casters = scene
    origins, dirs = mode_rays(mode, V, F, face, bary)
    field = RayField(origins, dirs)
    for caster in casters:  # one field, several structures: its start origins and float32 directions reused
        want = ref_cast(caster, np.ascontiguousarray(origins), np.ascontiguousarray(dirs), start, stop)
        assert_same(cast(caster, field, None, start, stop), want)
        assert_same(cast(caster, origins, dirs, start, stop), want)
        if caster is casters[1]:  # the structure aside: some rays hit it, most miss
            assert 0 < want[0].sum() < len(want[0]) / 2


def test_chunks_give_the_same_hits(scene, monkeypatch):
    V, F, face, bary, casters = scene
    origins, dirs = mode_rays("inflation", V, F, face, bary)
    whole = cast(casters[0], RayField(origins, dirs), None, -3.0, np.inf)
    monkeypatch.setattr(rays, "CHUNK", 7001)  # the last chunk short
    assert_same(cast(casters[0], RayField(origins, dirs), None, -3.0, np.inf), whole)
    assert_same(ref_cast(casters[0], np.ascontiguousarray(origins), np.ascontiguousarray(dirs), -3.0, np.inf),
                whole)


def test_rays_starting_inside_show_the_cut_face(scene):
    V, F, face, bary, casters = scene
    origins, dirs = mode_rays("clipping", V, F, face, bary)
    hit, depth = cast(casters[0], RayField(origins, dirs), None, 2.0, 6.0)  # 2 mm in: inside the 10.5 mm ball
    assert hit.all() and (depth == 2.0).all()
    hit, depth = cast(casters[0], RayField(origins, dirs), None, 0.0, 6.0)  # from the paper: hits 1.5 mm deep
    assert hit.all() and (depth > 1.0).all() and (depth < 2.0).all()


def test_rasterized_piece_rays_match(scene):
    """The whole chain on a real raster (column-major barycentrics) against the reference on row-major ones."""
    tris = np.array([[[0.0, 0.0], [20.0, 0.0], [0.0, 20.0]], [[20.0, 0.0], [20.0, 20.0], [0.0, 20.0]]])
    V3 = np.array([[-9.0, -9.0, 8.0], [9.0, -9.0, 8.0], [-9.0, 9.0, 8.0], [9.0, 9.0, 7.0]])
    F3 = np.array([[0, 1, 2], [1, 3, 2]])
    r = rasterize(tris, 100.0, 1.0)
    origins, dirs = mode_rays("inflation", V3, F3, r.face, r.bary)
    _, _, _, _, casters = scene
    want = ref_cast(casters[0], np.ascontiguousarray(origins), np.ascontiguousarray(dirs), -3.0, np.inf)
    assert_same(cast(casters[0], RayField(origins, dirs), None, -3.0, np.inf), want)
    assert want[0].mean() > 0.3
