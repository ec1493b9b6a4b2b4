"""The stability step's cheaper bookkeeping gives bitwise the values of the code it replaced: the material thickness
intersecting only the faces a ray can reach, the per-mesh edge tables of the slab decomposition
(`convex_parts._Edges`), the OBJ text of the hulls, and the support forces summed from one contact query a step
(`assembly._add_support`)."""

from __future__ import annotations

import math

import manifold3d as m3d
import numpy as np
import pytest
from scipy.spatial import ConvexHull

from nestcraft.geometry.measure import face_normals
from nestcraft.tasks.stability import assembly, convex_parts
from nestcraft.tasks.stability.convex_parts import _Edges, _is_cap, face_neighbours, slab_parts
from nestcraft.tasks.stability.physics import hulls_obj_text, quiet_stdout


def _mesh(man: m3d.Manifold) -> tuple[np.ndarray, np.ndarray]:
    mm = man.to_mesh()
    return np.asarray(mm.vert_properties[:, :3], np.float64), np.asarray(mm.tri_verts, np.int64)


def _meshes() -> list[tuple[np.ndarray, np.ndarray]]:
    """Concave closed meshes with sharp and smooth edges: a cut hollow cube, a bumpy cut shell, a bent torus."""
    box = m3d.Manifold.cube((100.0,) * 3, center=True) - m3d.Manifold.cube((80.0,) * 3, center=True)
    sphere = m3d.Manifold.sphere(50.0, 40) - m3d.Manifold.sphere(42.0, 30).translate((3.0, -2.0, 4.0))
    torus = m3d.Manifold.revolve(m3d.CrossSection.circle(8.0, 16).translate((30.0, 0.0)), 24)
    return [_mesh(box.split_by_plane((0.0, 0.3, 1.0), 12.0)[1]), _mesh(sphere.split_by_plane((0.2, 0.0, 1.0), 5.0)[1]),
            _mesh(torus.rotate((30.0, 10.0, 0.0)))]


def _thickness_every_pair(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """`inward_thickness` as it was: every ray against every face (the reference)."""
    V, F = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    tri = V[F]
    centroid = tri.mean(axis=1)
    origins = np.concatenate([centroid[:, None], 0.5 * (tri + centroid[:, None])], axis=1).reshape(-1, 3)
    o, d = origins[:, None], np.repeat(-face_normals(V, F), 4, axis=0)[:, None]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(d, e2[None])
    det = np.einsum("rfi,rfi->rf", p, np.broadcast_to(e1[None], p.shape))
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        t0 = o - tri[None, :, 0]
        u = np.einsum("rfi,rfi->rf", t0, p) * inv
        q = np.cross(t0, e1[None])
        v = np.einsum("rfi,rfi->rf", np.broadcast_to(d, q.shape), q) * inv
        t = np.einsum("rfi,rfi->rf", np.broadcast_to(e2[None], q.shape), q) * inv
        hit = (np.abs(det) > 1e-300) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    hit &= np.arange(len(F))[None] != np.repeat(np.arange(len(F)), 4)[:, None]
    return np.where(hit, t, np.inf).min(axis=1).reshape(-1, 4).min(axis=1)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_thickness_from_the_faces_a_ray_can_reach_is_that_of_every_pair_bitwise(scale, monkeypatch):
    """Also with the rays cut into batches of a few rays (`RAY_CHUNK`), and for a 0.2 mm wall between two
    surfaces, where rays pass close to many faces."""
    wall = m3d.Manifold.cube((60.0, 50.0, 40.0), center=True) - m3d.Manifold.cube((59.6, 49.6, 39.6), center=True)
    for V, F in _meshes() + [_mesh(wall.split_by_plane((0.1, 0.2, 1.0), 3.0)[1])]:
        got = convex_parts.inward_thickness(V * scale, F)
        assert got.tobytes() == _thickness_every_pair(V * scale, F).tobytes()
        assert np.isfinite(got).all() and got.min() > 0
    monkeypatch.setattr(convex_parts, "RAY_CHUNK", 3 * len(F))
    assert convex_parts.inward_thickness(V, F).tobytes() == _thickness_every_pair(V, F).tobytes()


def _border_per_cap(V, F, normals, neighbours, idx, mask, used, cos_sharp):
    """`_border` as it was, computing every edge quantity from the cap's faces (the reference)."""
    Fi, g = F[idx], neighbours[idx]
    a, b = V[Fi], V[Fi[:, [1, 2, 0]]]
    Fg = F[g]
    c = (V[Fg[..., 0]] + V[Fg[..., 1]] + V[Fg[..., 2]]) / 3.0
    nf = normals[idx][:, None].repeat(3, axis=1)
    convex = ~mask[g] & (np.einsum("mki,mki->mk", c - a, nf) < 0)
    sharp = convex & (np.einsum("mki,mki->mk", nf, normals[g]) < cos_sharp)
    pull = np.zeros((len(used), 3))
    if sharp.any():
        for k in range(3):
            rows = sharp[:, k]
            if not rows.any():
                continue
            side = np.cross(b[rows, k] - a[rows, k], nf[rows, k])
            side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-300)
            np.add.at(pull, np.searchsorted(used, Fi[rows, k]), -side)
            np.add.at(pull, np.searchsorted(used, Fi[rows, (k + 1) % 3]), -side)
        norm = np.linalg.norm(pull, axis=1, keepdims=True)
        pull = np.divide(pull, norm, out=np.zeros_like(pull), where=norm > 1e-12)
    across = np.unique(g[convex])
    planes = np.column_stack([normals[across], -np.einsum("ki,ki->k", normals[across], V[F[across, 0]])])
    return pull, planes


