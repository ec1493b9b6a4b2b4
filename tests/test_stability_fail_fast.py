"""`check_stability(fail_fast=True)` ends a run once its verdict can no longer be `stable`, and changes nothing else.

Every figure the verdict reads is a running maximum (settling move and turn up to the settled sample, rest move
and turn from it on), so the samples so far failing a body means the whole run fails it. The cases are the test
geometry of `tests/test_stability.py`: an inner box left floating in its cavity (it falls), a cube balanced on
an edge and a tower on a 2 mm footprint (they topple), a model 4 degrees off its base that is not set down (the
whole model rocks onto its base), a lid on a steep cut (it slides) and the standing box (it passes).
"""

from __future__ import annotations

import manifold3d as m3d
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nestcraft.tasks.stability import assembly
from nestcraft.tasks.stability.assembly import (
    SAMPLE_EVERY,
    STEP_HZ,
    SUPPORT_STEPS,
    StabilityResult,
    check_assembly,
    check_stability,
    not_simulated,
)
from tests.test_stability import _body, _creeping, _tilted, hollow_box, inner_box, tower

STEEP = (np.sin(np.radians(35.0)), 0.0, np.cos(np.radians(35.0)))  # a cut at 35 degrees: tan 35 = 0.70 > 0.5


def _failing_cases() -> dict[str, tuple[list, dict]]:
    edge = _body("edge", m3d.Manifold.cube((60.0,) * 3, center=True).rotate((45.0, 0.0, 0.0)))
    return {
        "falls": ([hollow_box()[0], inner_box(lift=5.0)], {}),
        "topples": ([edge], {}),
        "tips": ([tower(base=2.0, top=40.0)], {}),
        "rocks": (_tilted(hollow_box() + [inner_box()], 4.0), {"rest_tilt_deg": 0.0}),
        "slides": (hollow_box(cut_normal=STEEP, cut_offset=0.0), {"friction": 0.5}),
    }


FAILING = _failing_cases()
FAILS = {"falls": ["inner"], "topples": ["edge"], "tips": ["tower"], "rocks": ["box/bottom", "box/top", "inner"],
         "slides": ["box/top"]}  # the bodies the full run fails
FIRST = {**FAILS, "rocks": ["box/bottom"]}  # those failed when the run stops (the whole model rocks: first the base)


def _assert_stopped_early(fast: StabilityResult, full: StabilityResult) -> None:
    """`fast` is `full` stopped at its first certain failure: same verdict, fewer steps, figures of a prefix."""
    assert not full.stable and not fast.stable  # the same verdict
    assert fast.steps < full.steps and fast.steps % SAMPLE_EVERY == 0 and fast.steps >= SUPPORT_STEPS
    assert fast.simulated_s == full.simulated_s and fast.parts == full.parts and fast.pose == full.pose
    assert fast.set_down_deg == full.set_down_deg
    stopped = f"when the test stopped at {fast.steps / STEP_HZ:.2f} s, once it failed"
    for a, b in zip(fast.bodies, full.bodies, strict=True):
        assert a.name == b.name and a.mass_g == b.mass_g and a.support == b.support
        assert set(a.failed) <= set(b.failed)  # a test failed so far fails the whole run
        assert (stopped in a.reason) if a.failed else a.reason == ""
        for name in ("max_move_mm", "max_turn_deg", "settle_move_mm", "settle_turn_deg", "rest_move_mm",
                     "rest_turn_deg"):
            assert getattr(a, name) <= getattr(b, name), name  # maxima over the samples up to the stop


@pytest.mark.parametrize("case", sorted(FAILING))
def test_a_failing_check_stops_once_it_failed_with_the_full_runs_verdict(case):
    bodies, kw = FAILING[case]
    full = check_stability(bodies, **kw)
    fast = check_stability(bodies, fail_fast=True, **kw)
    _assert_stopped_early(fast, full)
    assert [b.name for b in fast.bodies if b.failed] == FIRST[case]  # the failing body is named
    assert [b.name for b in full.bodies if b.failed] == FAILS[case]
    assert check_stability(bodies, fail_fast=True, **kw) == fast  # deterministic


def test_the_failures_are_certain_long_before_the_run_ends():
    """The floating box has fallen past the 3 mm settling limit before gravity is fully on (RAMP_S), the toppling
    cube has slid 3 mm in its first third of a second: there the runs stop, not at 1 s and 1.5 s."""
    falls = check_stability(FAILING["falls"][0], fail_fast=True)
    inner = falls.body("inner")
    assert falls.steps <= assembly.RAMP_S * STEP_HZ and inner.failed == ("move",)
    assert 3.0 < inner.settle_move_mm < 7.0 and inner.reason.startswith("piece 'inner' fell")
    topples = check_stability(FAILING["topples"][0], fail_fast=True)
    assert topples.steps < STEP_HZ / 3 and 3.0 < topples.body("edge").settle_move_mm < 5.0


@pytest.mark.parametrize("tilt", [0.0, 4.0])
def test_a_passing_check_gives_the_very_same_result(tilt):
    """The standing box (and the same box 4 degrees off level, set down on its base) is never stopped: its
    result equals the one without fail_fast (wall time excluded), its early stop at rest included."""
    bodies = _tilted(hollow_box() + [inner_box()], tilt)
    plain = check_stability(bodies)
    fast = check_stability(bodies, fail_fast=True)
    assert plain.stable and fast == plain and fast.steps < 720
    assert check_stability(bodies, fail_fast=True, rest_s=None) == check_stability(bodies, rest_s=None)


