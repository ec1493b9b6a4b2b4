"""Open a nested level (paper steps e and f): cut it along the best view that gives a model which stands.

A level with children is cut by a plane through its children's area centroid, normal to a view from the
ranking of the viewpoint step. The plane's normal is turned to point up, so the *top* piece is the lid that
is lifted off and the *bottom* piece holds the children. A plane whose top piece would reach down to the
table is passed over before cutting (the lid could not be lifted off). Each cut is then accepted only if
the stability test passes in both poses: assembled (pieces and children on the table) and opened (lid
lifted off, children resting in the bottom piece). Otherwise the next distinct plane is tried. An inner
level is tested where it is shown, resting in the bottom pieces of its opened parent (fixed bodies), not on
the table, where a brain or a cell's nucleus would roll on its round underside.

Children are single rigid bodies (their outer papermesh), as heavy as all the paper of their subtree: their
own shell and, for every deeper level, its shell and the cavity it leaves in its parent (both sides of the
paper, so counted twice; caps are left out).
"""

from __future__ import annotations

import dataclasses
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from nestcraft.caching import step_task
from nestcraft.errors import NestingError
from nestcraft.geometry.measure import face_areas
from nestcraft.geometry.topology import join_meshes
from nestcraft.store import Store
from nestcraft.tasks.cut.attempts import CutAttempt, candidates
from nestcraft.tasks.cut.envelope import CutResult, plane_point
from nestcraft.tasks.cut.plane_search import PREFETCH, plane_call, search_planes
from nestcraft.tasks.nesting.paper import cavity_gap_mm
from nestcraft.tasks.stability.assembly import (
    AssemblyResult,
    Body,
    StabilityResult,
    check_stability,
    not_simulated,
    pose_worlds,
)
from nestcraft.tasks.viewpoint.entropy import area_centroid
from nestcraft.tolerances import TOL
from nestcraft.workers import Job, fans_out, idle, run_logger, submit, width

ON_TABLE_MM = 0.5  # a piece whose lowest point is this close to the table stands on it


@dataclass(frozen=True)
class LevelCut:
    """The accepted cut of one level, its stability outcome and every attempt on the way."""

    cut: CutResult
    stability: AssemblyResult | None  # None when the stability test is switched off
    attempts: tuple[CutAttempt, ...]
    seconds: float


@dataclass(frozen=True)
class Stands:
    """The stability test of one cut of a level (paper step f), as `search_planes` runs it: plain data, so
    that worker processes can run it, one pose each (`attempts.Posed`). The opened pose counts first (it
    fails more often: children tilt in the bowl of the bottom piece), and a cut that fails it is rejected
    by the opened pose's failures alone, the assembled pose not counted (nor simulated, one pose at a time).
    Each pose is its own world, so simulating both at once changes no result. A pose's run ends at its
    first certain failure (`check_stability(fail_fast=True)`): a standing pose runs to the end, the same."""

    inner: tuple[Body, ...]  # the children, print size
    held: tuple[Body, ...]  # the fixed support (an inner level's opened parent), print size
    ground: float  # table height, model units
    mm_per_unit: float
    grammage: float
    seconds: float

    poses: ClassVar[tuple[str, ...]] = ("opened", "assembled")

    def pose(self, result: CutResult, name: str, stop: Callable[[], bool] | None = None) -> StabilityResult:
        """Simulate one pose of the cut; `stop` (asked during the simulation) ends it with `assembly.Stopped`."""
        pieces = [Body(p.name, p.vertices * self.mm_per_unit, p.faces, self.grammage) for p in result.pieces]
        world = pose_worlds(pieces, list(self.inner), list(lids(result)), list(self.held))[name]
        return check_stability(world, self.seconds, ground_z=self.ground * self.mm_per_unit, pose=name, stop=stop,
                               fail_fast=True)  # a rejected cut needs no more of its run once it failed

    def judge(self, result: CutResult, done: dict[str, StabilityResult]) -> tuple[str | None, AssemblyResult]:
        """The verdict from the poses counted (see `attempts.counted`); a pose not counted is `not_simulated`."""
        res = AssemblyResult(*(done.get(p) or not_simulated(p) for p in ("assembled", "opened")), lids(result))
        return (None if res.stable else "unstable: " + "; ".join(res.failures)), res

    def __call__(self, result: CutResult, stop: Callable[[], bool] | None = None) -> tuple[str | None, AssemblyResult]:
        """Both poses here, one after the other (the opened one first, the assembled one only if it stands)."""
        done: dict[str, StabilityResult] = {}
        for name in self.poses:
            done[name] = self.pose(result, name, stop)
            if not done[name].stable:
                break
        return self.judge(result, done)


