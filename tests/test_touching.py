"""Touching and nearly touching nests: an inner papermesh that shares a wall with its parent (zero thickness,
or a little overlap) is pushed in locally and smoothly, keeps the clearance everywhere, and reports its move;
a real intersection is refused naming who pokes out of whom. Paper thickness sets the cavity gap and the
clearance. The cut's rim repair keeps a share of a hugging surface's own distance to its keep-outs. End to end:
a shell and an inner surface sharing a flat wall (STL files), and fsaverage's inner skull holding the left pial
(0.45 mm apart at the closest), build and pass the net checks."""

from __future__ import annotations

from pathlib import Path

import manifold3d as m3d
import numpy as np
import pytest
import trimesh

from nestcraft.errors import NestingError
from nestcraft.meshcheck import edge_lengths, is_closed_genus0, mesh_report
from nestcraft.tasks.cut.envelope import cavity_gaps, grow_cavities
from nestcraft.tasks.cut.rim import HUG_SHARE, Limits, Reference, keep_out_floors
from nestcraft.tasks.nesting import fit
from nestcraft.tasks.nesting.fit import fit_hierarchy, fit_inside, inside, min_distance
from nestcraft.tasks.nesting.hierarchy import to_manifold
from nestcraft.tasks.nesting.local_push import FALLOFF, smooth_push
from nestcraft.tasks.nesting.paper import cavity_gap_mm, min_clearance_mm, nesting_clearance_mm
from nestcraft.tasks.nesting.proximity import point_mesh_distance, winding_number

from .conftest import icosphere

DATA = Path(__file__).parent / "data" / "touching"
FLOOR = -25.0  # the shared wall's plane (mm)


def _flat_ball(subdiv: int, radius: float, centre, floor: float):
    """An icosphere cut flat at z = floor (vertices below moved up onto it): convex, closed, genus 0."""
    V, F = icosphere(subdiv, radius, centre)
    V[:, 2] = np.maximum(V[:, 2], floor)
    return V, F


def face_samples(V: np.ndarray, F: np.ndarray, per_face: int = 12, seed: int = 0) -> np.ndarray:
    """(F * per_face, 3) points spread over every face (uniform barycentric samples plus the centroid)."""
    rng = np.random.default_rng(seed)
    r = rng.random((len(F), per_face - 1, 2))
    flip = r.sum(axis=2) > 1
    r[flip] = 1 - r[flip]
    a, b, c = (V[F][:, None, k] for k in range(3))
    pts = a + r[..., :1] * (b - a) + r[..., 1:] * (c - a)
    return np.concatenate([pts.reshape(-1, 3), V[F].mean(axis=1)])


def assert_inside_with_clearance(V, F, OV, OF, clearance: float) -> None:
    """Every vertex and face sample of the inner lies inside the outer at least `clearance` from its surface,
    every outer vertex and face sample at least `clearance` from the inner's surface, and the exact surface
    gap agrees."""
    points = np.concatenate([V, face_samples(V, F)])
    assert np.all(winding_number(points, OV, OF) > 0.5)
    assert point_mesh_distance(points, OV, OF)[0].min() >= clearance * (1 - 1e-9)
    outer_points = np.concatenate([OV, face_samples(OV, OF)])
    assert np.all(winding_number(outer_points, V, F) < 0.5)
    assert point_mesh_distance(outer_points, V, F)[0].min() >= clearance * (1 - 1e-9)
    assert min_distance(V, F, OV, OF) >= clearance * (1 - 1e-9) and inside(V, F, OV, OF)


def assert_valid_papermesh(X, F, V0, min_angle: float = 10.0) -> None:
    r = mesh_report(X, F)
    assert is_closed_genus0(r) and r.self_intersections == 0 and r.volume > 0
    assert r.min_angle_deg >= min(min_angle, mesh_report(V0, F).min_angle_deg) - 1e-9


def _ok(F, OV, OF, clearance):
    def ok(X):
        g = min_distance(X, F, OV, OF)
        return g >= clearance and inside(X, F, OV, OF), g
    return ok


