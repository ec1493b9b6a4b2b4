"""A ray field's directions in C order (`RayField.rows`, made once from the column-major field `mode_rays`
gives) feed `cast` the same bytes as the former per-cast `ascontiguousarray(d.take(on))`: the same hits and
depths bit for bit, casting at several structures from one field, column-major and row-major fields alike."""

from __future__ import annotations

import numpy as np
import pytest

from nestcraft.tasks.projection.rays import Caster, RayField, cast, mode_rays
from tests.conftest import icosphere


def former_cast(caster: Caster, field: RayField, start: float, stop: float) -> tuple[np.ndarray, np.ndarray]:
    """The former `cast`: the hit rows of the field's own directions gathered and made contiguous per cast."""
    d = field.directions
    face, t = caster.first_hits(field.origins + start * d, d, np.ascontiguousarray(d, np.float32))
    hit = face >= 0
    on = np.flatnonzero(hit)
    leaving = np.zeros(len(face), bool)
    leaving[on] = np.einsum("pj,pj->p", np.ascontiguousarray(caster.normals.take(face.take(on), axis=0)),
                            np.ascontiguousarray(d.take(on, axis=0))) > 0
    depth = np.where(leaving, start, start + t)
    hit &= depth <= stop
    return hit, np.where(hit, depth, np.nan).astype(np.float32)


@pytest.fixture(scope="module")
def piece():
    """A 12 mm ball papermesh's points (runs of faces, as a raster's; column-major barycentrics) and two
    structures: a ball inside (rays start inside and outside it) and a grazing one across its side."""
    V, F = icosphere(2, 12.0)
    rng = np.random.default_rng(3)
    face = np.sort(rng.integers(0, len(F), 20000)).astype(np.int32)
    b = rng.random((len(face), 3))
    bary = np.asfortranarray(b / b.sum(axis=1, keepdims=True))
    return V, F, face, bary, [Caster(*icosphere(3, 10.5)), Caster(*icosphere(2, 5.0, (9.0, 2.0, 0.0)))]


@pytest.mark.parametrize("mode,start,stop", [("inflation", -3.0, np.inf), ("clipping", 1.0, 6.0),
                                             ("cube", -3.0, np.inf)])
def test_rows_cast_the_former_bytes(piece, mode, start, stop):
    V, F, face, bary, casters = piece
    origins, dirs = mode_rays(mode, V, F, face, bary)
    field = RayField(origins, dirs)
    rows = field.rows()
    assert rows.flags.c_contiguous and rows.tobytes() == np.ascontiguousarray(dirs).tobytes()
    assert field.rows() is rows  # made once for every cast from the field
    assert field.directions32().tobytes() == np.ascontiguousarray(dirs, np.float32).tobytes()
    for caster in casters:
        got, want = cast(caster, field, None, start, stop), former_cast(caster, RayField(origins, dirs), start, stop)
        for a, b in zip(got, want, strict=True):
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
        assert 0 < want[0].sum()  # some rays hit each structure


def test_inflation_fields_are_column_major(piece):
    """What `rows` is for: `mode_rays` gives column-major inflation directions (the gather of their hit rows
    was strided)."""
    V, F, face, bary, _ = piece
    _, dirs = mode_rays("inflation", V, F, face, bary)
    assert dirs.flags.f_contiguous and not dirs.flags.c_contiguous
