"""Stability step: thin-shell mass properties, the slab decomposition and the simulated poses.

Test geometry (millimetres, z up) is built with manifold3d: a hollow 100 mm cube with 10 mm walls
cut through its cavity into a bowl-shaped bottom and a lid, a 50 x 50 x 40 mm inner box standing on
the cavity floor, a cube balanced on an edge and a tower on a 2 mm footprint.
"""

from __future__ import annotations

import os

import manifold3d as m3d
import numpy as np
import pytest
from scipy.spatial import ConvexHull

from nestcraft.errors import InputError, MeshError, NestingError
from nestcraft.tasks.stability.assembly import TABLE, Body, check_assembly, check_stability
from nestcraft.tasks.stability.convex_parts import slab_parts, vhacd_parts
from nestcraft.tasks.stability.physics import drop_distance, quiet_stdout, shell_inertia


def _mesh(man: m3d.Manifold) -> tuple[np.ndarray, np.ndarray]:
    mm = man.to_mesh()
    return np.asarray(mm.vert_properties[:, :3], np.float64), np.asarray(mm.tri_verts, np.int64)


def _body(name: str, man: m3d.Manifold, **kw) -> Body:
    return Body(name, *_mesh(man), **kw)


def hollow_box(cut_normal=(0.0, 0.0, 1.0), cut_offset=20.0, lid_shift=(0.0, 0.0, 0.0)) -> list[Body]:
    """Bottom and lid of a 100 mm cube with an 80 mm cavity, cut by a plane through the cavity."""
    shell = m3d.Manifold.cube((100.0,) * 3, center=True) - m3d.Manifold.cube((80.0,) * 3, center=True)
    top, bottom = shell.split_by_plane(cut_normal, cut_offset)
    return [_body("box/bottom", bottom), _body("box/top", top.translate(lid_shift))]


def inner_box(lift: float = 0.0) -> Body:
    """A 50 x 50 x 40 mm box on the cavity floor (z = -40), raised by `lift`."""
    return _body("inner", m3d.Manifold.cube((50.0, 50.0, 40.0), center=True).translate((0.0, 0.0, -20.0 + lift)))


