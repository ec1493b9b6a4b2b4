"""Stability step (paper step f): does the assembled papercraft stand, and does it stay together when opened?

Each piece is a hollow paper shell (mass = area x grammage; thin-shell centre of mass and inertia from
`tasks.physics.shell_inertia`); concave pieces collide as the convex slabs of `tasks.convex_parts`. The
bodies stand on a table under the lowest point of the assembly in a deterministic pybullet world (DIRECT
mode, fixed 240 Hz step, fixed solver iterations, one fresh client per check). A model standing on the table
is first set down, as one rigid whole, on the facet of its convex hull it rests on (`tasks.stability.resting`), if
that facet is at most REST_TILT_DEG off level: a papermesh's flat base is seldom exactly level, and the
whole model tipping onto it is no piece moving (it counts against the settling turn, not the move). Bodies
then settle for SETTLE_S seconds (within SETTLE_MOVE_MM and SETTLE_TURN_DEG); the limits below are measured
from the settled pose. The table is tilted by `tilt_deg` (1 degree by default): a body balanced on a knife
edge, which an exact simulation keeps balanced forever, falls as on a real table, while a body that stands is
held by friction. A body passes if, after settling, its centre of mass never moves more than `max_move_mm` and it
never turns more than `max_turn_deg`. After settling the run is cut into REST_S windows; once REST_WINDOWS
windows in a row see no body stray more than REST_MOVE_MM or turn more than REST_TURN_DEG from its pose at the
window's start, the world is at rest: the rest of the run is not simulated but extrapolated, every body going
on at its last window's drift, so a body creeping towards the limits still fails (`_extrapolate`). With
`fail_fast` a run also ends at the first motion sample at which a body's failure is certain (`_FailWatch`): a
search that only needs the verdict of a rejected pose does not simulate the rest of its fall. Poses are
compared, not velocities: small light bodies keep a contact jitter of 0.01-0.03 mm/s and 0.1-0.4 deg/s at
rest, which moves them by less than a micrometre.

Lengths are simulated in units of `UNIT_MM` millimetres, with gravity scaled to match (the motion in
seconds is unchanged); results are converted back to mm. Every hull is shrunk by Bullet's collision
margin before Bullet rounds it by that margin, so touching pieces start exactly touching.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from nestcraft.errors import InputError, MeshError, NestingError, Stopped
from nestcraft.tasks.stability.convex_parts import slab_parts, vhacd_parts
from nestcraft.tasks.stability.physics import (
    hulls_obj_text,
    mesh_digest,
    quiet_stdout,
    shell_inertia,
    shrink_hull,
    vertex_normals,
)
from nestcraft.tasks.stability.resting import resting_rotation

UNIT_MM = 100.0  # millimetres per simulation length unit: models of 1-2.5 units suit Bullet best
STEP_HZ = 240  # fixed time step
SOLVER_ITERATIONS = 50
SAMPLE_EVERY = 4  # steps between motion samples
GRAVITY_MM_S2 = 9810.0
TILT_AZIMUTH_RAD = 1.0  # direction of the table tilt: off every axis and diagonal a model is likely to use
ROLLING_MM = 0.1  # rolling-resistance lever arm of paper on paper
MARGIN_MM = 0.1  # Bullet's collision margin; every hull is shrunk by it first, so touching pieces start touching
CONTACT_MM = 0.1  # contacts farther apart than this are not handed to the solver (Bullet's default: 2 mm here)
RAMP_S = 0.1  # gravity is ramped up over this simulated time (counted in `seconds`)
SETTLE_S = 0.5  # simulated time for the bodies to come to rest before the limits are measured
SETTLE_MOVE_MM = 3.0  # a body may settle by at most this (a cavity gap is <= 1 mm; a fall is more)
SETTLE_TURN_DEG = 8.0  # ... and turn by at most this while settling (toppling is far more)
REST_S = 0.25  # length of a rest window: the world is at rest once REST_WINDOWS windows in a row are quiet
REST_WINDOWS = 2
REST_MOVE_MM = 0.01  # ... no body straying farther than this from its pose at a window's start
REST_TURN_DEG = 0.05  # ... nor turning further (the contact jitter of a 0.03 g hippocampus moves it far less)
REST_TILT_DEG = 8.0  # a model is set down on a hull facet at most this far off level (as far as it may settle)
ON_TABLE_MM = 0.5  # a model whose lowest point is this close to the table stands on it (and is set down)
SUPPORT_STEPS = 12  # steps over which the contact forces that name a body's support are summed
TABLE = "the table"


@dataclass(frozen=True, eq=False)
class Body:
    """A closed paper piece (or a whole inner level) in its display pose, millimetres, z up.

    vertices : (V, 3) float64
    faces : (F, 3) int64, closed and oriented outward
    density : areal density of the shell in g/m^2, the paper grammage (for a whole inner level given
        as its outer shell, scale it by the level's total paper area over the shell's area)
    fixed : static; collides as its exact triangle mesh and never moves
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    density: float = 160.0
    fixed: bool = False


