"""Voxelizing a closed mesh, and a mesh source's closing and growing through the volume pipeline."""

from __future__ import annotations

import manifold3d as m3d
import numpy as np
import pytest
import trimesh

from nestcraft.errors import MeshError
from nestcraft.meshcheck import mesh_report
from nestcraft.tasks.input.load import read_structure
from nestcraft.tasks.input.voxelize import voxelize

from .conftest import icosphere


def _mesh(solid: m3d.Manifold) -> tuple[np.ndarray, np.ndarray]:
    m = solid.to_mesh64()
    return np.asarray(m.vert_properties, float)[:, :3], np.asarray(m.tri_verts, np.int64)


def _write_off(path, V, F) -> None:
    path.write_text(f"OFF\n{len(V)} {len(F)} 0\n" + "".join(f"{x:.17g} {y:.17g} {z:.17g}\n" for x, y, z in V)
                    + "".join(f"3 {a} {b} {c}\n" for a, b, c in F))


def test_box_on_grid_lines_has_its_exact_voxel_count():
    # faces on round coordinates: the jittered rays never graze an edge, and cells are counted by their centres
    V, F = _mesh(m3d.Manifold.cube((10.0, 6.0, 4.0)).translate((2.0, -3.0, 1.0)))
    vol = voxelize(V, F, 1.0)
    assert vol.data.sum() == 10 * 6 * 4
    inside = np.argwhere(vol.data > 0)
    world = (vol.affine[:3, :3] @ inside.T).T + vol.affine[:3, 3]
    assert (world.min(axis=0) > [2, -3, 1]).all() and (world.max(axis=0) < [12, 3, 5]).all()


def test_sphere_voxel_volume_matches_the_mesh():
    V, F = icosphere(4, radius=20.0)
    vol = voxelize(V, F, 0.5, margin_mm=3.0)
    assert vol.data.sum() * 0.5**3 == pytest.approx(mesh_report(V, F).volume, rel=0.01)
    assert vol.data[:2].sum() == vol.data[-2:].sum() == 0  # the margin and padding stay empty


def test_open_mesh_is_refused_with_its_name():
    V, F = icosphere(3, radius=10.0)
    with pytest.raises(MeshError, match=r"holed\.stl.*not closed"):
        voxelize(V, F[1:], 1.0, source="holed.stl")


def test_mesh_source_grown_inward_is_a_smaller_closed_sphere(tmp_path):
    V, F = icosphere(4, radius=20.0)
    path = tmp_path / "ball.off"
    _write_off(path, V, F)
    W, G, notes = read_structure(path, {"mesh": "ball.off", "grow_mm": -5.0})
    r = mesh_report(W, G)
    assert r.closed_manifold and r.genus == 0 and r.components == 1
    radius = np.linalg.norm(W, axis=1)
    assert radius.mean() == pytest.approx(15.0, abs=0.5) and radius.max() < 16.0
    assert "grown by -5 mm" in notes[0]


def test_mesh_source_closing_fills_a_narrow_slot(tmp_path):
    # a 30 mm cube with a 2 mm slot cut 20 mm deep: a 3 mm ball closing fills it, a 0.5 mm one does not
    solid = m3d.Manifold.cube((30.0, 30.0, 30.0)) - m3d.Manifold.cube((2.0, 40.0, 20.0)).translate((14.0, -5.0, 15.0))
    V, F = _mesh(solid)
    path = tmp_path / "slotted.off"
    _write_off(path, V, F)
    full, slotted = 30.0**3, float(solid.volume())
    closed = mesh_report(*read_structure(path, {"mesh": "slotted.off", "closing_mm": 3.0})[:2]).volume
    barely = mesh_report(*read_structure(path, {"mesh": "slotted.off", "closing_mm": 0.5})[:2]).volume
    assert closed == pytest.approx(full, rel=0.02)
    assert barely == pytest.approx(slotted, rel=0.02) and barely < full - 900  # the slot is 1,200 mm3 inside


def test_mesh_source_from_an_stl_triangle_soup_is_welded_before_voxelizing(tmp_path):
    V, F = icosphere(3, radius=20.0)
    path = tmp_path / "ball.stl"
    trimesh.Trimesh(V, F, process=False).export(path)  # STL: every triangle has its own three vertices
    W, G, _ = read_structure(path, {"mesh": "ball.stl", "grow_mm": -5.0})
    r = mesh_report(W, G)
    assert r.closed_manifold and r.genus == 0
    assert np.linalg.norm(W, axis=1).mean() == pytest.approx(14.8, abs=0.6)  # an icosphere's mean radius, less 5


def test_mesh_source_with_a_large_hole_is_refused_before_voxelizing(tmp_path):
    V, F = icosphere(3, radius=20.0)
    keep = V[F][:, :, 2].max(axis=1) < 15.0  # a cap of the sphere removed
    path = tmp_path / "cup.off"
    _write_off(path, V, F[keep])
    with pytest.raises(MeshError, match=r"cup\.off.*too large to close"):
        read_structure(path, {"mesh": "cup.off", "closing_mm": 3.0})


def test_a_grid_too_fine_for_memory_is_refused_before_allocation():
    import tracemalloc

    from nestcraft.errors import ResourceError

    v, f = icosphere(2, radius=20.0)
    tracemalloc.start()
    try:
        with pytest.raises(ResourceError) as info:
            voxelize(v, f, 0.0001, source="ball.stl")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert "ball.stl" in str(info.value) and "voxel_mm 0.0001" in str(info.value) and "GB" in str(info.value)
    assert peak < 20e6