def tower(base: float, top: float, height: float = 160.0) -> Body:
    """A square frustum standing on its `base`-wide footprint."""
    b, t = base / 2, top / 2
    P = [(x * s, y * s, z) for s, z in ((b, 0.0), (t, height)) for x, y in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    return _body("tower", m3d.Manifold.hull_points(np.asarray(P, np.float64)))


def test_a_shared_hull_cache_gives_the_same_result():
    """Hulls cached by Body object across checks (as `open_level` does for a level's children) change nothing."""
    pieces, inner = hollow_box(), [inner_box()]
    plain = check_assembly(pieces, inner, seconds=1.0)
    cache: dict = {}
    first = check_assembly(pieces, inner, seconds=1.0, hull_cache=cache)
    again = check_assembly(pieces, inner, seconds=1.0, hull_cache=cache)
    assert len(cache) == 3  # the bottom, the lid and the inner box, each decomposed once
    assert plain == first == again


def test_hulls_are_cached_by_content_for_equal_meshes_built_as_new_objects():
    """Equal meshes in different Body objects (a level's children rebuilt for every plane attempt, in any
    task of the worker) get the very hulls computed for the first, which equal a fresh computation."""
    from nestcraft.tasks.stability import assembly
    from nestcraft.tasks.stability.physics import shell_inertia as inertia

    def made() -> Body:
        return hollow_box()[0]  # the bowl: concave, several slabs

    a, b = made(), made()
    assert a is not b and a.vertices is not b.vertices and np.array_equal(a.vertices, b.vertices)
    sa, sb = inertia(a.vertices, a.faces, a.density), inertia(b.vertices, b.faces, b.density)
    first = assembly._hulls(a, sa, slab_parts, "slab", {})
    again = assembly._hulls(b, sb, slab_parts, "slab", {})
    assert again is first
    assembly._HULLS.clear()
    fresh = assembly._hulls(b, sb, slab_parts, "slab", {})
    assert fresh is not first and len(fresh[1]) == len(first[1]) > 1
    for x, y in zip(fresh[0] + fresh[1], first[0] + first[1], strict=True):
        assert np.array_equal(x, y)
    heavier = assembly._hulls(Body("inner", a.vertices, a.faces, 2 * a.density), sa, slab_parts, "slab", {})
    assert heavier is not fresh  # another density is another key (its principal frame could differ)
    assert len(assembly._HULLS) <= assembly.HULL_CACHE_SIZE


def test_shell_inertia_of_a_cube_is_that_of_six_plates():
    a, gsm = 60.0, 160.0
    V, F = _mesh(m3d.Manifold.cube((a, a, a), center=True).translate((5.0, -3.0, 40.0)))
    s = shell_inertia(V, F, gsm)
    mass = 6 * a * a * gsm * 1e-6  # grams: a hollow shell, not a solid (which would be 34.6 g of paper)
    assert s.mass_g == pytest.approx(mass, rel=1e-12)
    np.testing.assert_allclose(s.centre, [5.0, -3.0, 40.0], atol=1e-9)
    np.testing.assert_allclose(s.moments, 5.0 / 18.0 * mass * a * a, rtol=1e-9)  # solid cube: 1/6
    assert np.linalg.det(s.axes) == pytest.approx(1.0)


def test_slab_parts_keep_the_cavity_open_and_cover_the_surface():
    bottom = hollow_box()[0]
    parts = slab_parts(bottom.vertices, bottom.faces)
    assert len(parts) > 5
    hulls = [ConvexHull(p).equations for p in parts]
    g = np.linspace(-39.0, 39.0, 14)
    cavity = np.stack(np.meshgrid(g, g, np.linspace(-39.0, 19.0, 12)), axis=-1).reshape(-1, 3)
    depth = np.array([np.max(cavity @ eq[:, :3].T + eq[:, 3], axis=1) for eq in hulls]).min(axis=0)
    assert depth.min() > 0.9  # every cavity point is at least 0.9 mm outside every slab
    centroids = bottom.vertices[bottom.faces].mean(axis=1)
    gap = np.array([np.max(centroids @ eq[:, :3].T + eq[:, 3], axis=1) for eq in hulls]).min(axis=0)
    assert gap.max() < 1e-6  # every face centroid lies on a slab
    cube = _mesh(m3d.Manifold.cube((30.0,) * 3))
    assert len(slab_parts(*cube)) == 1  # convex: its own hull


def test_assembled_box_with_inner_stands_still():
    bodies = hollow_box() + [inner_box()]
    r = check_stability(bodies)
    assert r.stable, r.failures
    for b in r.bodies:
        assert b.max_move_mm < 0.3 and b.max_turn_deg < 0.3, b
    assert [b.support for b in r.bodies] == [TABLE, "box/bottom", "box/bottom"]
    assert r.simulated_s == pytest.approx(3.0) and r.steps < 720  # at rest early: the rest is not simulated
    assert check_stability(bodies) == r  # deterministic: equal figures (wall time excluded)


def test_stopping_at_rest_changes_no_figure_beyond_the_creep_bound():
    """A world that comes to rest stops early (poses quiet over two windows) with the full run's verdict."""
    bodies = hollow_box() + [inner_box()]
    early = check_stability(bodies)
    full = check_stability(bodies, rest_s=None)  # every one of the 720 steps simulated
    assert full.steps == 720 and early.steps < 720 and early.stable == full.stable
    assert early.simulated_s == full.simulated_s == pytest.approx(3.0)
    for a, b in zip(early.bodies, full.bodies, strict=True):
        assert a.support == b.support and a.failed == b.failed
        for name in ("max_move_mm", "final_move_mm", "rest_move_mm"):
            assert getattr(a, name) == pytest.approx(getattr(b, name), abs=0.05), name
        for name in ("max_turn_deg", "final_turn_deg", "rest_turn_deg"):
            assert getattr(a, name) == pytest.approx(getattr(b, name), abs=0.05), name


def test_a_toppling_body_is_never_at_rest_early():
    """The edge-balanced cube falls the same whether or not the run may stop at rest."""
    cube = _body("edge", m3d.Manifold.cube((60.0,) * 3, center=True).rotate((45.0, 0.0, 0.0)))
    early, full = check_stability([cube]), check_stability([cube], rest_s=None)
    assert not early.stable and early.body("edge").failed == full.body("edge").failed == ("move", "turn")
    assert early.body("edge").max_turn_deg == pytest.approx(full.body("edge").max_turn_deg, abs=0.5)


def _creeping(monkeypatch, turn_deg_per_step: float, move_mm_per_step: float) -> None:
    """Make the first dynamic body of every pybullet world creep as the check sees it: its reported pose is
    turned about the vertical through its centre and shifted along x by these amounts per step simulated.
    (Moving the body itself does not work: friction anchors pull it back to where it stood.)"""
    import pybullet

    from nestcraft.tasks.stability import assembly

    real_connect, real_step = pybullet.connect, pybullet.stepSimulation
    real_pose = pybullet.getBasePositionAndOrientation
    steps = {}

    def connect(*args, **kwargs) -> int:
        client = real_connect(*args, **kwargs)
        steps[client] = 0
        return client

    def step(physicsClientId: int = 0) -> None:
        real_step(physicsClientId=physicsClientId)
        steps[physicsClientId] += 1

    def pose(body: int, physicsClientId: int = 0):
        p, q = real_pose(body, physicsClientId=physicsClientId)
        if body != 1:  # the table is created first, then the bodies
            return p, q
        n = steps[physicsClientId]
        spin = pybullet.getQuaternionFromEuler([0.0, 0.0, np.radians(n * turn_deg_per_step)])
        _, q = pybullet.multiplyTransforms([0, 0, 0], spin, [0, 0, 0], q)
        return (p[0] + n * move_mm_per_step / assembly.UNIT_MM, p[1], p[2]), q

    monkeypatch.setattr(pybullet, "connect", connect)
    monkeypatch.setattr(pybullet, "stepSimulation", step)
    monkeypatch.setattr(pybullet, "getBasePositionAndOrientation", pose)


def test_a_body_creeping_below_the_rest_bounds_still_fails_when_the_run_stops_early(monkeypatch):
    """A cube turning 0.015 deg and sliding 0.006 mm per 0.25 s window (under REST_TURN_DEG and REST_MOVE_MM,
    so the world counts as at rest) turns 2.4 deg in 40 s: the full run fails it, and so does the early stop,
    which carries the creep on to the end of the run instead of freezing the last pose."""
    from nestcraft.tasks.stability import assembly

    window = assembly.REST_S * assembly.STEP_HZ
    turn, move = 0.015 / window, 0.006 / window
    assert 0.015 < assembly.REST_TURN_DEG and 0.006 < assembly.REST_MOVE_MM
    _creeping(monkeypatch, turn, move)
    cube = [_body("cube", m3d.Manifold.cube((40.0,) * 3, center=True))]
    full = check_stability(cube, seconds=40.0, rest_s=None).body("cube")
    early_run = check_stability(cube, seconds=40.0)
    early = early_run.body("cube")
    assert early_run.steps < 40 * assembly.STEP_HZ // 4  # it did stop early ...
    assert early_run.steps * turn < 0.1  # ... where it had turned too little to fail without the extrapolation
    assert full.failed == early.failed == ("turn",)
    assert full.rest_turn_deg == pytest.approx(39.5 * assembly.STEP_HZ * turn, rel=0.05)
    assert early.rest_turn_deg == pytest.approx(full.rest_turn_deg, rel=0.05)
    assert early.final_move_mm == pytest.approx(full.final_move_mm, rel=0.05)
    assert full.final_move_mm == pytest.approx(40.0 * assembly.STEP_HZ * move, rel=0.05)


def test_cube_balanced_on_an_edge_topples():
    cube = _body("edge", m3d.Manifold.cube((60.0,) * 3, center=True).rotate((45.0, 0.0, 0.0)))
    r = check_stability([cube])
    b = r.body("edge")
    assert not r.stable and b.failed == ("move", "turn")
    assert 40.0 < b.max_turn_deg < 60.0 and b.max_move_mm > 20.0  # it falls onto a face
    assert "piece 'edge' toppled" in b.reason and TABLE in b.reason
    level = check_stability([cube], tilt_deg=0.0).body("edge")
    assert level.max_turn_deg < 1.0  # a perfectly level table keeps the knife edge balanced: hence the tilt


def test_tall_piece_on_a_tiny_footprint_tips_over():
    r = check_stability([tower(base=2.0, top=40.0)])
    b = r.body("tower")
    assert not r.stable and b.max_turn_deg > 60.0 and "toppled over on the table" in b.reason
    upright = check_stability([tower(base=40.0, top=2.0)]).body("tower")
    assert upright.stable and upright.max_move_mm < 0.2 and upright.max_turn_deg < 0.2


def test_off_centre_lid_topples_and_a_supported_one_stays():
    r = check_stability(hollow_box(lid_shift=(60.0, 0.0, 0.0)) + [inner_box()])
    lid = r.body("box/top")
    assert not r.stable and [b.name for b in r.bodies if b.failed] == ["box/top"]
    assert lid.max_turn_deg > 45.0 and lid.support == "box/bottom"
    assert "piece 'box/top' toppled off 'box/bottom'" in lid.reason
    ok = check_stability(hollow_box(lid_shift=(35.0, 0.0, 0.0)) + [inner_box()])  # centre of mass over the rim
    assert ok.stable and ok.body("box/top").max_move_mm < 0.3 and ok.body("box/top").max_turn_deg < 0.3


def test_lid_on_a_steep_cut_slides_off_unless_friction_holds_it():
    n = (np.sin(np.radians(35.0)), 0.0, np.cos(np.radians(35.0)))  # tan 35 deg = 0.70
    slid = check_stability(hollow_box(cut_normal=n, cut_offset=0.0), friction=0.5).body("box/top")
    assert slid.max_move_mm > 10.0 and slid.max_turn_deg < 5.0
    assert slid.reason.startswith("piece 'box/top' slid") and "off 'box/bottom'" in slid.reason
    held = check_stability(hollow_box(cut_normal=n, cut_offset=0.0), friction=0.8).body("box/top")
    assert held.stable and held.max_move_mm < 0.3


def test_opened_box_keeps_the_inner_in_its_cavity():
    res = check_assembly(hollow_box(), [inner_box()])
    assert res.removed == ("box/top",) and res.stable, res.failures
    assert [b.name for b in res.opened.bodies] == ["box/bottom", "inner"]
    inner = res.opened.body("inner")
    assert inner.support == "box/bottom" and inner.max_move_mm < 0.3 and inner.max_turn_deg < 0.3
    assert res.assembled.body("box/top").max_move_mm < 0.3


def test_inner_left_floating_in_its_cavity_fails_by_the_height_it_sinks():
    res = check_assembly(hollow_box(), [inner_box(lift=5.0)], seconds=1.5)
    assert not res.stable
    inner = res.opened.body("inner")
    assert inner.final_move_mm == pytest.approx(5.0, abs=0.1) and inner.final_turn_deg < 0.1
    assert 5.0 < inner.max_move_mm < 7.0  # it overshoots by what it sinks into the floor on impact
    assert inner.reason.startswith("piece 'inner' fell 5.0 mm: nothing holds it")  # nothing touched it at first
    assert res.failures[0].startswith("assembled: piece 'inner'")


def test_check_assembly_needs_a_piece_to_lift_off():
    halves = hollow_box(cut_normal=(1.0, 0.0, 0.0), cut_offset=0.0)  # a vertical cut: both halves on the table
    with pytest.raises(NestingError, match="cannot open the level"):
        check_assembly(halves, [inner_box()])


def test_fixed_bowl_collides_as_its_exact_mesh():
    bottom, lid = hollow_box()
    fixed = Body(bottom.name, bottom.vertices, bottom.faces, fixed=True)
    r = check_stability([fixed, lid, inner_box()])
    assert r.stable and r.body("box/bottom").max_move_mm == 0.0
    assert r.body("inner").max_move_mm < 0.3 and r.body("inner").support == "box/bottom"
    off = check_stability([fixed, hollow_box(lid_shift=(60.0, 0.0, 0.0))[1]]).body("box/top")
    assert off.support == "box/bottom" and off.max_turn_deg > 45.0


def test_invalid_bodies_are_rejected():
    bottom, top = hollow_box()
    with pytest.raises(NestingError, match="unique"):
        check_stability([bottom, Body("box/bottom", top.vertices, top.faces)])
    with pytest.raises(MeshError, match="out of range"):
        check_stability([Body("bad", bottom.vertices, bottom.faces + len(bottom.vertices))])
    with pytest.raises(MeshError, match="box/bottom: not a closed 2-manifold"):
        check_stability([Body("box/bottom", bottom.vertices, bottom.faces[1:])])
    with pytest.raises(InputError, match="unknown decomposition"):
        check_stability([bottom], decomposition="coacd")


def test_drop_distance_finds_the_floor_under_a_sphere():
    bottom = hollow_box()[0]
    V, F = _mesh(m3d.Manifold.sphere(20.0, 32).translate((0.0, 0.0, 0.0)))
    d = drop_distance(V, F, bottom.vertices, bottom.faces)
    assert d == pytest.approx(V[:, 2].min() + 40.0, abs=1e-9)  # the cavity floor is at z = -40
    assert drop_distance(V, F, V + [0.0, 0.0, 100.0], F) == np.inf  # nothing below


def test_vhacd_parts_are_cached_by_content():
    V, F = _mesh(m3d.Manifold.cube((40.0,) * 3, center=True))
    parts = vhacd_parts(V, F)
    assert vhacd_parts(V.copy(), F.copy()) is parts
    volume = sum(ConvexHull(p).volume for p in parts)
    assert volume == pytest.approx(40.0**3, rel=0.05)


def test_quiet_stdout_silences_c_level_writes(capfd):
    with quiet_stdout():
        os.write(1, b"b3Warning: noise\n")
        with quiet_stdout():  # nested (or concurrent) uses share one redirection
            os.write(2, b"pybullet build time: noise\n")
        os.write(1, b"still quiet\n")
    os.write(1, b"kept\n")
    out, err = capfd.readouterr()
    assert out == "kept\n" and err == ""


def test_a_head_on_a_round_neck_topples_and_stands_once_cut_flat():
    """A 60 x 60 x 160 mm egg leaning 15° forward (a head on its neck) rolls over on its round end;
    `flat_base` cut 50 mm above its lowest point gives it a base it stands on."""
    from nestcraft.tasks.input.load import flat_base

    sphere = m3d.Manifold.sphere(1.0, 48).scale((30.0, 30.0, 80.0)).rotate((15.0, 0.0, 0.0))
    V, F = _mesh(sphere)
    egg = check_stability([Body("head", V, F)]).body("head")
    assert egg.failed and egg.max_turn_deg > 10.0
    Vb, Fb = flat_base(V, F, 50.0, "egg")
    cut = check_stability([Body("head", Vb, Fb)]).body("head")
    assert cut.failed == () and cut.max_move_mm < 0.5 and cut.max_turn_deg < 0.5


@pytest.mark.slow
def test_inner_level_that_rolls_on_the_table_stands_in_its_opened_parent():
    """A hollow egg leaning 15° (an inner level, cut at mid-height, a core in its cavity) rolls over on the
    table; held by a fixed cup, as in the bottom piece of its opened parent, both poses stand still."""
    lean = (15.0, 0.0, 0.0)
    egg = m3d.Manifold.sphere(1.0, 24).scale((30.0, 30.0, 80.0))  # 24 segments: 20x cheaper than 48, same roll
    shell = (egg - egg.scale((0.8, 0.8, 0.85))).rotate(lean)
    top, bottom = shell.split_by_plane((0.0, 0.0, 1.0), 0.0)
    core = egg.scale((0.785, 0.785, 0.835)).rotate(lean)
    pieces = [_body("egg/top", top), _body("egg/bottom", bottom)]
    inner = [_body("core", core)]
    alone = check_assembly(pieces, inner, removed=["egg/top"])
    assert not alone.stable and max(b.max_turn_deg for b in alone.assembled.bodies) > 10.0
    z0 = float(_mesh(shell)[0][:, 2].min())
    cup = (m3d.Manifold.cube((120.0, 120.0, 50.0), center=True).translate((0.0, 0.0, z0 + 15.0))
           - egg.scale((1.02, 1.02, 1.01)).rotate(lean))
    held = check_assembly(pieces, inner, removed=["egg/top"], support=[_body("parent/bottom", cup)],
                          ground_z=z0 - 10.0)
    assert held.stable, held.assembled.bodies + held.opened.bodies
    for b in held.assembled.bodies + held.opened.bodies:
        assert b.rest_move_mm < 2.0 and b.rest_turn_deg < 2.0
    with pytest.raises(NestingError, match="name the top pieces"):
        check_assembly(pieces, inner, support=[_body("parent/bottom", cup)])


def _tilted(bodies: list[Body], deg: float) -> list[Body]:
    """The bodies turned together by `deg` about the x axis (a display pose whose base is `deg` off level)."""
    a = np.radians(deg)
    R = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])
    return [Body(b.name, b.vertices @ R.T, b.faces, b.density, b.fixed) for b in bodies]