@dataclass(frozen=True)
class BodyMotion:
    """How far one body moved during a check; `reason` is empty when it passed."""

    name: str
    mass_g: float
    max_move_mm: float  # largest displacement of the centre of mass over the run, from the display pose
    max_turn_deg: float  # largest rotation over the run
    final_move_mm: float
    final_turn_deg: float
    support: str  # what it rested on at the start: another body's name, TABLE, or "" (nothing)
    failed: tuple[str, ...]  # the failed tests: "move", "turn"
    reason: str
    settle_move_mm: float = 0.0  # largest displacement while settling (within SETTLE_MOVE_MM to pass)
    settle_turn_deg: float = 0.0  # largest rotation while settling from the display pose, the set-down included
    rest_move_mm: float = 0.0  # largest displacement after settling, from the settled pose (the 2 mm test)
    rest_turn_deg: float = 0.0  # (the 2 degree test)

    @property
    def stable(self) -> bool:
        return not self.failed


@dataclass(frozen=True)
class StabilityResult:
    """Outcome of one simulated pose; equal inputs give equal results (wall time excluded)."""

    stable: bool
    pose: str
    bodies: tuple[BodyMotion, ...]
    simulated_s: float  # the test's length; steps after the world came to rest (or, with `fail_fast`, after a
    #   body failed for certain) are not simulated
    steps: int  # steps simulated
    parts: int  # convex hulls simulated in total
    wall_s: float = field(compare=False)
    set_down_deg: float = 0.0  # how far the display pose was turned to rest on its hull facet before the run
    simulated: bool = True  # False: the pose was skipped (`check_assembly(stop_early=True)`), nothing is known of it

    @property
    def failures(self) -> tuple[str, ...]:
        return tuple(f"{self.pose}: {b.reason}" for b in self.bodies if b.failed)

    def body(self, name: str) -> BodyMotion:
        for b in self.bodies:
            if b.name == name:
                return b
        raise KeyError(name)


@dataclass(frozen=True)
class AssemblyResult:
    """Both poses of one level: assembled on the table, and opened with the top piece(s) lifted off.

    With `check_assembly(stop_early=True)` a failed first pose (by default the assembled one) leaves the other
    unsimulated (`simulated` False, no bodies, not stable): the level fails either way, and `failures` names
    the failures of the pose that was simulated.
    """

    assembled: StabilityResult
    opened: StabilityResult
    removed: tuple[str, ...]

    @property
    def stable(self) -> bool:
        return self.assembled.stable and self.opened.stable

    @property
    def failures(self) -> tuple[str, ...]:
        return self.assembled.failures + self.opened.failures


def _validate(bodies: list[Body]) -> None:
    if not bodies:
        raise NestingError("no bodies to simulate", "stability")
    names = [b.name for b in bodies]
    if len(set(names)) != len(names) or TABLE in names:
        raise NestingError(f"body names must be unique and not {TABLE!r}: {names}", "stability")
    for b in bodies:
        V, F = np.asarray(b.vertices), np.asarray(b.faces)
        if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or len(F) < 4:
            raise MeshError(f"expected (V, 3) vertices and (F >= 4, 3) faces, got {V.shape} and {F.shape}", b.name)
        if not np.all(np.isfinite(V)) or F.min() < 0 or F.max() >= len(V):
            raise MeshError("non-finite vertices or face indices out of range", b.name)