def lids(result: CutResult) -> tuple[str, ...]:
    """The pieces lifted off to open a level: those above the plane."""
    return tuple(p.name for p in result.pieces if p.name.startswith("top"))


def upward(direction: np.ndarray) -> np.ndarray:
    """The plane normal for a view direction, turned so that it points up (+z); d and -d cut the same plane."""
    d = np.asarray(direction, float)
    return -d if d[2] < 0 else d


def top_lowest(vertices: np.ndarray, faces: np.ndarray, normal: np.ndarray, offset: float) -> float:
    """Lowest z of the part of a closed surface above the plane n . x = offset (vertices and section points)."""
    V, F = np.asarray(vertices, float), np.asarray(faces, np.int64)
    d = V @ normal - offset
    z = [V[d > 0, 2]]
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    a, b = d[e[:, 0]], d[e[:, 1]]
    cross = (a > 0) != (b > 0)
    t = a[cross] / (a[cross] - b[cross])
    z.append(V[e[cross, 0], 2] + t * (V[e[cross, 1], 2] - V[e[cross, 0], 2]))
    z = np.concatenate(z)
    return float(z.min()) if len(z) else np.inf


def subtree_density(level: str, children: dict[str, list[str]], areas: dict[str, float], grammage: float) -> float:
    """Areal density that gives a level's outer shell the mass of all the paper of its subtree."""
    total, stack = areas[level], list(children.get(level, []))
    while stack:
        g = stack.pop()
        total += 2.0 * areas[g]  # its own shell and the cavity wall it leaves in its parent
        stack += children.get(g, [])
    return grammage * total / areas[level]


def open_level(
    outer: tuple[np.ndarray, np.ndarray],
    children: dict[str, tuple[np.ndarray, np.ndarray]],
    densities: dict[str, float],
    directions: np.ndarray,
    mm_per_unit: float,
    face_budget: int,
    *,
    name: str = "level",
    start: int = 0,
    max_attempts: int = 6,
    stability: bool = True,
    grammage: float = 160.0,
    seconds: float = 3.0,
    support: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
    tol=TOL,
    paper_mm: float | None = None,
    submit: Callable[[Callable, dict], Job] | None = None,
    window: int = 1,
    idle: Callable[[], int] | None = None,
) -> LevelCut:
    """Cut `outer` around `children` along the best view (from `start`) that cuts validly and stands.

    Geometry is in model units; `mm_per_unit` gives print size, at which the stability test runs (z up,
    the model in its display pose). `densities` are the children's areal densities (`subtree_density`).
    `support` holds the fixed pieces an inner level rests in (its opened parent's bottom pieces, model units):
    the level is tested standing in them rather than on the table. `paper_mm` (paper thickness) sets the
    cavities' smallest gap (`paper.cavity_gap_mm`; None: a share of the clearance). Raises NestingError
    listing every attempt when no plane in `max_attempts` cuts works. There is no wall-clock budget: it would make
    the chosen plane depend on how busy the machine is, and a build must not (same inputs, same PDF).
    `submit`, `window` and `idle` run up to `window` jobs (a plane's cut, a pose of its test) at once in worker
    processes (`search_planes`); the chosen plane is the same as one by one.
    """
    t0 = time.perf_counter()
    ground = min([float(np.asarray(outer[0])[:, 2].min())]
                 + [float(np.asarray(v)[:, 2].min()) for v, _ in (support or {}).values()])
    planes = level_planes(outer, children, directions, mm_per_unit, ground)
    held = [Body(g, np.asarray(v, float) * mm_per_unit, np.asarray(f, np.int64), fixed=True)
            for g, (v, f) in (support or {}).items()]
    inner = [Body(g, v * mm_per_unit, f, densities[g]) for g, (v, f) in zip(children, planes.kids, strict=True)]
    stands = Stands(tuple(inner), tuple(held), ground, mm_per_unit, grammage, seconds) if stability else None
    OV, OF = planes.outer
    try:
        found = search_planes((OV, OF), planes.kids, planes.directions, planes.point_for, mm_per_unit, face_budget,
                              max_attempts, tol, start=start, precheck=planes.precheck, accept=stands, submit=submit,
                              window=window, idle=idle,
                              min_gap_mm=None if paper_mm is None else cavity_gap_mm(paper_mm))
    except NestingError as exc:
        why = child_names(exc.args[0], list(children))
        raise NestingError(f"cannot open level {name!r}: {why}. To go on: try more planes "
                           f"(options.cut_attempts, now {max_attempts}), start at another view "
                           f"(groups.{name}.view), or give the children more room (clearance_mm, a source's "
                           f"grow_mm, a group's faces or min_edge_mm)", name) from None
    return LevelCut(found.result, found.kept, tuple(found.attempts), time.perf_counter() - t0)