def test_resting_rotation_levels_the_facet_under_the_centre_of_mass():
    from nestcraft.tasks.stability.resting import resting_rotation, stable_facets

    V, F = _mesh(m3d.Manifold.cube((60.0, 60.0, 100.0), center=True))
    P = _tilted([Body("box", V, F)], 4.0)[0].vertices
    R, tilt = resting_rotation(P, np.zeros(3), 8.0)
    assert tilt == pytest.approx(4.0, abs=1e-9)
    turned = P @ R.T
    base = np.sort(turned[:, 2])[:4]
    assert np.ptp(base) < 1e-9  # the four base corners level again
    assert np.linalg.det(R) == pytest.approx(1.0) and np.allclose(R @ R.T, np.eye(3))
    normals, margins = stable_facets(P, np.zeros(3))
    assert len(normals) == 12 and np.allclose(margins, 0.0)  # over every face's centre, on its triangles' diagonal
    R12, tilt12 = resting_rotation(_tilted([Body("box", V, F)], 12.0)[0].vertices, np.zeros(3), 8.0)
    assert tilt12 == pytest.approx(12.0, abs=1e-9) and np.array_equal(R12, np.eye(3))  # too steep: a fall, kept
    R_off, off = resting_rotation(P, np.array([35.0, 0.0, 0.0]), 8.0)
    assert off > 45.0 and np.array_equal(R_off, np.eye(3))  # a centre beyond the base's edge: it cannot rest on it