def _turn_deg(q0: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(N,) rotation angles in degrees between xyzw quaternion rows of q0 and q."""
    x0, w0 = -q0[:, :3], q0[:, 3]  # conjugate of q0
    x, w = q[:, :3], q[:, 3]
    rel_w = w0 * w - np.einsum("ij,ij->i", x0, x)
    rel_x = w0[:, None] * x + w[:, None] * x0 + np.cross(x0, x)
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(rel_x, axis=1), np.abs(rel_w)))


def _quaternion(axes: np.ndarray) -> list[float]:
    """xyzw quaternion of a rotation matrix (columns = body axes in the world)."""
    m = np.asarray(axes, np.float64)
    t = np.trace(m)
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i], q[j], q[k] = 0.25 * s, (m[j, i] + m[i, j]) / s, (m[k, i] + m[i, k]) / s
    return [float(x) for x in q]


def _reason(name, move, turn, vector_mm, final_turn, support, max_move, max_turn, stopped_s: float | None = None
            ) -> str:
    """One line saying what a failed body did, e.g. "piece 'head/top' slid 7.3 mm off 'head/bottom' (...)".

    The verb and its figure describe the end of the run; the largest excursion is added in brackets, with the
    time the run was stopped at (`stopped_s`) when `fail_fast` ended it once a body had failed.
    """
    final = float(np.linalg.norm(vector_mm))
    when = "" if stopped_s is None else f" when the test stopped at {stopped_s:.2f} s, once it failed"
    extra = f"at most {move:.1f} mm and {turn:.1f} deg{when}; limits {max_move:g} mm, {max_turn:g} deg"
    if not support:
        return f"piece '{name}' fell {final:.1f} mm: nothing holds it ({extra})"
    table = support == TABLE
    on = TABLE if table else f"'{support}'"
    horizontal, vertical = float(np.hypot(*vector_mm[:2])), float(vector_mm[2])
    if final_turn > 45.0:
        what = f"toppled over on {on}" if table else f"toppled off {on}"
    elif final_turn > max_turn:
        what = f"tilted {final_turn:.1f} deg on {on}"
    elif final <= max_move:
        what = f"rocked on {on}"
    elif horizontal >= abs(vertical):
        what = f"slid {final:.1f} mm on {on}" if table else f"slid {final:.1f} mm off {on}"
    elif vertical < 0:
        what = f"sank {final:.1f} mm into {on}"
    else:
        what = f"was pushed up {final:.1f} mm by {on}"
    return f"piece '{name}' {what} ({extra})"


def check_stability(
    bodies: list[Body],
    seconds: float = 3.0,
    max_move_mm: float = 2.0,
    max_turn_deg: float = 2.0,
    ground_z: float | None = None,
    *,
    tilt_deg: float = 1.0,
    friction: float = 0.5,
    decomposition: Literal["slab", "vhacd"] = "slab",
    pose: str = "assembly",
    settle_s: float = SETTLE_S,
    settle_move_mm: float = SETTLE_MOVE_MM,
    settle_turn_deg: float = SETTLE_TURN_DEG,
    hull_cache: dict | None = None,
    rest_tilt_deg: float = REST_TILT_DEG,
    rest_s: float | None = REST_S,
    stop: Callable[[], bool] | None = None,
    fail_fast: bool = False,
) -> StabilityResult:
    """Simulate bodies standing on a table and report which of them moved or turned too far.

    Parameters
    ----------
    bodies : the pieces in display pose; concave dynamic pieces are convex-decomposed (`decomposition`)
    seconds : simulated time
    max_move_mm, max_turn_deg : a body is stable if its centre of mass moves and it turns no further
    ground_z : table height in mm; default the lowest vertex of all bodies
    tilt_deg : tilt of the table (of gravity) that topples knife-edge balances
    friction : effective Coulomb friction coefficient of every contact (paper on paper or table)
    pose : label used in the failure messages
    settle_s, settle_move_mm, settle_turn_deg : the bodies first settle into contact (a faceted piece
        rocks onto its facets, an inner level drops through the cavity gap and leans on the wall) for
        `settle_s` simulated seconds, moving and turning at most this much; the 2 mm / 2 degree limits are
        measured from the settled pose over the rest of the run
    hull_cache : a dict kept by the caller across checks (both poses of a level, its children in every
        attempt), keyed by body content; a process-wide LRU backs it (`_hulls`), so it is an optimisation only
    rest_tilt_deg : bodies standing on the table (none fixed, the lowest within ON_TABLE_MM of it) are first
        set down together on the hull facet under their centre of mass if it is at most this far off level
        (0: never; `set_down_deg` says by how much). Moves are measured from that pose, and so is every turn
        but the settling one, which counts from the display pose: the set-down and the settling after it
        share `settle_turn_deg`
    rest_s : length of a rest window; once REST_WINDOWS windows in a row after settling see no body stray
        more than REST_MOVE_MM / REST_TURN_DEG, the rest of the run is extrapolated from the last window's
        drift instead of simulated (`steps` says how many were). None: every step is simulated
    stop : asked at every motion sample whether the caller still wants the result; once it says True the
        check ends with `Stopped` (a plane search drops the attempts past its chosen plane). It never changes
        a result: a check either runs as without it or gives none
    fail_fast : end the run at the first motion sample at which the verdict can no longer be `stable` (some
        body's settling or rest figure is already over its limit; `_FailWatch`). A check that passes gives the
        very result it gives without; a failing one the same verdict, with the bodies failed so far named, the
        figures measured up to the stop (its reason says when) and `steps` the steps simulated. For a search
        that only needs the verdict (a rejected plane)
    """
    _validate(bodies)
    start = time.perf_counter()
    lowest = min(float(np.asarray(b.vertices, np.float64)[np.unique(b.faces), 2].min()) for b in bodies)
    ground = lowest if ground_z is None else float(ground_z)
    if decomposition not in ("slab", "vhacd"):
        raise InputError(f"unknown decomposition {decomposition!r}; expected 'slab' or 'vhacd'", "stability")
    shell = [shell_inertia(b.vertices, b.faces, b.density, b.name) for b in bodies]
    split = slab_parts if decomposition == "slab" else vhacd_parts
    cache = {} if hull_cache is None else hull_cache
    hulls = [None if b.fixed else _hulls(b, s, split, decomposition, cache) for b, s in zip(bodies, shell, strict=True)]
    parts = [None if h is None else h[0] for h in hulls]
    pose_rt = _set_down(bodies, shell, lowest, ground, rest_tilt_deg)
    steps = int(round(seconds * STEP_HZ))
    k_settle = int(round(settle_s * STEP_HZ / SAMPLE_EVERY))  # the sample where the bodies have settled
    display = [_quaternion(s.axes) for s in shell]  # the settling turn counts from the display pose
    fixed = [b.fixed for b in bodies]
    limits = (max_move_mm, max_turn_deg, settle_move_mm, settle_turn_deg)
    watch = None
    if fail_fast:
        def fails(pos: np.ndarray, quat: np.ndarray) -> bool:
            k0 = min(len(pos) - 1, k_settle)
            return any(_failed(*_figures(pos[:, i], quat[:, i], k0, display[i], fixed[i])[3:], limits)
                       for i in range(len(bodies)))

        watch = _FailWatch(k_settle, display, fixed, limits, fails)
    mu = math.sqrt(friction)  # Bullet multiplies the two bodies' coefficients
    with tempfile.TemporaryDirectory(prefix="nestcraft-stability-") as tmp, quiet_stdout():
        import pybullet as pb

        client = pb.connect(pb.DIRECT)
        try:
            ids = _build_world(pb, client, bodies, shell, hulls, ground, mu, Path(tmp), pose_rt)
            tilt, azimuth = math.radians(tilt_deg), TILT_AZIMUTH_RAD
            down = [math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth), -math.cos(tilt)]
            gravity = (GRAVITY_MM_S2 / UNIT_MM) * np.array(down)
            rest_steps = 0 if rest_s is None else SAMPLE_EVERY * max(1, int(round(rest_s * STEP_HZ / SAMPLE_EVERY)))
            pos, quat, support, simulated, failed_at = _run(pb, client, ids, steps, gravity,
                                                            rest_from=int(round(settle_s * STEP_HZ)),
                                                            rest_steps=rest_steps, stop=stop, watch=watch)
        finally:
            pb.disconnect(client)
    motions = []
    k0 = min(len(pos) - 1, k_settle)
    stopped_s = None if failed_at is None else failed_at / STEP_HZ
    for i, b in enumerate(bodies):
        sup = "" if support[i] < 0 else (TABLE if support[i] == len(bodies) else bodies[support[i]].name)
        vec, move, turn, settle_move, settle_turn, rest_move, rest_turn = _figures(pos[:, i], quat[:, i], k0,
                                                                                   display[i], b.fixed)
        failed = _failed(settle_move, settle_turn, rest_move, rest_turn, limits)
        mmax, tmax = float(move.max()), float(turn.max())
        reason = _reason(b.name, mmax, tmax, vec[-1], float(turn[-1]), sup, max_move_mm, max_turn_deg,
                         stopped_s) if failed else ""
        motions.append(BodyMotion(b.name, shell[i].mass_g, mmax, tmax, float(move[-1]), float(turn[-1]), sup, failed,
                                  reason, settle_move, settle_turn, rest_move, rest_turn))
    n_parts = sum(len(p) for p in parts if p is not None)
    return StabilityResult(
        all(m.stable for m in motions),
        pose,
        tuple(motions),
        steps / STEP_HZ,
        simulated,
        n_parts,
        time.perf_counter() - start,
        pose_rt[2],
    )


def _figures(pos: np.ndarray, quat: np.ndarray, k0: int, display: list[float], fixed: bool):
    """One body's figures from its samples (S, 3) and (S, 4), settled at sample k0: the displacement (S, 3) and
    distance (S,) of its centre of mass and its turn (S,) from the first sample, then the largest settling move
    and turn (samples up to k0; the turn from the `display` quaternion: a set-down and the settling after it
    share SETTLE_TURN_DEG) and the largest rest move and turn (from the pose at k0 on)."""
    vec = (pos - pos[0]) * UNIT_MM
    move = np.linalg.norm(vec, axis=1)
    turn = _turn_deg(np.broadcast_to(quat[0], quat.shape), quat)
    rest_move = float(np.linalg.norm((pos[k0:] - pos[k0]) * UNIT_MM, axis=1).max())
    rest_turn = float(_turn_deg(np.broadcast_to(quat[k0], quat[k0:].shape), quat[k0:]).max())
    settle_move = float(move[: k0 + 1].max())
    settle = np.broadcast_to(display, quat[: k0 + 1].shape)
    settle_turn = float(_turn_deg(settle, quat[: k0 + 1]).max()) if not fixed else 0.0
    return vec, move, turn, settle_move, settle_turn, rest_move, rest_turn


def _failed(settle_move: float, settle_turn: float, rest_move: float, rest_turn: float,
            limits: tuple[float, float, float, float]) -> tuple[str, ...]:
    """The failed tests ("move", "turn") of a body's figures against (max_move_mm, max_turn_deg,
    settle_move_mm, settle_turn_deg)."""
    max_move, max_turn, settle_move_mm, settle_turn_deg = limits
    return tuple(t for t, bad in (("move", rest_move > max_move or settle_move > settle_move_mm),
                                  ("turn", rest_turn > max_turn or settle_turn > settle_turn_deg)) if bad)


FLAG_MARGIN = 1e-9  # relative: the watch flags a sample this much before a limit, for the exact figures to judge


class _FailWatch:
    """Whether some body has failed for certain, asked by `_run` at every motion sample (`fail_fast`).

    Every figure the verdict reads is a maximum that can only grow as the run goes on: the settling move and
    turn are maxima over the samples up to the settled one (k0), the rest move and turn maxima over the samples
    from k0 on, and the early rest stop only adds (extrapolated) samples. So once the samples so far fail a
    body, the whole run fails it, and a run that passes is never stopped. Cheap running extremes flag a sample:
    squared distances, and for turns |q0 . q| / (|q0| |q|), the cosine of half the angle `_turn_deg` measures
    (no trigonometry, no cross products), both FLAG_MARGIN on the early side of the limits. `fails` then
    confirms it from the samples so far with the very figures the result reports (`_figures`, as at the end of
    a run), so a stopped run's verdict is its result's, and the stop is at the first sample that fails.
    """

    def __init__(self, k0: int, display: list[list[float]], fixed: list[bool],
                 limits: tuple[float, float, float, float], fails: Callable[[np.ndarray, np.ndarray], bool]):
        max_move, max_turn, settle_move, settle_turn = limits
        self.k0, self.fails = k0, fails
        self.display = np.asarray(display, np.float64)
        self.display_norm = np.sqrt(np.einsum("ij,ij->i", self.display, self.display))
        self.fixed = np.asarray(fixed, bool)
        self.move2 = (np.array([max_move, settle_move]) / UNIT_MM) ** 2 * (1.0 - FLAG_MARGIN)  # rest, settling
        half = np.radians(np.clip([max_turn, settle_turn], 0.0, 180.0)) / 2.0
        self.cos = np.cos(half) * (1.0 + FLAG_MARGIN)
        self.far = np.zeros((2, len(fixed)))  # largest squared distance (simulation units), rest and settling
        self.near = np.ones((2, len(fixed)))  # smallest half-angle cosine, rest and settling
        self.first = self.settled = None

    def __call__(self, pos: list, quat: list, ask: bool = True) -> bool:
        """Take in the latest of the samples so far; if `ask`, whether the samples so far fail a body."""
        k = len(pos) - 1
        p, q = np.asarray(pos[k], np.float64), np.asarray(quat[k], np.float64)
        q_norm = np.sqrt(np.einsum("ij,ij->i", q, q))
        if k == 0:
            self.first = p
        if k <= self.k0:
            d = p - self.first
            np.maximum(self.far[1], np.einsum("ij,ij->i", d, d), out=self.far[1])
            c = np.abs(np.einsum("ij,ij->i", self.display, q)) / (self.display_norm * q_norm)
            np.minimum(self.near[1], np.where(self.fixed, 1.0, c), out=self.near[1])
        if k == self.k0:
            self.settled = (p, q, q_norm)
        if k > self.k0:
            p0, q0, n0 = self.settled
            d = p - p0
            np.maximum(self.far[0], np.einsum("ij,ij->i", d, d), out=self.far[0])
            np.minimum(self.near[0], np.abs(np.einsum("ij,ij->i", q0, q)) / (n0 * q_norm), out=self.near[0])
        if not ask or not ((self.far > self.move2[:, None]).any() or (self.near < self.cos[:, None]).any()):
            return False
        return self.fails(np.asarray(pos, np.float64), np.asarray(quat, np.float64))


def _set_down(bodies: list[Body], shell, lowest: float, ground: float, max_tilt_deg: float):
    """The rigid motion x -> R (x - c) + c + t that sets the bodies down on their hull facet, and its tilt.

    Only for free bodies on the table: with a fixed body (a support) or a model above the table, the pose is
    kept (rotation identity, tilt 0). The pivot c is the bodies' common centre of mass; t lowers or lifts
    them so that their lowest point stays at its height.
    """
    identity = (np.eye(3), np.zeros(3), 0.0, np.zeros(3))
    if max_tilt_deg <= 0 or any(b.fixed for b in bodies) or lowest > ground + ON_TABLE_MM:
        return identity
    mass = np.array([s.mass_g for s in shell])
    centre = (mass[:, None] * np.array([s.centre for s in shell])).sum(axis=0) / mass.sum()
    points = np.vstack([np.asarray(b.vertices, np.float64)[np.unique(b.faces)] for b in bodies])
    rotation, tilt = resting_rotation(points, centre, max_tilt_deg)
    if tilt > max_tilt_deg or not np.isfinite(tilt):
        return identity
    z = (points - centre) @ rotation[2] + centre[2]
    return rotation, np.array([0.0, 0.0, lowest - float(z.min())]), tilt, centre


Hulls = tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...], str]  # parts, shrunk hulls, their OBJ text
_HULLS: OrderedDict[str, Hulls] = OrderedDict()
_HULLS_LOCK = threading.Lock()  # threads of a worker may share it (pybullet itself runs in one at a time)
HULL_CACHE_SIZE = 64  # bodies whose hulls the process keeps (a level's children across its plane attempts)


def _hulls(b: Body, s, split, decomposition: str, cache: dict) -> Hulls:
    """A dynamic body's convex parts, their hulls shrunk by the margin in its principal frame, and the OBJ text of
    those in simulation units (which pybullet loads).

    Cached by content (vertices, faces, density, decomposition, margin), in the caller's `cache` and in a
    process-wide LRU of HULL_CACHE_SIZE bodies, so a level's children, rebuilt as new Body objects for every
    plane attempt or in another task of the same worker, are decomposed and shrunk once per process.
    """
    key = mesh_digest(b.vertices, b.faces, float(b.density), decomposition, MARGIN_MM)
    with _HULLS_LOCK:
        hit = cache.get(key) or _HULLS.get(key)
    if hit is None:
        parts = tuple(_frozen(p) for p in split(b.vertices, b.faces, source=b.name))
        local = tuple(shrink_hull((p - s.centre) @ s.axes, MARGIN_MM) for p in parts)  # principal frame at the COM
        local = tuple(_frozen(p) for p in local if len(p) >= 4)
        hit = (parts, local, hulls_obj_text(local, 1.0 / UNIT_MM) if local else "")
    cache[key] = hit
    with _HULLS_LOCK:
        _HULLS[key] = hit
        _HULLS.move_to_end(key)
        while len(_HULLS) > HULL_CACHE_SIZE:
            _HULLS.popitem(last=False)
    return hit


def _frozen(a: np.ndarray) -> np.ndarray:
    """A read-only array (a cached hull is shared by every check that uses it)."""
    a = np.asarray(a, np.float64)
    if a.flags.writeable:
        a = a.copy()
        a.flags.writeable = False
    return a


def _build_world(pb, client, bodies, shell, hulls, ground, mu, tmp: Path, pose_rt) -> list[int]:
    """The table and the bodies, the free ones moved by `pose_rt` (rotation, shift, tilt, pivot)."""
    rotation, shift, _, pivot = pose_rt
    pb.setPhysicsEngineParameter(
        fixedTimeStep=1.0 / STEP_HZ,
        numSolverIterations=SOLVER_ITERATIONS,
        numSubSteps=0,
        deterministicOverlappingPairs=1,
        physicsClientId=client,
    )
    plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=client)
    table = pb.createMultiBody(0, plane, basePosition=[0, 0, ground / UNIT_MM], physicsClientId=client)
    pb.changeDynamics(
        table,
        -1,
        lateralFriction=mu,
        restitution=0.0,
        frictionAnchor=1,
        collisionMargin=MARGIN_MM / UNIT_MM,
        physicsClientId=client,
    )
    ids = []
    for i, (b, s, h) in enumerate(zip(bodies, shell, hulls, strict=True)):
        if b.fixed:
            V = np.asarray(b.vertices, np.float64)
            V = (V - MARGIN_MM * vertex_normals(V, b.faces)) / UNIT_MM
            shape = pb.createCollisionShape(
                pb.GEOM_MESH,
                vertices=V.tolist(),
                indices=np.asarray(b.faces, np.int64).ravel().tolist(),
                flags=pb.GEOM_FORCE_CONCAVE_TRIMESH,
                physicsClientId=client,
            )
            body = pb.createMultiBody(0, shape, physicsClientId=client)
        else:
            local = h[1]
            if not local:
                raise MeshError(f"every convex part is thinner than twice the {MARGIN_MM} mm collision margin", b.name)
            path = tmp / f"body{i}.obj"
            path.write_text(h[2])
            shape = pb.createCollisionShape(pb.GEOM_MESH, fileName=str(path), physicsClientId=client)
            body = pb.createMultiBody(
                s.mass_g * 1e-3,
                shape,
                basePosition=((rotation @ (s.centre - pivot) + pivot + shift) / UNIT_MM).tolist(),
                baseOrientation=_quaternion(rotation @ s.axes),
                physicsClientId=client,
            )
            pb.changeDynamics(
                body,
                -1,
                localInertiaDiagonal=(s.moments * 1e-3 / UNIT_MM**2).tolist(),
                rollingFriction=ROLLING_MM / UNIT_MM,
                spinningFriction=ROLLING_MM / UNIT_MM,
                activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING,
                physicsClientId=client,
            )
        if shape < 0:
            raise MeshError("pybullet could not create a collision shape", b.name)
        pb.changeDynamics(
            body,
            -1,
            lateralFriction=mu,
            restitution=0.0,
            frictionAnchor=1,
            collisionMargin=MARGIN_MM / UNIT_MM,
            contactProcessingThreshold=CONTACT_MM / UNIT_MM,
            physicsClientId=client,
        )
        ids.append(body)
    ids.append(table)
    return ids


def _run(pb, client, ids, steps, gravity, rest_from: int | None = None, rest_steps: int = 0,
         stop: Callable[[], bool] | None = None, watch: Callable[[list, list, bool], bool] | None = None):
    """Step the world; return sampled positions (S, B, 3), quaternions (S, B, 4), each body's support, the
    steps simulated and the step at which `watch` stopped the run (None: it did not).

    Gravity ramps up over the first `RAMP_S` seconds: Bullet lets bodies sink a full step of free
    fall (0.17 mm) into their supports when gravity is switched on at once. From step `rest_from` on, the
    run is cut into windows of `rest_steps` steps; once REST_WINDOWS consecutive windows are quiet
    (`_quiet`), the world is at rest and the remaining samples are extrapolated from the last window's
    drift (`_extrapolate`) instead of simulated. `rest_from` None (or `rest_steps` 0) simulates every step.
    `stop()` is asked at every sample; True ends the run with `Stopped`. `watch(pos, quat, ask)` sees every
    sample, and is asked (`ask`) from step SUPPORT_STEPS on (so the supports are those of a full run) at every
    sample but the last; True (a body failed for certain) ends the run there, its samples as they are.
    """
    ramp = max(1, int(round(RAMP_S * STEP_HZ)))
    n = len(ids) - 1
    force = np.zeros((n, n + 1))
    index = {body: k for k, body in enumerate(ids)}
    pos, quat = [], []
    window = rest_steps // SAMPLE_EVERY if rest_from is not None else 0  # samples per rest window
    k0 = -1 if not window else -(-rest_from // SAMPLE_EVERY)  # first sample of the first window
    quiet, simulated, failed_at = 0, steps, None
    for step in range(steps + 1):
        if step % SAMPLE_EVERY == 0 or step == steps:
            if stop is not None and stop():
                raise Stopped("the caller no longer needs this check")
            states = [pb.getBasePositionAndOrientation(b, physicsClientId=client) for b in ids[:-1]]
            pos.append([s[0] for s in states])
            quat.append([s[1] for s in states])
            k = len(pos) - 1
            if watch is not None and watch(pos, quat, SUPPORT_STEPS <= step < steps):
                simulated = failed_at = step
                break
            if window and step < steps and k > k0 and (k - k0) % window == 0:
                quiet = quiet + 1 if _quiet(np.asarray(pos[k - window :]), np.asarray(quat[k - window :])) else 0
                if quiet >= REST_WINDOWS:
                    simulated = step
                    break
        if step == steps:
            break
        if step <= ramp:
            pb.setGravity(*(gravity * min(1.0, (step + 1) / ramp)).tolist(), physicsClientId=client)
        pb.stepSimulation(physicsClientId=client)
        if step < SUPPORT_STEPS:
            _add_support(force, index, ids, pb.getContactPoints(physicsClientId=client))
    pos, quat = np.asarray(pos, np.float64), np.asarray(quat, np.float64)
    if simulated < steps and failed_at is None:
        pos, quat = _extrapolate(pos, quat, window, simulated, steps)
    support = np.where(force.max(axis=1) > 0, force.argmax(axis=1), -1)
    return pos, quat, support, simulated, failed_at


def _add_support(force: np.ndarray, index: dict[int, int], ids: list[int], contacts: tuple) -> None:
    """Add one step's upward contact forces to `force` (B, B+1): row k sums the normal forces of the contacts
    in which another body (column) pushes body k up.

    `contacts` is the world's whole list (one `getContactPoints` query a step): pybullet lists a body's own
    query in the same order, with the body as A (the normal, from B to A, negated when it was B), so each
    row is summed in the same order, hence bitwise the same as from one query per body.
    """
    for k, b in enumerate(ids[:-1]):
        for c in contacts:
            if c[1] == b:
                if c[7][2] > 0:  # the normal points from body B to body A: the other body pushes this one up
                    force[k, index[c[2]]] += c[9]
            elif c[2] == b and c[7][2] < 0:
                force[k, index[c[1]]] += c[9]


def _quiet(pos: np.ndarray, quat: np.ndarray) -> bool:
    """Whether no body, over one window of samples (W+1, B, 3|4), strays from its pose at the window's start by
    more than REST_MOVE_MM or REST_TURN_DEG (its largest excursion, so a body rocking back is not quiet)."""
    move = np.linalg.norm(pos - pos[0], axis=2).max(axis=0) * UNIT_MM
    turn = np.array([_turn_deg(np.broadcast_to(quat[0, i], quat[:, i].shape), quat[:, i]).max()
                     for i in range(quat.shape[1])])
    return bool((move <= REST_MOVE_MM).all() and (turn <= REST_TURN_DEG).all())


def _extrapolate(pos: np.ndarray, quat: np.ndarray, window: int, simulated: int, steps: int):
    """The samples of a full run: the simulated ones, then each body carried on at its last window's drift.

    Position and rotation both continue linearly in time from the last sample (step `simulated`): the
    displacement and the rotation (as a rotation vector) of the last `window` samples, scaled by the steps
    since. A body creeping towards the move or turn limit keeps creeping to the end of the run, so the early
    stop never reads a run as stiller than its simulated part showed.
    """
    from scipy.spatial.transform import Rotation

    n_samples = steps // SAMPLE_EVERY + (1 if steps % SAMPLE_EVERY else 0) + 1
    last, first = len(pos) - 1, len(pos) - 1 - window
    t = np.minimum(np.arange(last + 1, n_samples) * SAMPLE_EVERY, steps) - simulated  # steps after the stop
    f = t / float(window * SAMPLE_EVERY)
    drift = pos[last] - pos[first]  # (B, 3) per window
    more_pos = pos[last][None] + f[:, None, None] * drift[None]
    more_quat = np.empty((len(t), quat.shape[1], 4))
    for i in range(quat.shape[1]):
        end = Rotation.from_quat(quat[last, i])
        spin = (end * Rotation.from_quat(quat[first, i]).inv()).as_rotvec()  # world-frame turn per window
        more_quat[:, i] = (Rotation.from_rotvec(f[:, None] * spin[None]) * end).as_quat()
    return np.concatenate([pos, more_pos]), np.concatenate([quat, more_quat])


def check_assembly(
    pieces: list[Body],
    inner: list[Body],
    seconds: float = 3.0,
    *,
    removed: list[str] | None = None,
    on_table_mm: float = 0.5,
    support: list[Body] | None = None,
    stop_early: bool = False,
    first: Literal["assembled", "opened"] = "assembled",
    **options,
) -> AssemblyResult:
    """Check the two poses of one level: assembled (pieces + inner level) and opened (top pieces lifted off).

    Parameters
    ----------
    pieces : the pieces of the level (e.g. head/top and head/bottom), display pose
    inner : the inner level resting in the lower piece's cavity (one body or several)
    removed : names of the pieces lifted off to open the level; default every piece whose lowest
        point is more than `on_table_mm` above the table
    support : fixed bodies the level rests in, in both poses (for an inner level: the pieces of its opened
        parent that stay on the table); the table is then under them
    stop_early : when the pose simulated first fails, do not simulate the other (the level fails anyway; a
        plane search that only needs the verdict saves the second check): that pose is then `not_simulated`
    first : which pose is simulated first. Each pose is its own world, so the order changes no result; with
        `stop_early` it chooses which pose a failing level is judged by (the opened pose is the cheaper one)
    options : passed to `check_stability` (max_move_mm, max_turn_deg, tilt_deg, friction, stop, fail_fast, ...);
        with `stop_early` and `fail_fast` a rejected level costs the first pose's run up to its first certain
        failure only
    """
    held = [dataclasses.replace(b, fixed=True) for b in support or []]
    _validate(pieces + inner + held)
    everything = pieces + inner
    ground = options.pop("ground_z", None)
    if ground is None:
        ground = min(float(np.asarray(b.vertices)[np.unique(b.faces), 2].min()) for b in everything + held)
    if removed is None:
        removed = [p.name for p in pieces if np.asarray(p.vertices)[np.unique(p.faces), 2].min() > ground + on_table_mm]
        if held:  # resting in a support, not on the table: the top pieces are those above the cut
            raise NestingError("name the top pieces in `removed` when the level rests in a support", "stability")
    worlds = pose_worlds(pieces, inner, removed, support, validated=True)
    options.setdefault("hull_cache", {})  # both poses share their bodies' hulls
    if first not in ("assembled", "opened"):
        raise InputError(f"unknown first pose {first!r}; expected 'assembled' or 'opened'", "stability")
    done: dict[str, StabilityResult] = {}
    for pose in sorted(worlds, key=lambda p: p != first):
        done[pose] = check_stability(worlds[pose], seconds, ground_z=ground, pose=pose, **options)
        if stop_early and not done[pose].stable:
            break
    assembled, opened = (done[p] if p in done else not_simulated(p) for p in ("assembled", "opened"))
    return AssemblyResult(assembled, opened, tuple(removed))


def pose_worlds(pieces: list[Body], inner: list[Body], removed: list[str], support: list[Body] | None = None,
                *, validated: bool = False) -> dict[str, list[Body]]:
    """The bodies of each pose of a level: assembled (every piece, the inner level, the fixed support) and
    opened (the `removed` pieces lifted off). Each pose is its own world: simulated one after the other or at
    once, in one process or two, they give the same results. Raises NestingError when `removed` names no
    piece of the level, or would lift off none or all of them."""
    held = [dataclasses.replace(b, fixed=True) for b in support or []]
    if not validated:
        _validate(pieces + inner + held)
    unknown = sorted(set(removed) - {p.name for p in pieces})
    if unknown:
        raise NestingError(f"pieces to remove {unknown} are not pieces of the level", "stability")
    kept = [p for p in pieces if p.name not in removed]
    if not removed or not kept:
        raise NestingError(
            f"cannot open the level: {len(removed)} of {len(pieces)} pieces would be lifted off "
            f"({sorted(removed)}); name the top pieces in `removed`",
            "stability",
        )
    return {"assembled": pieces + inner + held, "opened": kept + inner + held}


def not_simulated(pose: str) -> StabilityResult:
    """The result of a pose that was skipped: no bodies, no steps, not stable (it was not shown to stand)."""
    return StabilityResult(False, pose, (), 0.0, 0, 0, 0.0, simulated=False)