def _patches(F: np.ndarray, neighbours: np.ndarray, rng: np.random.Generator, count: int) -> list[np.ndarray]:
    """Connected face sets of 1-12 faces grown breadth first from random seeds (as caps grow)."""
    out = []
    for _ in range(count):
        members, size = [int(rng.integers(len(F)))], int(rng.integers(1, 13))
        frontier = list(neighbours[members[0]])
        while frontier and len(members) < size:
            g = int(frontier.pop(0))
            if g not in members:
                members.append(g)
                frontier += list(neighbours[g])
        out.append(np.asarray(members))
    return out


@pytest.mark.parametrize("which, sharp", [(0, True), (1, True), (2, False)])  # the torus has no sharp edge
def test_edge_tables_give_the_border_and_cap_tests_of_the_per_cap_code_bitwise(which, sharp):
    V, F = _meshes()[which]
    neighbours, normals = face_neighbours(F), face_normals(V, F)
    cos_sharp = math.cos(math.radians(30.0))
    edges = _Edges(V, F, normals, neighbours, cos_sharp)
    rng = np.random.default_rng(which)
    sharp_seen = caps = 0
    for idx in _patches(F, neighbours, rng, 150):
        mask = np.zeros(len(F), bool)
        mask[idx] = True
        used = np.unique(F[idx])
        pull, planes = convex_parts._border(F, neighbours, idx, mask, used, edges)
        ref_pull, ref_planes = _border_per_cap(V, F, normals, neighbours, idx, mask, used, cos_sharp)
        assert pull.tobytes() == ref_pull.tobytes() and planes.tobytes() == ref_planes.tobytes()
        sharp_seen += bool(np.abs(pull).sum())
        for tol in (0.05, 5.0):
            fast = _is_cap(V, F, normals, idx, neighbours, mask, tol, V[used], edges)
            assert fast == _is_cap(V, F, normals, idx, neighbours, mask, tol)
            caps += fast
    assert (sharp_seen > 0) == sharp and 0 < caps < 300  # both verdicts of the cap test were met


def test_slab_parts_of_concave_meshes_are_slabs_under_the_surface():
    """The decomposition still gives several slabs per concave mesh, every one inside the mesh's hull (to the cap
    tolerance: a cap's vertices may lie that far above its faces' planes)."""
    for V, F in _meshes():
        convex_parts._SLAB_CACHE.clear()
        parts = slab_parts(V, F)
        assert len(parts) > 10
        hull = ConvexHull(V)
        for p in parts:
            assert (p @ hull.equations[:, :3].T + hull.equations[:, 3]).max() <= 0.05  # the cap tolerance


def _obj_text_per_number(parts, scale: float = 1.0) -> str:
    """`hulls_obj_text` as it was: one f-string per number (the reference)."""
    lines, base = [], 1
    for i, points in enumerate(parts):
        hull = ConvexHull(np.asarray(points, np.float64) * scale)
        used = np.unique(hull.simplices)
        remap = np.zeros(len(hull.points), np.int64)
        remap[used] = np.arange(len(used)) + base
        lines.append(f"o hull_{i}")
        lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in hull.points[used]]
        lines += [f"f {a} {b} {c}" for a, b, c in remap[hull.simplices]]
        base += len(used)
    return "\n".join(lines) + "\n"