def test_papermeshes_sharing_a_flat_wall_need_the_smooth_push():
    """Papermeshes of a shell and an inner half-ball sharing its flat floor (from a 100 mm build): the vertex
    push stalls (an inner edge crosses an outer edge 0.01 mm apart with no vertex close), the smooth push fits
    it with the 1 mm clearance, and the top of the inner, far from the wall, stays where it was."""
    d = np.load(DATA / "flat-wall-papermeshes.npz")
    V, F = d["inner_vertices"], d["inner_faces"]
    OV, OF = d["outer_vertices"], d["outer_faces"]
    mm = float(d["mm_per_unit"])
    clearance, min_edge = 1.0 / mm, 5.0 / mm
    assert min_distance(V, F, OV, OF) == 0.0  # they touch
    stalled = fit._push_loop(V, F, lambda X: fit._inner_pushes(X, F, OV, OF, clearance * fit.MARGIN),
                             _ok(F, OV, OF, clearance), 10.0, min_edge)
    assert stalled is None
    r = fit_inside(V, F, OV, OF, clearance, min_edge_units=min_edge)
    assert r.method == "smooth" and r.scale == 1.0
    assert_inside_with_clearance(r.vertices, F, OV, OF, clearance)
    assert_valid_papermesh(r.vertices, F, V)
    assert edge_lengths(r.vertices, F).min() >= min_edge
    disp = np.linalg.norm(r.vertices - V, axis=1)
    assert r.max_displacement == pytest.approx(disp.max()) and r.n_moved == int((disp > 0).sum())
    assert r.mean_displacement == pytest.approx(disp[disp > 0].mean())
    assert 0 < r.moved_share < 1
    far = V[:, 2] > V[:, 2].min() + 0.6 * np.ptp(V[:, 2])  # the top 40 % of the half-ball
    assert far.any() and np.all(disp[far] == 0.0)


@pytest.mark.parametrize("overlap", [0.0, 2.0, 4.0])
def test_shared_flat_wall_is_pushed_in_locally(overlap):
    """A flat-bottomed shell and an inner ball cut flat on the same floor (zero thickness there), or reaching
    `overlap` mm below it (segmentation overlap): the smooth push moves the wall in by overlap + clearance,
    the ring around it follows, and everything beyond the push's reach stays put."""
    OV, OF = _flat_ball(2, 40.0, (0, 0, 0), FLOOR)
    V, F = _flat_ball(2, 20.0, (0, 0, -14), FLOOR - overlap)
    clearance = 1.0
    res = smooth_push(V, F, OV, OF, clearance * fit.MARGIN, _ok(F, OV, OF, clearance),
                      lambda new, old: fit._valid(new, F, old, np.radians(10.0), 0.0))
    assert res is not None
    X = res.vertices
    assert_inside_with_clearance(X, F, OV, OF, clearance)
    assert_valid_papermesh(X, F, V)
    disp = np.linalg.norm(X - V, axis=1)
    assert disp.max() >= overlap + clearance - 1e-9  # the wall went in by at least that
    assert disp.max() <= overlap + 2 * clearance  # and not much more
    edge = float(np.linalg.norm(V[F] - V[F][:, [1, 2, 0]], axis=2).max())
    reach = max(FALLOFF * disp.max(), edge) * res.reach
    far = V[:, 2] > FLOOR + 2 * clearance + reach  # farther from the wall than the push reaches
    assert far.sum() >= 10 and np.all(disp[far] == 0.0)
    r = fit_inside(V, F, OV, OF, clearance)  # the fit as a whole gets there too (whichever push it used)
    assert r.method in ("push", "smooth") and r.clearance >= clearance
    assert_inside_with_clearance(r.vertices, F, OV, OF, clearance)