@dataclass(frozen=True)
class LevelPlanes:
    """The planes a level's search visits: the level's outer, its children (model units), the point the planes
    pass near (the children's area centroid, moved by `plane_point`), and the ranked directions turned up."""

    outer: tuple[np.ndarray, np.ndarray]
    names: tuple[str, ...]
    kids: list[tuple[np.ndarray, np.ndarray]]
    point: np.ndarray
    directions: np.ndarray
    ground: float  # table height, model units
    on_table: float  # ON_TABLE_MM in model units
    _points: dict = field(default_factory=dict, repr=False, compare=False)  # point_for's, by direction

    def point_for(self, n: np.ndarray) -> np.ndarray:
        """`plane_point` of the plane with normal `n` (placed once per direction: the order, the precheck and
        the cut all ask)."""
        key = np.asarray(n, float).tobytes()
        if key not in self._points:
            self._points[key] = plane_point(self.kids, n, self.point)
        return self._points[key]

    def precheck(self, n: np.ndarray) -> str | None:
        """Why a plane is passed over before cutting: it misses a child, or the top piece reaches the table."""
        c = float(n @ self.point_for(n))
        for g, (v, _) in zip(self.names, self.kids, strict=True):
            d = v @ n - c
            if not ((d > 0).any() and (d < 0).any()):
                return f"the plane misses child {g!r}, which would be sealed in one piece"
        if top_lowest(*self.outer, n, c) <= self.ground + self.on_table:
            return "the top piece would stand on the table, so it could not be lifted off"
        return None

    def calls(self, start: int, max_attempts: int, mm_per_unit: float, face_budget: int, tol=TOL,
              min_gap_mm: float | None = None) -> list[dict]:
        """The `cut_plane` calls of the planes the search cuts, in its order (`plane_search.plane_call`)."""
        visits = candidates(self.directions, self.kids, self.point_for, start, self.precheck, limit=max_attempts)
        return [plane_call(self.outer, self.kids, c.rank, c.direction, self.point_for(c.direction), mm_per_unit,
                           face_budget, tol, min_gap_mm) for c in visits if c.skip is None]


def level_planes(outer: tuple[np.ndarray, np.ndarray], children: dict[str, tuple[np.ndarray, np.ndarray]],
                 directions: np.ndarray, mm_per_unit: float, ground: float) -> LevelPlanes:
    """A level's `LevelPlanes`, from its meshes and its view ranking."""
    kids = [(np.asarray(v, float), np.asarray(f, np.int64)) for v, f in children.values()]
    D = np.array([upward(d) for d in np.asarray(directions, float).reshape(-1, 3)])
    return LevelPlanes(tuple(np.asarray(a) for a in outer), tuple(children), kids, area_centroid(*join_meshes(kids)),
                       D, ground, ON_TABLE_MM / mm_per_unit)


def offer_cuts(name: str, store_url: str, outer_ref: str, child_refs: dict[str, str], view_ref: str, parent_ref: str,
               start: int, max_attempts: int, mm_per_unit: float, face_budget: int,
               paper_mm: float | None = None) -> None:
    """Offer a nested level's first planes (`plane_search.PREFETCH`) while its parent's search runs: a worker
    that search can spare cuts them before this level's own search starts. The table height its precheck
    needs comes from its opened parent, not known yet: the parent's lowest point stands in (at or below it,
    so no plane the search will cut is left out). Nothing is read or computed until a running search asks
    (a cached parent's search never does)."""
    def calls() -> list[dict]:
        store = Store(store_url)
        outer = store.get_mesh(outer_ref)
        kids = {g: store.get_mesh(r) for g, r in child_refs.items()}
        ground = min(float(np.asarray(outer[0])[:, 2].min()), float(store.get_mesh(parent_ref)[0][:, 2].min()))
        planes = level_planes(outer, kids, store.get(view_ref)["direction"].values, mm_per_unit, ground)
        gap = None if paper_mm is None else cavity_gap_mm(paper_mm)
        return planes.calls(start, max_attempts, mm_per_unit, face_budget, TOL, gap)

    PREFETCH.offer(name, calls)