def test_check_assembly_with_stop_early_and_fail_fast_judges_the_opened_pose_quickly():
    """As the plane search calls it: opened pose first, the other skipped once it fails, and that run stopped
    once the floating inner box has fallen. A standing level is checked in full, equal to the plain check."""
    pieces, floating = hollow_box(), [inner_box(lift=5.0)]
    plain = check_assembly(pieces, floating, stop_early=True, first="opened")
    fast = check_assembly(pieces, floating, stop_early=True, first="opened", fail_fast=True)
    assert fast.assembled == plain.assembled == not_simulated("assembled")
    _assert_stopped_early(fast.opened, plain.opened)
    assert not fast.stable and [f.split(":")[0] for f in fast.failures] == ["opened"]
    assert "piece 'inner' fell" in fast.failures[0]
    standing = check_assembly(pieces, [inner_box()])
    assert standing.stable
    assert check_assembly(pieces, [inner_box()], stop_early=True, first="opened", fail_fast=True) == standing


def test_a_failure_certain_only_after_settling_stops_once_the_rest_move_passes_2_mm(monkeypatch):
    """A cube creeping 3 mm/s moves 1.5 mm while it settles (under the 3 mm settling limit): it fails only when
    its rest move, from the settled pose at 0.5 s, passes 2 mm, 2/3 s later; the full run goes on to 3 s."""
    _creeping(monkeypatch, 0.0, 3.0 / STEP_HZ)
    cube = [_body("cube", m3d.Manifold.cube((40.0,) * 3, center=True))]
    full = check_stability(cube)
    fast = check_stability(cube, fail_fast=True)
    _assert_stopped_early(fast, full)
    b = fast.body("cube")
    assert full.steps == 720 and full.body("cube").failed == b.failed == ("move",)
    assert b.settle_move_mm < 3.0 and 2.0 < b.rest_move_mm < 2.1
    settled = assembly.SETTLE_S * STEP_HZ
    assert settled + 160 <= fast.steps <= settled + 160 + 2 * SAMPLE_EVERY  # 2 mm at 3 mm/s: 160 steps


def test_a_failure_known_only_from_the_extrapolation_gives_the_same_result(monkeypatch):
    """A cube creeping below the rest bounds is at rest early and fails only by its extrapolated creep (see
    tests/test_stability.py): nothing in its simulated part is certain, so fail_fast changes nothing."""
    window = assembly.REST_S * STEP_HZ
    _creeping(monkeypatch, 0.015 / window, 0.006 / window)
    cube = [_body("cube", m3d.Manifold.cube((40.0,) * 3, center=True))]
    plain = check_stability(cube, seconds=40.0)
    assert not plain.stable and plain.steps < 40 * STEP_HZ // 4
    assert check_stability(cube, seconds=40.0, fail_fast=True) == plain


def _random_run(rng: np.random.Generator, n: int, bodies: int) -> tuple[list, list, list]:
    """Samples of a random walk of `bodies` bodies (simulation units, xyzw) and display quaternions a few
    degrees off the first pose (a set-down)."""
    steps = rng.normal(size=(n, bodies, 3)) * rng.uniform(0.0, 0.0015, size=(1, bodies, 1))
    steps[0] = 0.0
    pos = np.cumsum(steps, axis=0) + rng.normal(size=(1, bodies, 3))
    spins = rng.normal(size=(n, bodies, 3)) * rng.uniform(0.0, 0.004, size=(1, bodies, 1))
    quat = np.empty((n, bodies, 4))
    for i in range(bodies):
        r = Rotation.random(random_state=int(rng.integers(1 << 30)))
        for k in range(n):
            r = Rotation.from_rotvec(spins[k, i]) * r if k else r
            quat[k, i] = r.as_quat()
    display = [(Rotation.from_rotvec(rng.normal(size=3) * 0.05) * Rotation.from_quat(quat[0, i])).as_quat().tolist()
               for i in range(bodies)]
    return [p for p in pos], [q for q in quat], display


def test_the_watch_says_failed_first_at_the_first_sample_whose_figures_fail():
    """On random walks of three bodies (one fixed), the running maxima of `_FailWatch` stop at exactly the first
    sample at which the result's own figures of the samples so far (`_figures`, recomputed for every prefix)
    fail a body: never later (a missed failure), never earlier (a stop the result would not show)."""
    rng = np.random.default_rng(11)
    k_settle, limits = 20, (2.0, 2.0, 3.0, 8.0)
    fixed = [False, True, False]
    seen = {"settle": 0, "rest": 0, "never": 0}
    for _ in range(30):
        pos, quat, display = _random_run(rng, 80, 3)
        P, Q = np.asarray(pos), np.asarray(quat)

        def fails(p: np.ndarray, q: np.ndarray, display: list = display) -> bool:
            k0 = min(len(p) - 1, k_settle)
            return any(assembly._failed(*assembly._figures(p[:, i], q[:, i], k0, display[i], fixed[i])[3:], limits)
                       for i in range(3))

        brute = next((k for k in range(len(P)) if fails(P[: k + 1], Q[: k + 1])), None)
        watch = assembly._FailWatch(k_settle, display, fixed, limits, fails)
        said = next((k for k in range(len(pos)) if watch(pos[: k + 1], quat[: k + 1])), None)
        assert said == brute
        seen["never" if brute is None else "settle" if brute <= k_settle else "rest"] += 1
    assert min(seen.values()) > 0, seen  # failures while settling, after it, and runs that pass