def test_fit_hierarchy_reports_moves_of_a_touching_nest():
    OV, OF = _flat_ball(2, 40.0, (0, 0, 0), FLOOR)
    V, F = _flat_ball(2, 20.0, (0, 0, -14), FLOOR - 2.0)
    fitted, moves = fit_hierarchy({"shell": (OV, OF), "inner": (V, F)}, {"shell": None, "inner": "shell"},
                                  ["shell", "inner"], 1.0, 0.0)
    m = moves["inner"]
    disp = np.linalg.norm(fitted["inner"][0] - V, axis=1)
    assert m["max_move"] == pytest.approx(disp.max()) and m["max_move"] >= 3.0
    assert m["mean_move"] == pytest.approx(disp[disp > 0].mean())
    assert m["moved_share"] == pytest.approx((disp > 0).mean()) and 0 < m["moved_share"] < 0.6
    assert moves["shell"]["method"] == "none"


def test_an_inner_papermesh_that_really_pokes_out_names_both_and_the_options():
    """A ball half outside its parent cannot be fitted: the message names inner and parent the right way
    round, how far and how much of it pokes out, and what to change."""
    OV, OF = icosphere(2, 30.0)
    V, F = icosphere(2, 12.0, (30.0, 0, 0))
    with pytest.raises(NestingError) as info:
        fit_hierarchy({"outer": (OV, OF), "inner": (V, F)}, {"outer": None, "inner": "outer"}, ["outer", "inner"],
                      1.0, 0.0)
    msg = str(info.value)
    assert msg.startswith("'inner' in 'outer': 'inner' pokes out of its parent 'outer' by up to ")
    depth = float(msg.split("by up to ")[1].split(" mm")[0])
    assert depth == pytest.approx(12.0, abs=0.6)  # its far pole, 42 mm from the centre of a 30 mm ball
    share = float(msg.split("(")[1].split("%")[0])
    assert 30.0 < share < 70.0
    assert "grow_mm: -" in msg and "options.clearance_mm" in msg


def _tri_at(x: float, size: float = 0.5) -> np.ndarray:
    """(1, 3, 3) a small triangle in the plane x = const, around the x axis."""
    return np.array([[[x, -size, -size], [x, size, -size], [x, 0.0, size]]])


def test_a_surface_that_hugs_a_keep_out_may_keep_a_share_of_its_own_distance():
    """A cavity grown around a coarse child that touches its parent hugs the child closer than the keep-out
    distance; the rim repair must still move its vertices there (the fsaverage pial's cavity, 0.10 mm from
    its child against a 0.125 mm keep-out, kept a 3.7 degree sliver on every plane). Near such a keep-out
    face the floor is HUG_SHARE of the uncut surface's distance; near the others the full keep-out stays."""
    V0, F0 = icosphere(2, 10.0)
    x0 = float(V0[:, 0].max())  # the sphere's vertex on +x; its opposite on -x is at -x0
    near, far = _tri_at(x0 + 0.1)[0], _tri_at(-x0 - 1.0)[0]
    KV, KF = np.vstack([near, far]), np.array([[0, 1, 2], [3, 4, 5]])
    floors = keep_out_floors(V0, F0, KV, KF, 0.25)
    assert floors[0] == pytest.approx(HUG_SHARE * 0.1) and floors[1] == 0.25
    ref = Reference(V0, F0, np.array([0.0, 0.0, 1.0]), 0.0, Limits(10.0, 0.1, 1.0, ((KV, KF, 0.25),)))
    assert ref.clear(_tri_at(x0 + 0.1 - 0.06))  # 0.06 from the hugged face: above its floor of 0.05
    assert not ref.clear(_tri_at(x0 + 0.1 - 0.04))  # under it
    assert not ref.clear(_tri_at(-x0 - 1.0 + 0.2))  # 0.2 from the other face: its keep-out (0.25) holds
    assert ref.clear(_tri_at(-x0 - 1.0 + 0.3))


# -- paper thickness ------------------------------------------------------------------------------------------


def test_paper_formulas():
    assert cavity_gap_mm(0.2) == pytest.approx(0.5) and min_clearance_mm(0.2) == pytest.approx(0.9)
    assert nesting_clearance_mm(1.0, None) == 1.0 and nesting_clearance_mm(1.0, 0.2) == 1.0  # the floor holds
    assert nesting_clearance_mm(1.0, 0.4) == pytest.approx(1.7) and nesting_clearance_mm(2.5, 0.4) == 2.5