def test_a_model_on_a_base_off_level_is_set_down_on_it_and_stands():
    """The box, lid and inner box turned 4 degrees (a papermesh's flat base off level, as the fsaverage inner
    skull's is by 3.9 degrees) are set down on the base first and stand. Without the set-down the whole model
    tips 4 degrees while settling and the lid's centre, 90 mm above the base edge, moves over 3 mm: a fall.
    The set-down is a turn from the display pose, so it spends the settling turn budget."""
    bodies = _tilted(hollow_box() + [inner_box()], 4.0)
    r = check_stability(bodies)
    assert r.stable, r.failures
    assert r.set_down_deg == pytest.approx(4.0, abs=1e-6)
    assert check_stability(bodies) == r  # deterministic with the set-down too
    for b in r.bodies:
        assert b.max_move_mm < 0.3 and b.max_turn_deg < 0.3, b
        assert 3.7 < b.settle_turn_deg < 4.3, b  # the set-down counts against the settling turn budget
    tight = check_stability(bodies, settle_turn_deg=3.0)  # so a budget under the set-down fails every body
    assert not tight.stable and all(b.failed == ("turn",) for b in tight.bodies)
    old = check_stability(bodies, rest_tilt_deg=0.0)
    assert not old.stable and old.set_down_deg == 0.0
    lid = old.body("box/top")
    assert lid.settle_move_mm > 3.0 and 3.5 < lid.settle_turn_deg < 5.0 and lid.rest_turn_deg < 0.5


