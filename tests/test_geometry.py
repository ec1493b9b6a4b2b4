"""nestcraft.geometry against trimesh, manifold3d and analytic values on tiny meshes."""

from __future__ import annotations

import manifold3d as m3d
import numpy as np
import pytest
import trimesh
import xarray as xr

from nestcraft.errors import InputError, MeshError
from nestcraft.geometry.creation import icosphere, subdivide
from nestcraft.geometry.distance import barycentric, closest_on_triangles
from nestcraft.geometry.measure import (
    cross,
    edge_lengths,
    face_areas,
    face_normals,
    face_volumes,
    signed_volume,
    triangle_angles,
)
from nestcraft.geometry.solids import to_manifold, union_if_overlapping
from nestcraft.geometry.topology import (
    face_components,
    join_meshes,
    topology,
    unique_edges,
    vertex_adjacency,
    weld,
)
from nestcraft.store import Store
from nestcraft.tasks.nesting.proximity import surface_gap


def tetrahedron():
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)
    return v, np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]], np.int64)


def cube():
    """The unit cube [0, 1]^3, outward."""
    m = trimesh.creation.box(extents=(1, 1, 1))
    return np.asarray(m.vertices) + 0.5, np.asarray(m.faces, np.int64)


def sphere():
    return icosphere(2)


MESHES = {"tetrahedron": tetrahedron, "cube": cube, "icosphere": sphere}


@pytest.fixture(params=sorted(MESHES))
def mesh(request):
    return MESHES[request.param]()


# -- measure ---------------------------------------------------------------------------------------------------


def test_measures_match_trimesh(mesh):
    V, F = mesh
    tm = trimesh.Trimesh(V, F, process=False)
    np.testing.assert_allclose(face_areas(V, F), tm.area_faces, rtol=1e-12)
    np.testing.assert_allclose(face_normals(V, F), tm.face_normals, atol=1e-12)
    np.testing.assert_allclose(triangle_angles(V, F), tm.face_angles, atol=1e-12)
    np.testing.assert_allclose(signed_volume(V, F), tm.volume, rtol=1e-12)
    np.testing.assert_allclose(edge_lengths(V, F)[:, 0], np.linalg.norm(V[F[:, 1]] - V[F[:, 0]], axis=1))
    assert signed_volume(V, F[:, ::-1]) == pytest.approx(-tm.volume)


def test_unit_cube_volume_area_and_right_angles():
    V, F = cube()
    assert signed_volume(V, F) == pytest.approx(1.0, abs=1e-15)
    assert face_areas(V, F).sum() == pytest.approx(6.0, abs=1e-15)
    angles = np.sort(np.degrees(triangle_angles(V, F)), axis=1)
    np.testing.assert_allclose(angles, np.tile([45.0, 45.0, 90.0], (len(F), 1)), atol=1e-12)
    assert face_volumes(V, F).sum() / 6.0 == signed_volume(V, F)


def test_equilateral_triangle_and_degenerate_corners():
    V = np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0], [0, 0, 0]], float)
    np.testing.assert_allclose(triangle_angles(V, [[0, 1, 2]]), [[np.pi / 3] * 3], atol=1e-15)
    np.testing.assert_allclose(face_normals(V, [[0, 1, 2]]), [[0, 0, 1]])
    np.testing.assert_allclose(edge_lengths(V, [[0, 1, 2]]), [[1, 1, 1]])
    # a repeated corner: NaN angles at the zero-length edge, a zero normal, zero area
    assert np.isnan(triangle_angles(V, [[0, 1, 3]])[0, [0, 2]]).all()
    assert not face_normals(V, [[0, 1, 3]]).any() and face_areas(V, [[0, 1, 3]])[0] == 0


def test_cross_is_numpy_cross_to_the_bit():
    a, b = np.random.default_rng(0).standard_normal((2, 50, 4, 3))
    assert np.array_equal(cross(a, b), np.cross(a, b))


# -- topology --------------------------------------------------------------------------------------------------