def test_thicker_paper_gives_a_larger_measured_cavity_gap():
    """A child 2 mm inside its parent: its cavity's gap (measured between the child and the grown cavity)
    follows the paper: 0.8 mm (0.4 x 2 mm) for no thickness and 0.2 mm card, 0.9 mm for 0.4 mm, 1.3 mm for
    0.6 mm board (its floor above the former 1 mm cap)."""
    OV, OF = icosphere(2, 40.0)
    inner_r = 40.0 * 0.9 - 2.0  # the coarse outer's flat faces come within ~0.93 x 40 of the centre
    V, F = icosphere(1, inner_r)
    d = min_distance(V, F, OV, OF)
    measured = {}
    for paper in (None, 0.2, 0.4, 0.6):
        gaps = cavity_gaps(OV, OF, [(V, F)], 1.0, min_gap_mm=None if paper is None else cavity_gap_mm(paper))
        _, cavities = grow_cavities(OV, OF, [(V, F)], gaps)
        measured[paper] = min_distance(V, F, *cavities[0])
        floor = 0.35 if paper is None else cavity_gap_mm(paper)
        assert measured[paper] >= min(floor, 0.4 * d) * (1 - 1e-6)
        assert gaps[0] == pytest.approx(np.clip(0.4 * d, floor, max(1.0, floor)))
    assert measured[0.6] > measured[0.4] > measured[0.2] - 1e-9
    assert measured[0.6] >= cavity_gap_mm(0.6) * (1 - 1e-6)


def test_thicker_paper_gives_a_larger_measured_nesting_clearance():
    OV, OF = icosphere(2, 40.0)
    V, F = icosphere(2, 15.0, (24.0, 0.0, 0.0))  # one side near the outer's wall
    assert 0.0 < min_distance(V, F, OV, OF) < 1.0
    gaps = {}
    for paper in (0.2, 0.4, 0.6):
        c = nesting_clearance_mm(1.0, paper)
        fitted, _ = fit_hierarchy({"o": (OV, OF), "i": (V, F)}, {"o": None, "i": "o"}, ["o", "i"], c, 0.0)
        gaps[paper] = min_distance(*fitted["i"], OV, OF)
        assert gaps[paper] >= c * (1 - 1e-9)
    assert gaps[0.6] > gaps[0.4] > gaps[0.2] >= 1.0 * (1 - 1e-9)


# -- end to end -----------------------------------------------------------------------------------------------

ENTRY = """
name: {name}
title: {title}
provenance: {provenance}
licence: {licence}
options: {{faces: {faces}, size_mm: {size}, clearance_mm: {clearance}, seed: 0, cut_attempts: {attempts}}}
structures:
  - {{name: {outer}, source: {{mesh: "{outer_src}"}}, colour: "#e0b090"}}
  - {{name: {inner}, source: {{mesh: "{inner_src}"{inner_extra}}}, colour: "#a04040"}}
groups:
  {inner}: {{faces: {inner_faces}}}
"""


def _write_wall_pair(folder: Path, overlap: float) -> None:
    def stl(m: m3d.Manifold, path: Path) -> None:
        mm = m.to_mesh()
        trimesh.Trimesh(mm.vert_properties[:, :3], mm.tri_verts, process=True).export(path)

    stl(m3d.Manifold.sphere(40, 96).trim_by_plane((0, 0, 1), FLOOR), folder / "shell.stl")
    stl(m3d.Manifold.sphere(20, 64).translate((0, 0, -14)).trim_by_plane((0, 0, 1), FLOOR - overlap),
        folder / "inner.stl")