def test_setting_down_keeps_a_real_fall_a_fall():
    """An off-centre lid on the 4-degree box still topples once set down; a box 12 degrees off its base (past
    REST_TILT_DEG) is not set down and fails as it tips."""
    shifted = check_stability(_tilted(hollow_box(lid_shift=(60.0, 0.0, 0.0)) + [inner_box()], 4.0))
    assert not shifted.stable and shifted.set_down_deg > 0.0
    assert [b.name for b in shifted.bodies if b.failed] == ["box/top"] and shifted.body("box/top").max_turn_deg > 45
    steep = check_stability(_tilted(hollow_box() + [inner_box()], 12.0))
    assert not steep.stable and steep.set_down_deg == 0.0
    assert all(b.settle_turn_deg > 8.0 for b in steep.bodies)


def test_shrink_hull_from_the_centroid_equals_the_linear_program():
    """The vertices' centroid as interior point gives the vertices the Chebyshev centre (linprog) gave, up to
    round-off and order, on random hulls of every shape: fat, flat slabs (the centroid too shallow: the linear
    program is used) and slabs thinner than twice the margin (nothing left, by both methods)."""
    from nestcraft.tasks.stability.physics import INTERIOR_DEPTH, shrink_hull, shrink_hull_by_linprog

    rng = np.random.default_rng(7)
    kinds = {"fat": 0, "thin": 0, "gone": 0, "shallow": 0}
    for _ in range(200):
        P = rng.normal(size=(int(rng.integers(4, 60)), 3)) * rng.uniform(0.05, 30.0, size=3)
        by = float(rng.choice([0.01, 0.1, 1.0]))
        new, old = shrink_hull(P, by), shrink_hull_by_linprog(P, by)
        if len(old) == 0:
            assert len(new) == 0
            kinds["gone"] += 1
            continue
        d = np.linalg.norm(new[:, None] - old[None], axis=2)
        assert max(d.min(axis=1).max(), d.min(axis=0).max()) < 1e-9 * np.ptp(P, axis=0).max()
        assert ConvexHull(new).volume == pytest.approx(ConvexHull(old).volume, rel=1e-9)
        hull = ConvexHull(P)
        eq = hull.equations
        depth = -(eq[:, :3] @ P[hull.vertices].mean(axis=0) + eq[:, 3] + by).max()
        kinds["shallow" if depth <= INTERIOR_DEPTH * by else "thin" if np.ptp(P, axis=0).min() < 1.0 else "fat"] += 1
    assert min(kinds.values()) > 0, kinds  # every path was taken