def test_unique_edges_of_closed_meshes(mesh):
    V, F = mesh
    edges, edge_of_corner, counts = unique_edges(F)
    tm = trimesh.Trimesh(V, F, process=False)
    assert np.array_equal(edges, np.asarray(tm.edges_unique)[np.lexsort(np.asarray(tm.edges_unique).T[::-1])])
    assert (counts == 2).all() and len(edges) == 3 * len(F) // 2
    assert np.array_equal(np.sort(edges[edge_of_corner[:, 0]], axis=1), np.sort(F[:, :2], axis=1))
    A = vertex_adjacency(F, len(V))
    assert A.nnz == 2 * len(edges) and (A != A.T).nnz == 0


def test_weld_merges_a_triangle_soup_back_into_the_mesh(mesh):
    V, F = mesh
    soup_V, soup_F = V[F.ravel()], np.arange(3 * len(F)).reshape(-1, 3)
    W, G = weld(soup_V, soup_F)
    assert len(W) == len(V) and len(G) == len(F)
    assert np.isclose(signed_volume(W, G), signed_volume(V, F))
    assert topology(G, len(W)) == topology(F, len(V))
    tm = trimesh.Trimesh(soup_V, soup_F)  # trimesh merges on load
    assert len(tm.vertices) == len(W)


def test_weld_tolerance_degenerate_and_duplicate_faces():
    V, F = tetrahedron()
    near = np.vstack([V, V[0] + 1e-6])  # vertex 4 is 1e-6 from vertex 0
    faces = np.vstack([F, [[4, 1, 2], [0, 0, 1], [2, 1, 0]]])  # a copy of face 0, a degenerate and a flipped copy
    W, G = weld(near, faces, tol=1e-5)
    assert np.array_equal(W, V) and np.array_equal(G, F)
    W, G = weld(near, faces, tol=1e-7)  # 4 stays apart: its face stays
    assert len(W) == 5 and len(G) == 5


def test_components_topology_and_join():
    (A, FA), (B, FB) = cube(), tetrahedron()
    V, F = join_meshes([(A, FA), (B + 5.0, FB)])
    count, labels = face_components(F, len(V))
    assert count == 2 and np.array_equal(labels, np.repeat([0, 1], [len(FA), len(FB)]))
    t = topology(F, len(V))
    assert t.closed and t.oriented and t.manifold and t.components == 2 and t.genus == 0
    torus = trimesh.creation.torus(major_radius=2.0, minor_radius=0.5)
    assert topology(np.asarray(torus.faces), len(torus.vertices)).genus == 1
    flipped = FA.copy()
    flipped[0] = flipped[0, ::-1]
    assert not topology(flipped, len(A)).oriented
    assert not topology(FA[1:], len(A)).closed


# -- distance --------------------------------------------------------------------------------------------------


def test_closest_on_triangles_matches_trimesh():
    rng = np.random.default_rng(1)
    tri = rng.standard_normal((2000, 3, 3))
    tri[:50, 2] = tri[:50, 0] + 1e-3 * rng.standard_normal((50, 3))  # slivers
    p = 2 * rng.standard_normal((2000, 3))
    q = closest_on_triangles(p, tri[:, 0], tri[:, 1], tri[:, 2])
    np.testing.assert_allclose(q, trimesh.triangles.closest_point(tri, p), atol=1e-9)


def test_barycentric_matches_trimesh_inside_and_clamps_outside():
    rng = np.random.default_rng(2)
    tri = rng.standard_normal((500, 3, 3))
    w = rng.dirichlet((1, 1, 1), 500)
    q = np.einsum("ni,nij->nj", w, tri)
    b = barycentric(q, tri[:, 0], tri[:, 1], tri[:, 2])
    np.testing.assert_allclose(b, trimesh.triangles.points_to_barycentric(tri, q), atol=1e-8)
    np.testing.assert_allclose(b, w, atol=1e-8)
    far = barycentric(tri[:, 0] + 10 * (tri[:, 0] - tri[:, 1]), tri[:, 0], tri[:, 1], tri[:, 2])
    assert far.min() >= 0 and far.max() <= 1