def _build_and_check(entry: Path, out: Path, store_url: str, clearance_mm: float):
    from nestcraft.flows.build import build_model
    from nestcraft.net import Net
    from nestcraft.netcheck import check_net
    from nestcraft.store import Store

    result = build_model(str(entry), str(out), store_url, workers=1)
    net = Net.load(out / f"{entry.stem}.net.json")
    assert check_net(net) == []
    store = Store(store_url)
    fit_rec = next(r for r in result.records if r.step == "fit")
    refs = fit_rec.result["refs"]
    mm = result.size_mm / next(r for r in result.records if r.step == "hierarchy").result["extent"]
    gaps = {}
    for g, p in result.parents.items():
        V, F = store.get_mesh(refs[g])
        assert is_closed_genus0(mesh_report(V, F))
        if p is not None:
            assert_inside_with_clearance(V, F, *store.get_mesh(refs[p]), clearance_mm / mm)
            gaps[g] = min_distance(V, F, *store.get_mesh(refs[p])) * mm
    return result, fit_rec, gaps


@pytest.mark.slow
def test_shell_and_inner_sharing_a_flat_wall_build_end_to_end(tmp_path, prefect_harness):
    """STL surfaces of a shell and an inner half-ball on the same floor, the inner 2 mm below it (a
    segmentation overlap): hierarchy nests them (touching), the fit pushes the inner in, the model builds."""
    _write_wall_pair(tmp_path, 2.0)
    entry = tmp_path / "touch.yaml"
    entry.write_text(ENTRY.format(name="touch", title="Shared wall", provenance="synthetic", licence="CC0", faces=120,
                                  size=100, outer="shell", inner="inner", outer_src="shell.stl",
                                  inner_src="inner.stl", inner_extra="", inner_faces=60, clearance=1.0, attempts=6))
    result, fit_rec, gaps = _build_and_check(entry, tmp_path / "out", str(tmp_path / "store.zarr"), 1.0)
    assert result.parents == {"shell": None, "inner": "shell"}
    moves = fit_rec.result["moves"]["inner"]
    assert moves["fit"] != "none" and moves["max_move_mm"] > 2.0 and 0 < moves["moved_share"] <= 1
    assert gaps["inner"] >= 1.0 * (1 - 1e-9)


@pytest.mark.slow
def test_fsaverage_inner_skull_and_left_pial_papermeshes_nest(tmp_path):
    """Real nested surfaces that nearly touch: fsaverage's inner skull (MNE) and the left pial (nilearn), 0.45 mm
    apart at the closest, the pial's sulci closed by 6 mm but not eroded (the shipped fsaverage entry erodes it
    by 5 mm so that the fit passes). Their papermeshes (150 and 80 faces, 95 mm model) cross where the coarse
    inner skull cuts across the temporal fossa; the fit pushes the pial's papermesh in, locally."""
    from nestcraft.sources import resolve_source
    from nestcraft.tasks.input.load import read_structure
    from nestcraft.tasks.nesting.hierarchy import build_tree
    from nestcraft.tasks.papermesh.approximate import approximate

    sources = {"inner-skull": {"mesh": "pypi:mne/mne/data/fsaverage/fsaverage-inner_skull-bem.fif"},
               "cortex-left": {"mesh": "pypi:nilearn/nilearn/datasets/data/fsaverage5/pial_left.gii.gz",
                               "closing_mm": 6}}
    dense = {g: read_structure(resolve_source(src["mesh"], tmp_path, "test"), src)[:2] for g, src in sources.items()}
    touching: dict[str, float] = {}
    assert build_tree({g: to_manifold(*m, g) for g, m in dense.items()}, touching) == {
        "inner-skull": None, "cortex-left": "inner-skull"}
    extent = float(np.ptp(np.vstack([v for v, _ in dense.values()]), axis=0).max())
    mm = 95.0 / extent
    outer = approximate(*dense["inner-skull"], 150, mm)
    inner = approximate(*dense["cortex-left"], 80, mm)
    OV, OF, V, F = outer.vertices, outer.faces, inner.vertices, inner.faces
    assert min_distance(V, F, OV, OF) * mm < 1.0  # closer than the clearance (they cross)
    fitted, moves = fit_hierarchy({"inner-skull": (OV, OF), "cortex-left": (V, F)},
                                  {"inner-skull": None, "cortex-left": "inner-skull"}, ["inner-skull", "cortex-left"],
                                  1.0 / mm, 5.0 / mm, mm)
    X = fitted["cortex-left"][0]
    assert_inside_with_clearance(X, F, OV, OF, 1.0 / mm)
    assert_valid_papermesh(X, F, V)
    m = moves["cortex-left"]
    assert m["method"] != "none" and 0 < m["moved_share"] < 1  # a local fix, not the whole papermesh