def test_cross_equals_numpy_bitwise():
    from nestcraft.tasks.stability.convex_parts import _cross

    rng = np.random.default_rng(3)
    for sa, sb in (((40, 3), (40, 3)), ((6, 3, 3), (6, 3, 3)), ((5, 1, 3), (1, 4, 3)), ((4, 3), (3,))):
        a, b = rng.normal(size=sa), rng.normal(size=sb)
        assert np.array_equal(_cross(a, b), np.cross(a, b))


def test_cached_obj_text_is_the_shrunk_hulls_in_simulation_units(tmp_path):
    from nestcraft.tasks.stability import assembly
    from nestcraft.tasks.stability.physics import read_obj_parts, write_hulls_obj

    bowl = hollow_box()[0]
    s = shell_inertia(bowl.vertices, bowl.faces, bowl.density)
    parts, local, text = assembly._hulls(bowl, s, slab_parts, "slab", {})
    write_hulls_obj(tmp_path / "a.obj", local, 1.0 / assembly.UNIT_MM)
    assert (tmp_path / "a.obj").read_text() == text
    back = read_obj_parts(tmp_path / "a.obj")
    assert len(back) == len(local) > 1
    for p, q in zip(back, local, strict=True):
        assert ConvexHull(p).volume == pytest.approx(ConvexHull(q / assembly.UNIT_MM).volume, rel=1e-6)