def test_surface_gap_matches_manifold3d_min_gap():
    V, F = icosphere(2)
    W = V * 0.5 + [2.0, 0.3, -0.1]
    gap, fa, fb = surface_gap(V, F, W, F)
    expected = to_manifold(V, F).min_gap(to_manifold(W, F), 2.0)
    assert gap == pytest.approx(expected, abs=1e-5)  # manifold3d holds float32 vertices
    assert 0.4 < gap < 0.6
    assert surface_gap(V, F, V * 0.5 + [0.9, 0, 0], F)[0] == 0.0  # the two surfaces cross


# -- creation and solids ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("level", [0, 1, 3])
def test_icosphere_is_trimeshs_up_to_vertex_order(level):
    V, F = icosphere(level)
    tm = trimesh.creation.icosphere(level)
    assert len(V) == 10 * 4**level + 2 and len(F) == 20 * 4**level
    np.testing.assert_allclose(np.linalg.norm(V, axis=1), 1.0)
    # map our vertices onto trimesh's, then the face sets (with their winding) agree
    _, to_tm = trimesh.proximity.ProximityQuery(tm).vertex(V)
    assert len(np.unique(to_tm)) == len(V)
    np.testing.assert_allclose(V, tm.vertices[to_tm], atol=1e-12)
    ours = {tuple(np.roll(f, -int(np.argmin(f)))) for f in to_tm[F]}
    theirs = {tuple(np.roll(f, -int(np.argmin(f)))) for f in np.asarray(tm.faces)}
    assert ours == theirs


def test_subdivide_keeps_old_vertices_and_area():
    V, F = tetrahedron()
    W, G = subdivide(V, F)
    assert np.array_equal(W[: len(V)], V) and len(W) == len(V) + 6 and len(G) == 4 * len(F)
    assert face_areas(W, G).sum() == pytest.approx(face_areas(V, F).sum())
    assert topology(G, len(W)).manifold


def test_to_manifold_volume_and_errors(mesh):
    V, F = mesh
    assert to_manifold(V, F).volume() == pytest.approx(signed_volume(V, F), rel=1e-6)
    assert to_manifold(V, F, double=True).volume() == pytest.approx(signed_volume(V, F), rel=1e-12)
    with pytest.raises(MeshError, match="open: not a closed 2-manifold"):
        to_manifold(V, F[1:], "open")
    assert isinstance(to_manifold(V, F), m3d.Manifold)


# -- store -----------------------------------------------------------------------------------------------------


def test_store_put_mesh_is_put_of_the_same_dataset(tmp_path):
    store = Store(tmp_path / "store.zarr")
    V, F = cube()
    source = np.arange(len(F), dtype=np.int64)
    attrs = {"name": "cube", "step": "cut"}
    ref, created = store.put_mesh("piece", V, F, attrs=attrs, source=source)
    ds = xr.Dataset({"vertices": (("vertex", "xyz"), V), "faces": (("face", "corner"), F),
                     "source": (("face",), source)}, attrs=attrs)
    assert created and store.put("piece", ds) == (ref, False)
    W, G = store.get_mesh(ref)
    assert np.array_equal(W, V) and np.array_equal(G, F) and W.dtype == np.float64 and G.dtype == np.int64
    other, _ = store.put("viewpoint", xr.Dataset({"direction": (("view", "xyz"), V)}))
    with pytest.raises(InputError, match="not a mesh"):
        store.get_mesh(other)


def test_overlapping_parts_are_united_and_parts_apart_are_left_as_they_are():
    """Two balls overlapping: one closed genus-0 surface of the union's volume (less than the sum, no inner
    walls left); two balls apart: None (the group is wrapped side by side, as before)."""
    v, f = icosphere(3)
    a, b = (v * 10.0, f), (v * 10.0 + [12.0, 0, 0], f)
    V, F = union_if_overlapping([a, b], ["a", "b"])
    solid = to_manifold(V, F, "union", double=True)
    one = to_manifold(*a, "a", double=True).volume()
    lens = (to_manifold(*a, "a", double=True) ^ to_manifold(*b, "b", double=True)).volume()
    assert lens > 0 and solid.volume() == pytest.approx(2 * one - lens, rel=1e-9)
    assert solid.genus() == 0 and face_components(F, len(V))[0] == 1
    assert union_if_overlapping([a, (v * 10.0 + [25.0, 0, 0], f)], ["a", "far"]) is None
