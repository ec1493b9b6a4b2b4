"""The input step: mesh files are read, welded, repaired where safe, and refused with a clear error."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from nestcraft.errors import InputError, MeshError
from nestcraft.tasks.input.load import boundary_loops, close_small_holes, prepare_surface, read_mesh

from .conftest import TAKAHASHI, icosphere


@pytest.mark.parametrize("suffix", [".stl", ".obj", ".ply", ".off", ".glb"])
def test_formats_round_trip_and_weld(tmp_path, suffix):
    v, f = icosphere(2, radius=10.0)
    path = tmp_path / f"sphere{suffix}"
    trimesh.Trimesh(v, f, process=False).export(path)
    surface = prepare_surface(*read_mesh(path), str(path))
    assert len(surface.faces) == len(f) and len(surface.vertices) == len(v)  # STL duplicates welded
    r = surface.report
    assert (r.components, r.boundary_edges, r.non_manifold_edges, r.genus) == (1, 0, 0, 0)
    assert r.volume == pytest.approx(trimesh.Trimesh(v, f).volume, rel=1e-6)


def test_benchmark_genus_one_mesh_is_reported():
    surface = prepare_surface(*read_mesh(next(p for p in TAKAHASHI if "knot" in p.name)), "knot")
    assert surface.report.genus == 1


def test_inward_mesh_is_flipped(tmp_path):
    v, f = icosphere(1)
    path = tmp_path / "inward.off"
    trimesh.Trimesh(v, f[:, ::-1], process=False).export(path)
    surface = prepare_surface(*read_mesh(path), str(path))
    assert surface.report.volume > 0 and "flipped faces outward" in surface.repairs


def test_small_hole_is_closed_and_reported():
    v, f = icosphere(3, radius=50.0)
    holed = f[1:]  # one missing triangle: a small hole
    surface = prepare_surface(v, holed, "holed.stl")
    assert surface.report.boundary_edges == 0 and surface.report.genus == 0
    assert surface.repairs == ("closed 1 small holes",)


def test_large_hole_is_refused_with_count():
    v, f = icosphere(3, radius=50.0)
    keep = v[f].mean(axis=1)[:, 2] < 30.0  # cut a cap off: one large hole
    with pytest.raises(MeshError, match=r"capped\.stl: mesh has 1 holes"):
        prepare_surface(v, f[keep], "capped.stl")


def test_close_small_holes_keeps_orientation():
    v, f = icosphere(2)
    v2, f2, closed, left = close_small_holes(v, f[2:], max_perimeter=10.0)
    assert closed == len(boundary_loops(f[2:])) and not left
    assert trimesh.Trimesh(v2, f2, process=False).is_winding_consistent


def test_non_manifold_is_refused():
    v, f = icosphere(1)
    fin = np.array([[f[0, 0], f[0, 1], len(v)]])  # a third face on an edge
    v2 = np.vstack([v, [[0.0, 0.0, 3.0]]])
    with pytest.raises(MeshError, match="fin.ply: non-manifold mesh"):
        prepare_surface(v2, np.vstack([f, fin]), "fin.ply")


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="nope.stl: file not found"):
        read_mesh(tmp_path / "nope.stl")


def test_empty_and_truncated_files(tmp_path):
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match="empty.stl: file is empty"):
        read_mesh(empty)
    v, f = icosphere(2)
    good = tmp_path / "good.stl"
    trimesh.Trimesh(v, f).export(good)
    cut = tmp_path / "cut.stl"
    cut.write_bytes(good.read_bytes()[:1000])
    with pytest.raises(InputError, match="cut.stl: truncated STL"):
        read_mesh(cut)
    ply = tmp_path / "cut.ply"
    trimesh.Trimesh(v, f).export(ply)
    ply.write_bytes(ply.read_bytes()[:600])
    with pytest.raises(InputError, match="cut.ply"):
        read_mesh(ply)


def test_garbage_and_faceless_files(tmp_path):
    junk = tmp_path / "junk.off"
    junk.write_text("this is not a mesh\n")
    with pytest.raises(InputError, match="junk.off"):
        read_mesh(junk)
    nofaces = tmp_path / "points.off"
    nofaces.write_text("OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n")
    with pytest.raises(InputError, match="points.off: mesh is empty"):
        read_mesh(nofaces)


def test_nan_coordinates(tmp_path):
    p = tmp_path / "nan.off"
    p.write_text("OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\nnan 0 1\n3 0 2 1\n3 0 1 3\n3 1 2 3\n3 2 0 3\n")
    with pytest.raises(InputError, match="nan.off: 1 vertices have NaN"):
        read_mesh(p)


def test_unknown_format(tmp_path):
    p = tmp_path / "mesh.xyz"
    p.write_text("1 2 3\n")
    with pytest.raises(InputError, match="unsupported mesh format"):
        read_mesh(p)


def test_degenerate_faces_are_named_and_dropped():
    v, f = icosphere(2, 30.0)
    v2 = np.vstack([v, v[f[0, 0]] + [1e-12, 0, 0]])
    sliver = np.array([[f[0, 0], f[0, 1], f[0, 1]]])  # repeated corner: zero area
    surface = prepare_surface(v2, np.vstack([f, sliver]), "sliver.off")
    assert surface.report.boundary_edges == 0 and len(surface.faces) == len(f)
    assert any(r.startswith("dropped 1 degenerate (zero-area) faces: face 320") for r in surface.repairs)


def test_non_manifold_error_names_edges():
    v, f = icosphere(1, 10.0)
    v2 = np.vstack([v, [[0.0, 0.0, 30.0]]])
    with pytest.raises(MeshError, match=r"e\.g\. \("):
        prepare_surface(v2, np.vstack([f, [[f[0, 0], f[0, 1], len(v)]]]), "fin.ply")