def child_names(message: str, names: list[str]) -> str:
    """`message` of the geometry below (which numbers a level's children: `child 2`, `cavity 0+1`, `children 0,
    1`, `children 0 and 2`) with each number replaced by that child's name, so the user reads which structure."""
    def named(m: re.Match) -> str:
        return re.sub(r"\d+", lambda d: repr(names[int(d.group())]) if int(d.group()) < len(names) else d.group(),
                      m.group())

    return re.sub(r"\b(?:child|cavity) \d+(?:\+\d+)*|\bchildren \d+(?:(?:, | and )\d+)*", named, message)


# -- Prefect task ---------------------------------------------------------------------------------------------


@step_task("cut", version="2")
@fans_out
def cut_level_step(name: str, outer_ref: str, child_refs: dict[str, str], subtree_refs: dict[str, str],
                   children: dict[str, list[str]], view_ref: str, start: int, max_attempts: int, stability: bool,
                   grammage_gsm: float, mm_per_unit: float, face_budget: int, store_url: str,
                   support_refs: dict[str, str] | None = None, paper_mm: float | None = None) -> dict:
    """Cut one level along the best view that stands (an inner level standing in `support_refs`, its opened
    parent's bottom pieces), its cavities at least the paper's gap (`paper_mm`, None: as before); store each
    piece as a papermesh. The body stays in the build's process and tries planes in its worker processes,
    as many at once as there are workers (`nestcraft.workers.submit`)."""
    logger = run_logger()
    store = Store(store_url)
    PREFETCH.withdraw(name)  # this search cuts its own planes from now on (those started ahead it takes)

    mesh = store.get_mesh
    outer = mesh(outer_ref)
    kids = {g: mesh(r) for g, r in child_refs.items()}
    areas = {g: float(face_areas(*mesh(r)).sum()) for g, r in subtree_refs.items()}
    densities = {g: subtree_density(g, children, areas, grammage_gsm) for g in kids}
    directions = store.get(view_ref)["direction"].values
    support = {g: mesh(r) for g, r in (support_refs or {}).items()}
    level = open_level(outer, kids, densities, directions, mm_per_unit, face_budget, name=name, start=start,
                       max_attempts=max_attempts, stability=stability, grammage=grammage_gsm, support=support,
                       paper_mm=paper_mm, submit=submit if width() > 1 else None, window=width(), idle=idle)
    refs, created = {}, []
    for p in level.cut.pieces:
        refs[p.name], new = store.put_mesh("piece", p.vertices, p.faces, source=p.source,
                                           attrs={"name": f"{name}/{p.name}", "step": "cut", "level": name,
                                                  "outer": outer_ref})
        created += [refs[p.name]] if new else []
    plane = level.cut.plane
    chosen = next(a for a in level.attempts if a.ok)
    stab = level.stability
    poses = {r.pose: [_jsonable(dataclasses.asdict(b)) for b in r.bodies] for r in (stab.assembled, stab.opened)
             } if stab else {}
    logger.info("%s: cut along view %d (normal %s) after %d attempt(s) into %s; stability %s", name, chosen.rank,
                np.round(plane.normal, 3).tolist(), sum(a.cut_s > 0 for a in level.attempts),
                ", ".join(f"{p.name} ({p.report.n_faces} faces)" for p in level.cut.pieces),
                "off" if stab is None else "passed")
    return {
        "refs": refs, "created": created,
        "plane": {"normal": plane.normal.tolist(), "point": plane.point.tolist(), "view_rank": chosen.rank},
        "attempts": [dataclasses.asdict(a) for a in level.attempts if not a.reason.startswith("skipped: same")],
        "stats": {"cut_s": sum(a.cut_s for a in level.attempts), "stability_s": sum(a.check_s for a in level.attempts),
                  "seconds": level.seconds, "faces": {p.name: p.report.n_faces for p in level.cut.pieces},
                  "envelope_volume": level.cut.envelope_volume, "notes": list(level.cut.notes)},
        "stability": {"checked": stab is not None, "poses": poses,
                      "removed": list(stab.removed) if stab else [],
                      "set_down_deg": {r.pose: r.set_down_deg for r in (stab.assembled, stab.opened)} if stab else {}},
    }


def _jsonable(d: dict) -> dict:
    return {k: list(v) if isinstance(v, tuple) else float(v) if isinstance(v, np.floating) else v
            for k, v in d.items()}