def test_obj_text_has_the_digits_of_one_format_per_number():
    rng = np.random.default_rng(5)
    parts = [rng.normal(size=(n, 3)) * 10.0 ** rng.integers(-4, 4) for n in (4, 9, 30)]
    parts.append(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0.25, 0.25, 0.25]], float) * -1e-7)
    V, F = _meshes()[0]
    parts += list(slab_parts(V, F))[:20]
    for scale in (1.0, 0.01):
        assert hulls_obj_text(parts, scale) == _obj_text_per_number(parts, scale)
    assert hulls_obj_text(()) == _obj_text_per_number(())


def test_support_forces_from_one_query_equal_those_of_one_query_per_body():
    """A cube on a slab on the table, the slab on a fixed block: in a few steps of a real world, the forces summed
    from the world's contact list equal those from each body's own query, bitwise; the slab is pushed up by the
    fixed block, the cube by the slab (as B in the world's list for one of them)."""
    with quiet_stdout():
        import pybullet as pb

        client = pb.connect(pb.DIRECT)
        try:
            block = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.5, 0.5, 0.1], physicsClientId=client)
            slab = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.4, 0.4, 0.05], physicsClientId=client)
            cube = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.1, 0.1, 0.1], physicsClientId=client)
            plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=client)
            ids = [pb.createMultiBody(1.0, cube, basePosition=[0.05, 0, 0.35], physicsClientId=client),
                   pb.createMultiBody(2.0, slab, basePosition=[0, 0, 0.25], physicsClientId=client),
                   pb.createMultiBody(0.0, block, basePosition=[0, 0, 0.1], physicsClientId=client),
                   pb.createMultiBody(0.0, plane, physicsClientId=client)]
            pb.setGravity(0, 0, -9.81, physicsClientId=client)
            index = {b: k for k, b in enumerate(ids)}
            n = len(ids) - 1
            one, each = np.zeros((n, n + 1)), np.zeros((n, n + 1))
            as_b = 0
            for _ in range(12):
                pb.stepSimulation(physicsClientId=client)
                contacts = pb.getContactPoints(physicsClientId=client)
                as_b += sum(c[2] in ids[:2] for c in contacts)
                assembly._add_support(one, index, ids, contacts)
                for k, b in enumerate(ids[:-1]):
                    for c in pb.getContactPoints(bodyA=b, physicsClientId=client):
                        mine = c[1] == b
                        if (c[7][2] if mine else -c[7][2]) > 0:
                            each[k, index[c[2] if mine else c[1]]] += c[9]
        finally:
            pb.disconnect(client)
    assert one.tobytes() == each.tobytes()
    assert as_b > 0  # a dynamic body was B in the world's list: the negated-normal branch was taken
    assert one[0].argmax() == 1 and one[1].argmax() == 2 and one[0, 1] > 0 and one[1, 2] > 0


def test_clipping_ends_after_a_pass_that_changes_nothing_with_the_points_of_all_passes():
    """Random points against random planes (some clipped in the first pass only, some needing every pass, some never
    clipped, with signed zeros among the coordinates): bitwise the points of the three full passes."""

    def three_passes(points, planes):
        q = points.copy()
        for _ in range(3):
            for n, d in zip(planes[:, :3], planes[:, 3], strict=True):
                q -= np.maximum(q @ n + d, 0.0)[:, None] * n
        return q

    rng = np.random.default_rng(7)
    moved = still = 0
    for trial in range(300):
        n = rng.normal(size=(int(rng.integers(1, 6)), 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        planes = np.column_stack([n, rng.normal(size=len(n)) - (10.0 if trial % 3 == 0 else 0.0)])  # a third: no clip
        points = rng.normal(size=(8, 3))
        points[rng.random(points.shape) < 0.2] = -0.0
        got = convex_parts._clip_below(points, planes)
        assert got.tobytes() == three_passes(points, planes).tobytes()
        moved += not np.array_equal(got, points)
        still += np.array_equal(got, points)  # unclipped (a pass may still turn a -0.0 into 0.0: q - 0 * n, n < 0)
    assert moved > 50 and still > 50