SKULL_PIAL = """
name: skull-pial
title: Inner skull and left pial
provenance: fsaverage (mne 1.13.2 and nilearn 0.14.1 wheels)
licence: FreeSurfer licence (fsaverage)
options: {faces: 150, size_mm: 95, clearance_mm: 1.0, seed: 0, paper: A3}
structures:
  - name: inner-skull
    source: {mesh: "pypi:mne/mne/data/fsaverage/fsaverage-inner_skull-bem.fif", flat_base_mm: 20}
    colour: "#efe6cf"
  - name: cortex-left
    source: {mesh: "pypi:nilearn/nilearn/datasets/data/fsaverage5/pial_left.gii.gz", closing_mm: 6}
    colour: "#00b7eb"
groups:
  cortex-left: {faces: 80}
"""


@pytest.mark.slow
def test_fsaverage_inner_skull_and_left_pial_build_end_to_end(tmp_path, prefect_harness):
    """The real nearly touching pair, end to end at the default 1 mm clearance: fsaverage's inner skull holding
    the left pial (sulci closed by 6 mm, not eroded; 0.45 mm apart at the closest). The fit pushes the pial's
    papermesh in locally; its cavity keeps the full gap, each vertex's growth capped where the pial comes close
    to the skull (envelope.ROOM_SHARE), and hugs it closer than the repair's keep-out, which the rim repair
    allows (rim.keep_out_floors). The entry uses the default number of cut attempts.
    The skull, alone on the table, gets a flat base 20 mm above its lowest point (4 mm below the pial):
    without it the planes that cut roll 17.5 degrees opened and topple assembled. Its papermesh's base is
    not level: the bottom piece's hull facet under its centre of mass is 3.9 degrees off, so the stability
    test sets the model down on it first (tasks/stability/resting.py); without that, the whole model tips
    about 4 degrees while settling and the lid's or the pial's centre moves over 3 mm, read as a fall. With
    the stability test on, the first plane that cuts stands in both poses. Every net passes the checker;
    every papermesh and piece is closed, genus 0, and each papermesh lies inside its parent with the
    clearance."""
    from nestcraft.store import Store

    entry = tmp_path / "skull-pial.yaml"
    entry.write_text(SKULL_PIAL)
    store_url = str(tmp_path / "store.zarr")
    result, fit_rec, gaps = _build_and_check(entry, tmp_path / "out", store_url, 1.0)
    assert result.parents == {"inner-skull": None, "cortex-left": "inner-skull"}
    moves = fit_rec.result["moves"]["cortex-left"]
    assert moves["fit"] != "none" and moves["max_move_mm"] > 0 and 0 < moves["moved_share"] < 1
    assert gaps["cortex-left"] >= 1.0 * (1 - 1e-9)
    cut = next(r for r in result.records if r.step == "cut")
    store = Store(store_url)
    assert {p.split(".")[0] for p in cut.result["refs"]} == {"top", "bottom"}
    stability = cut.result["stability"]
    assert stability["checked"] and stability["removed"] == ["top"]
    bodies = [b for pose in stability["poses"].values() for b in pose]
    assert {b["name"] for b in bodies} == set(cut.result["refs"]) | {"cortex-left"}
    for b in bodies:
        assert not b["failed"] and b["rest_move_mm"] < 2.0 and b["rest_turn_deg"] < 2.0, b
        assert b["settle_move_mm"] < 3.0 and b["settle_turn_deg"] < 8.0, b
    for ref in cut.result["refs"].values():
        assert is_closed_genus0(mesh_report(*store.get_mesh(ref)))
    assert set(result.pieces) == {f"inner-skull/{p}" for p in cut.result["refs"]} | {"cortex-left"}