def test_stop_early_skips_the_second_pose_of_a_failing_level_only():
    """The floating inner box fails in both poses. With `stop_early` the first pose's result is that of the full
    check and the other is marked not simulated; the level fails and names the simulated pose's failures. A
    standing level is checked in full, whichever pose goes first."""
    from nestcraft.tasks.stability.assembly import not_simulated

    pieces, inner = hollow_box(), [inner_box(lift=5.0)]
    full = check_assembly(pieces, inner, seconds=1.0)
    assert not full.assembled.stable and not full.opened.stable
    quick = check_assembly(pieces, inner, seconds=1.0, stop_early=True)
    assert quick.assembled == full.assembled and quick.opened == not_simulated("opened")
    assert not quick.opened.simulated and quick.opened.bodies == () and quick.opened.steps == 0
    assert not quick.stable and quick.failures == full.assembled.failures and quick.removed == full.removed
    other = check_assembly(pieces, inner, seconds=1.0, stop_early=True, first="opened")
    assert other.opened == full.opened and not other.assembled.simulated
    assert not other.stable and other.failures == full.opened.failures
    standing = check_assembly(pieces, [inner_box()], seconds=1.0)
    for first in ("assembled", "opened"):
        again = check_assembly(pieces, [inner_box()], seconds=1.0, stop_early=True, first=first)
        assert again == standing and again.stable and again.opened.simulated
    with pytest.raises(InputError, match="first pose"):
        check_assembly(pieces, inner, first="lid")
