"""Nesting clearance between papermeshes: an inner papermesh must lie inside its parent with a gap,
and sibling papermeshes must not touch.

The fix is local first: vertices that come too close are pushed (inward for an inner mesh, apart for
siblings) to the clearance, and faces that an outer vertex comes too close to are pushed by
barycentric share; any step that would break the papermesh (a flipped face, an angle under the
minimum, a self-intersection) is damped, then undone. An inner papermesh that touches or crosses its
parent along a wall (layered surfaces with zero thickness there) is then pushed in smoothly where it is
too close (`local_push.smooth_push`: the wall moves in, its surroundings follow, the rest stays). If that
does not converge either, a uniform shrink about the centroid (angles and embedding unchanged) is the
fallback.

Siblings are also pushed apart where an edge of one comes too close to an edge of the other (coarse
papermeshes, with edges of 5 mm and more, often meet edge to edge with no vertex near, and got no push at
all); if pushing does not part them, both move rigidly apart (`translate_apart`: every angle and edge kept),
and only then shrink (which edges at the 5 mm minimum do not allow). With a paper thickness, siblings are
parted by the sibling gap (`paper.sibling_gap_mm`: a cavity gap around each and the parent's two walls
between their cavities) where that keeps them inside their parent, else by the clearance, as before.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nestcraft.caching import step_task
from nestcraft.errors import NestingError
from nestcraft.geometry.distance import barycentric
from nestcraft.geometry.measure import face_normals, triangle_angles
from nestcraft.geometry.solids import to_manifold
from nestcraft.meshcheck import self_intersecting_faces
from nestcraft.store import Store
from nestcraft.tasks.nesting.hierarchy import depths
from nestcraft.tasks.nesting.local_push import outside_figures, smooth_push
from nestcraft.tasks.nesting.paper import nesting_clearance_mm, sibling_gap_mm
from nestcraft.tasks.nesting.proximity import close_face_pairs, point_mesh_distance, surface_gap, winding_number
from nestcraft.tolerances import TOL
from nestcraft.workers import run_logger

MARGIN = 1.05  # pushes aim at this multiple of the clearance, so rounding never leaves it short
MAX_ITERATIONS = 40
TRANSLATE_ROUNDS = 20  # rigid moves of two siblings apart, each along their too-close face pairs
TRANSLATE_REACH = 1.0  # ... moving each by at most this many clearances in all
MOSTLY_OUTSIDE = 0.5  # an inner papermesh with more of its vertices outside its parent is not pushed in
POKE_REPORT_MM = 0.05  # an inner papermesh outside its parent by less is reported by its gap (not "0.0 mm out")
# (the structures' own nesting allows at most hierarchy.MAX_OUTSIDE_SHARE of the inner's volume outside;
# a coarse papermesh may stick out further than its structure)


@dataclass(frozen=True)
class FitResult:
    """The moved inner papermesh (same faces) and what was done to it; lengths in model units."""

    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64
    method: str  # "none" | "push" | "smooth" (smooth local push, a touching nest) | "translate" | "shrink"
    clearance: float  # achieved minimum distance to the other surface
    max_displacement: float
    n_moved: int
    scale: float  # uniform shrink factor (1.0 unless method == "shrink")
    iterations: int
    mean_displacement: float = 0.0  # over the vertices that moved

    @property
    def moved_share(self) -> float:
        """Share of the vertices that moved."""
        return self.n_moved / max(len(self.vertices), 1)


@dataclass(frozen=True)
class SeparateResult:
    """Two siblings moved apart; `a` and `b` keep their faces."""

    a: FitResult
    b: FitResult
    clearance: float


def min_distance(VA: np.ndarray, FA: np.ndarray, VB: np.ndarray, FB: np.ndarray) -> float:
    """Exact minimum distance between two triangle surfaces (all candidate triangle pairs, float64);
    0.0 if they intersect or touch."""
    return surface_gap(VA, FA, VB, FB)[0]


def inside(V_in: np.ndarray, F_in: np.ndarray, V_out: np.ndarray, F_out: np.ndarray) -> bool:
    """True when the inner closed surface lies strictly inside the outer one.

    Exact test: the surfaces do not meet (triangle-pair test) and a vertex of the inner has winding
    number 1 with respect to the outer; cross-checked with manifold3d's boolean (the volume of inner
    minus outer must vanish, up to its float32 storage).
    """
    if min_distance(V_in, F_in, V_out, F_out) == 0.0:
        return False
    if winding_number(np.asarray(V_in, float)[F_in[0, :1]], V_out, F_out)[0] < 0.5:
        return False
    inner = to_manifold(V_in, F_in, "inner papermesh")
    residual = (inner - to_manifold(V_out, F_out, "outer papermesh")).volume()
    return bool(residual <= TOL.boolean_residual_frac * max(inner.volume(), np.finfo(float).tiny))


def fit_inside(
    inner_V: np.ndarray,
    inner_F: np.ndarray,
    outer_V: np.ndarray,
    outer_F: np.ndarray,
    clearance_units: float,
    min_angle_deg: float = TOL.min_angle_deg,
    min_edge_units: float = 0.0,
) -> FitResult:
    """Move or shrink an inner papermesh until it lies inside the outer with at least the clearance.

    Parameters
    ----------
    inner_V : (V, 3) float64; inner_F : (F, 3) int64, closed, outward
    outer_V : (W, 3) float64; outer_F : (G, 3) int64, closed, outward
    clearance_units : required minimum gap, model units
    min_angle_deg, min_edge_units : papermesh limits the moved mesh must keep

    Order of fixes: the vertex push (`_push_loop`), then the smooth local push of a touching wall
    (`local_push.smooth_push`), then a uniform shrink; the first that reaches the clearance is kept.

    Raises
    ------
    NestingError
        the inner is mostly outside the outer, or no push/shrink reaches the clearance.
    """
    V = np.array(inner_V, np.float64)
    F = np.asarray(inner_F, np.int64)
    OV, OF = np.asarray(outer_V, np.float64), np.asarray(outer_F, np.int64)
    w = winding_number(V, OV, OF)
    if (w > 0.5).mean() < MOSTLY_OUTSIDE:
        raise NestingError(f"inner papermesh is mostly outside its parent ({(w <= 0.5).mean():.0%} of its vertices)")
    gap = min_distance(V, F, OV, OF)
    if gap >= clearance_units and inside(V, F, OV, OF):
        return FitResult(V, F, "none", gap, 0.0, 0, 1.0, 0)

    def pushes(X):
        return _inner_pushes(X, F, OV, OF, clearance_units * MARGIN)

    def ok(X):
        g = min_distance(X, F, OV, OF)
        return g >= clearance_units and inside(X, F, OV, OF), g

    result = _push_loop(V, F, pushes, ok, min_angle_deg, min_edge_units)
    if result is not None:
        X, g, it = result
        return _result(V, X, F, "push", g, 1.0, it)
    min_angle = np.radians(min_angle_deg)
    smooth = smooth_push(V, F, OV, OF, clearance_units * MARGIN, ok,
                         lambda new, old: _valid(new, F, old, min_angle, min_edge_units))
    if smooth is not None:
        return _result(V, smooth.vertices, F, "smooth", smooth.gap, 1.0, smooth.iterations)
    X, s, g = _shrink(V, F, lambda X: ok(X), min_edge_units)
    if X is None:
        raise NestingError(
            f"cannot fit the inner papermesh inside its parent with clearance {clearance_units:.4g} "
            f"(gap now {gap:.4g}): pushing failed and no uniform shrink >= 0.3 works"
        )
    return _result(V, X, F, "shrink", g, s, 0)


def separate(
    VA: np.ndarray,
    FA: np.ndarray,
    VB: np.ndarray,
    FB: np.ndarray,
    clearance_units: float,
    min_angle_deg: float = TOL.min_angle_deg,
    min_edge_units: float = 0.0,
) -> SeparateResult:
    """Move two sibling papermeshes apart where they come closer than the clearance.

    Both meshes move, each by half of what is missing where they come too close (vertices near the other
    surface, faces near its vertices, edges near its edges); if that does not part them, both move rigidly
    apart (`translate_apart`); the last fallback shrinks both about their own centroids by one common factor.

    Raises
    ------
    NestingError
        the siblings overlap by much (a quarter of either's vertices inside the other), or no fix works.
    """
    A, B = np.array(VA, np.float64), np.array(VB, np.float64)
    FA, FB = np.asarray(FA, np.int64), np.asarray(FB, np.int64)
    for X, Y, YF, name in ((A, B, FB, "first"), (B, A, FA, "second")):
        frac = (winding_number(X, Y, YF) > 0.5).mean()
        if frac > 0.25:
            raise NestingError(f"siblings overlap: {frac:.0%} of the {name} papermesh's vertices are inside the other")
    gap = min_distance(A, FA, B, FB)
    if gap >= clearance_units:
        none_a, none_b = (FitResult(X, XF, "none", gap, 0.0, 0, 1.0, 0) for X, XF in ((A, FA), (B, FB)))
        return SeparateResult(none_a, none_b, gap)
    nA = len(A)
    F = np.vstack([FA, FB + nA])
    target = clearance_units * MARGIN

    def pushes(X):
        a, b = X[:nA], X[nA:]
        da = _sibling_pushes(a, FA, b, FB, target)
        db = _sibling_pushes(b, FB, a, FA, target)
        return np.vstack([da, db])

    def ok(X):
        g = min_distance(X[:nA], FA, X[nA:], FB)
        return g >= clearance_units, g

    result = _push_loop(np.vstack([A, B]), F, pushes, ok, min_angle_deg, min_edge_units, separate_parts=nA)
    if result is not None:
        X, g, it = result
        return SeparateResult(_result(A, X[:nA], FA, "push", g, 1.0, it), _result(B, X[nA:], FB, "push", g, 1.0, it), g)

    moved = translate_apart(A, FA, B, FB, clearance_units)
    if moved is not None:
        a, b, g = moved
        return SeparateResult(_result(A, a, FA, "translate", g, 1.0, 0), _result(B, b, FB, "translate", g, 1.0, 0), g)

    def scaled(s):
        return np.vstack([_scale(A, s), _scale(B, s)])

    X, s, g = _shrink(np.vstack([A, B]), F, lambda X: ok(X), min_edge_units, scaler=scaled)
    if X is None:
        raise NestingError(f"cannot separate the siblings to clearance {clearance_units:.4g} (gap now {gap:.4g})")
    return SeparateResult(_result(A, X[:nA], FA, "shrink", g, s, 0), _result(B, X[nA:], FB, "shrink", g, s, 0), g)


def translate_apart(VA: np.ndarray, FA: np.ndarray, VB: np.ndarray, FB: np.ndarray, clearance_units: float,
                    rounds: int = TRANSLATE_ROUNDS) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Two siblings moved rigidly apart, half each, until they are `clearance_units` apart: (A, B, gap), or None
    when `rounds` moves, each along the summed directions of the too-close face pairs and at most
    TRANSLATE_REACH clearances in all per sibling, do not part them. A rigid move keeps every angle and edge,
    where a local push or a shrink may break the papermesh limits (edges at the 5 mm minimum cannot shrink)."""
    A, B = np.array(VA, np.float64), np.array(VB, np.float64)
    target = clearance_units * MARGIN
    shift = np.zeros(3)
    for _ in range(rounds):
        g = min_distance(A + shift, FA, B - shift, FB)
        if g >= clearance_units:
            return A + shift, B - shift, g
        _, _, d, pa, pb = close_face_pairs(A + shift, FA, B - shift, FB, target)
        diff = pa - pb
        length = np.linalg.norm(diff, axis=1, keepdims=True)
        centres = (A + shift).mean(axis=0) - (B - shift).mean(axis=0)
        fallback = centres / max(float(np.linalg.norm(centres)), 1e-300)
        dirs = np.where(length > 0, diff / np.maximum(length, 1e-300), fallback)
        u = ((target - d)[:, None] * dirs).sum(axis=0)
        if not np.linalg.norm(u) > 0:
            return None
        u /= np.linalg.norm(u)
        step = float((target - d).max()) / 2
        if np.linalg.norm(shift + step * u) > TRANSLATE_REACH * clearance_units:
            return None
        shift = shift + step * u
    g = min_distance(A + shift, FA, B - shift, FB)
    return (A + shift, B - shift, g) if g >= clearance_units else None


# --------------------------------------------------------------------------- internals


def _result(V0, X, F, method, gap, scale, it):
    disp = np.linalg.norm(X - V0, axis=1)
    moved = disp > 0
    return FitResult(X, F, method, float(gap), float(disp.max()), int(moved.sum()), float(scale), it,
                     float(disp[moved].mean()) if moved.any() else 0.0)


def _inner_pushes(X, F, OV, OF, target):
    """(V, 3) displacement: too-close inner vertices to `target` inside the outer; inner faces that an
    outer vertex comes too close to, away from it (barycentric share)."""
    delta = np.zeros_like(X)
    d, q, f = point_mesh_distance(X, OV, OF)
    w = winding_number(X, OV, OF)
    sign = np.where(w > 0.5, 1.0, -1.0)  # +1: inside the outer, as wanted
    near = (sign * d) < target
    if near.any():
        inward = _directions(X[near] - q[near], sign[near], face_normals(OV, OF)[f[near]], False)
        delta[near] = q[near] + inward * target - X[near]
    # outer vertices near inner faces: push those faces inward (away from the outer vertex)
    used = np.unique(OF)
    do, qo, fo = point_mesh_distance(OV[used], X, F)
    close = do < target
    if close.any():
        fn = face_normals(X, F)[fo[close]]
        amount = (target - do[close])[:, None] * -fn  # inner outward normal points at the outer wall
        _share(delta, F, X, qo[close], fo[close], amount)
    return delta


def _sibling_pushes(X, XF, Y, YF, target):
    """(V, 3) displacement of X, half of what separates it from Y by `target` (Y takes the other half):
    vertices closer than `target` to surface Y (or inside it) move away from it, and faces that a
    vertex of Y comes closer than `target` to move away from that vertex."""
    delta = np.zeros_like(X)
    d, q, f = point_mesh_distance(X, Y, YF)
    w = winding_number(X, Y, YF)
    sign = np.where(w > 0.5, -1.0, 1.0)  # +1: outside Y, as wanted
    near = (sign * d) < target
    if near.any():
        outward = _directions(X[near] - q[near], sign[near], face_normals(Y, YF)[f[near]], True)
        delta[near] = outward * ((target - sign[near] * d[near]) / 2)[:, None]
    used = np.unique(YF)
    dy, qy, fy = point_mesh_distance(Y[used], X, XF)
    close = dy < target
    if close.any():
        amount = ((target - dy[close]) / 2)[:, None] * -face_normals(X, XF)[fy[close]]
        _share(delta, XF, X, qy[close], fy[close], amount)
    # edges near edges, with no vertex near: the faces of X move away from the closest point on Y
    fx, _, dp, px, py = close_face_pairs(X, XF, Y, YF, target)
    if len(fx):
        diff = px - py
        length = np.linalg.norm(diff, axis=1, keepdims=True)
        away = np.where(length > 0, diff / np.maximum(length, 1e-300), -face_normals(X, XF)[fx])
        _share(delta, XF, X, px, fx, ((target - dp) / 2)[:, None] * away)
    return delta


def _directions(diff, sign, fallback_normal, outward):
    """Unit directions along +-diff (sign), or the face normal where diff vanishes."""
    n = np.linalg.norm(diff, axis=1, keepdims=True)
    fb = fallback_normal if outward else -fallback_normal
    return np.where(n > 1e-12, diff * sign[:, None] / np.maximum(n, 1e-300), fb)


def _share(delta, F, X, points, face, amount):
    """Give the corners of each face the push that moves its closest point by `amount` (barycentric
    share, averaged per corner); a corner keeps the larger of this and its own vertex push."""
    tri = X[F[face]]
    b = barycentric(points, tri[:, 0], tri[:, 1], tri[:, 2])
    b /= np.maximum((b**2).sum(axis=1, keepdims=True), 1e-300)
    cnt = np.zeros(len(X))
    acc = np.zeros_like(X)
    for k in range(3):
        idx = F[face, k]
        cnt += np.bincount(idx, weights=(b[:, k] > 0).astype(float), minlength=len(X))
        for c in range(3):
            acc[:, c] += np.bincount(idx, weights=b[:, k] * amount[:, c], minlength=len(X))
    m = cnt > 0
    extra = np.zeros_like(X)
    extra[m] = acc[m] / cnt[m, None]
    replace = m & (np.linalg.norm(extra, axis=1) > np.linalg.norm(delta, axis=1))
    delta[replace] = extra[replace]


def _valid(X, F, X_old, min_angle, min_edge, n_parts=None):
    """Faces that break the papermesh limits after a move (flip, thin angle, short edge, crossing)."""
    ang = np.nan_to_num(triangle_angles(X, F), nan=0.0).min(axis=1)
    old_ang = np.nan_to_num(triangle_angles(X_old, F), nan=0.0).min(axis=1)
    flip = np.einsum("ij,ij->i", face_normals(X, F), face_normals(X_old, F)) < 0.3
    tri = X[F]
    edge = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2).min(axis=1)
    old_edge = np.linalg.norm(X_old[F][:, [1, 2, 0]] - X_old[F], axis=2).min(axis=1)
    bad = flip | (ang < np.minimum(min_angle, old_ang)) | (edge < np.minimum(min_edge, old_edge))
    if n_parts is None:
        bad |= self_intersecting_faces(X, F)
    else:
        split = int(np.searchsorted(F.max(axis=1) >= n_parts, True))
        bad[:split] |= self_intersecting_faces(X, F[:split])
        bad[split:] |= self_intersecting_faces(X, F[split:])
    return bad


def _push_loop(V, F, pushes, ok, min_angle_deg, min_edge, separate_parts=None):
    """Iterate guarded pushes until `ok`; returns (vertices, gap, iterations) or None."""
    X = V.copy()
    min_angle = np.radians(min_angle_deg)
    for it in range(1, MAX_ITERATIONS + 1):
        delta = pushes(X)
        moving = np.linalg.norm(delta, axis=1) > 0
        if not moving.any():
            break
        new = X + delta
        for _ in range(6):
            bad = _valid(new, F, X, min_angle, min_edge, separate_parts)
            if not bad.any():
                break
            idx = np.unique(F[bad])
            new[idx] = 0.5 * (new[idx] + X[idx])
        bad = _valid(new, F, X, min_angle, min_edge, separate_parts)
        new[np.unique(F[bad])] = X[np.unique(F[bad])]
        if np.array_equal(new, X):
            break
        X = new
        good, g = ok(X)
        if good:
            return X, g, it
    return None


def _scale(V, s):
    c = V.mean(axis=0)
    return c + s * (V - c)


def _shrink(V, F, ok, min_edge, scaler=None):
    """Largest uniform shrink s in [0.3, 1) (bisection) for which `ok`; (vertices, s, gap) or Nones."""
    scaler = scaler or (lambda s: _scale(V, s))
    lo_ok = None
    for s in (0.9, 0.75, 0.5, 0.3):
        good, g = ok(scaler(s))
        if good:
            lo_ok = (s, g)
            break
    if lo_ok is None:
        return None, None, None
    lo, g_lo = lo_ok
    hi = 1.0 if lo == 0.9 else {0.75: 0.9, 0.5: 0.75, 0.3: 0.5}[lo]
    for _ in range(12):
        mid = (lo + hi) / 2
        good, g = ok(scaler(mid))
        if good:
            lo, g_lo = mid, g
        else:
            hi = mid
    X = scaler(lo)
    if min_edge > 0:
        tri = X[F]
        if np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2).min() < min_edge:
            return None, None, None
    return X, lo, g_lo


# -- Prefect task ---------------------------------------------------------------------------------------------
def fit_hierarchy(meshes: dict[str, tuple[np.ndarray, np.ndarray]], parents: dict[str, str | None],
                  order: list[str], clearance: float, min_edge: float | dict[str, float], mm_per_unit: float = 1.0,
                  sibling_clearance: float | None = None
                  ) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], dict[str, dict]]:
    """Fit every papermesh inside its parent and apart from its siblings, top-down (lengths in model units).

    Level by level: each child is pushed (or shrunk) inside its already-fitted parent, then siblings that
    come closer than the sibling clearance (`sibling_clearance`, at least `clearance`; None: `clearance`) are
    moved apart. Where parting two siblings that far fails or takes one out of its parent's clearance, they are
    parted by `clearance` only (moves "apart-short"). `min_edge` is one shortest edge for every group or one
    per group (a group approximated with shorter edges may keep them); two siblings moved together keep the
    shorter of theirs. Returns the fitted meshes and per-group moves (max and mean over the moved vertices,
    share of vertices moved); `mm_per_unit` only sets the units of error messages.
    """
    sibling = clearance if sibling_clearance is None else max(clearance, sibling_clearance)
    edge = min_edge if isinstance(min_edge, dict) else dict.fromkeys(meshes, min_edge)
    fitted = dict(meshes)
    moves: dict[str, dict] = {g: {"method": "none", "max_move": 0.0, "moved_vertices": 0, "mean_move": 0.0,
                                  "moved_share": 0.0} for g in order}

    def note(g: str, r: FitResult, what: str) -> None:
        fitted[g] = (r.vertices, r.faces)
        if r.method != "none":
            m = moves[g]
            m["method"] = f"{m['method']}+{what}:{r.method}" if m["method"] != "none" else f"{what}:{r.method}"
            m["max_move"] = max(m["max_move"], r.max_displacement)
            m["moved_vertices"] = max(m["moved_vertices"], r.n_moved)
            m["mean_move"] = max(m["mean_move"], r.mean_displacement)
            m["moved_share"] = max(m["moved_share"], r.moved_share)

    depth = depths(parents)
    for d in sorted(set(depth.values())):
        level = [g for g in order if depth[g] == d]
        for g in level:
            p = parents[g]
            if p is not None:
                try:
                    note(g, fit_inside(*fitted[g], *fitted[p], clearance, min_edge_units=edge[g]), "inside")
                except NestingError as exc:
                    problem = fit_problem(g, p, fitted[g], fitted[p], exc.problem, clearance, edge[g], mm_per_unit)
                    raise NestingError(problem, f"{g!r} in {p!r}") from None
        for i, a in enumerate(level):
            for b in level[i + 1:]:
                if parents[a] != parents[b]:
                    continue
                short = min(edge[a], edge[b])
                r = _apart(fitted[a], fitted[b], fitted[parents[a]], sibling, clearance, short) \
                    if sibling > clearance else None
                what = "apart"
                if r is None:
                    try:
                        r = separate(*fitted[a], *fitted[b], clearance, min_edge_units=short)
                    except NestingError as exc:
                        raise NestingError(exc.problem, f"siblings {a!r} and {b!r}") from None
                    what = "apart" if sibling <= clearance or r.clearance >= sibling else "apart-short"
                note(a, r.a, what)
                note(b, r.b, what)
        for g in level:  # separating may not push a sibling back out of its parent
            p = parents[g]
            if p is not None and not (inside(*fitted[g], *fitted[p])
                                      and min_distance(*fitted[g], *fitted[p]) >= clearance * (1 - 1e-9)):
                raise NestingError(f"could not keep {g!r} inside {p!r} with {clearance:.4g} clearance", g)
    return fitted, moves


def _apart(A: tuple[np.ndarray, np.ndarray], B: tuple[np.ndarray, np.ndarray], parent: tuple[np.ndarray, np.ndarray],
           sibling: float, clearance: float, min_edge: float) -> SeparateResult | None:
    """Two siblings parted by the sibling clearance with both still inside their parent with the clearance,
    or None."""
    try:
        r = separate(*A, *B, sibling, min_edge_units=min_edge)
    except NestingError:
        return None
    for X in (r.a, r.b):
        if X.method != "none" and not (inside(X.vertices, X.faces, *parent)
                                       and min_distance(X.vertices, X.faces, *parent) >= clearance * (1 - 1e-9)):
            return None
    return r


def fit_problem(g: str, p: str, inner: tuple[np.ndarray, np.ndarray], outer: tuple[np.ndarray, np.ndarray],
                why: str, clearance: float, min_edge: float, mm_per_unit: float) -> str:
    """One line for an inner papermesh that cannot be fitted: which pokes out of which, how far (mm) and how
    much of it (share of its volume), why it failed, and the options to try."""
    depth, share = outside_figures(*inner, *outer)
    depth_mm, clearance_mm = depth * mm_per_unit, clearance * mm_per_unit
    pokes = depth_mm >= POKE_REPORT_MM
    gap = 0.0 if depth > 0 else min_distance(*inner, *outer) * mm_per_unit
    if pokes:
        where = (f"{g!r} pokes out of its parent {p!r} by up to {depth_mm:.1f} mm ({share:.1%} of its "
                 f"papermesh's volume outside)")
    elif depth > 0:
        where = f"{g!r} touches its parent {p!r} (out by under {POKE_REPORT_MM:g} mm)"
    else:
        where = f"{g!r} comes within {gap:.2f} mm of its parent {p!r}"
    if why.startswith("inner papermesh is mostly outside"):
        reason = "it lies mostly outside (" + why.split("(", 1)[1]
    else:
        reason = (f"no local push or uniform shrink reaches the {clearance * mm_per_unit:.3g} mm clearance with "
                  f"valid faces (edges >= {min_edge * mm_per_unit:.3g} mm, angles >= {TOL.min_angle_deg:g} deg)")
    shrink = max(1.0, np.ceil(depth_mm + clearance_mm if pokes else clearance_mm - gap))
    return (f"{where}: {reason}; try shrinking the source of {g!r} by {shrink:.0f} mm more (its `grow_mm` "
            f"lowered by {shrink:.0f}: `grow_mm: -{shrink:.0f}` if it has none), a lower "
            f"`groups.{g}.min_edge_mm` or more `groups.{g}.faces`, or a lower `options.clearance_mm`")


@step_task("fit", version="2")
def fit_nesting(papermesh_refs: dict[str, str], parents: dict[str, str | None], order: list[str],
                clearance_mm: float, mm_per_unit: float, store_url: str,
                min_edge_mm: dict[str, float] | None = None, paper_mm: float | None = None) -> dict:
    """Fit the papermeshes of a model inside each other with the print clearance; store the fitted ones.
    `min_edge_mm` gives a group's shortest edge where it is not the default (`groups.<g>.min_edge_mm`);
    `paper_mm` (paper thickness) raises the clearance to what the paper needs (`paper.nesting_clearance_mm`,
    the catalog's `clearance_mm` a floor; None: `clearance_mm` alone) and parts siblings by the sibling gap
    (`paper.sibling_gap_mm`) where they can be."""
    logger = run_logger()
    store = Store(store_url)
    meshes = {g: store.get_mesh(ref) for g, ref in papermesh_refs.items()}
    edges = {g: (min_edge_mm or {}).get(g, TOL.min_edge_mm) / mm_per_unit for g in meshes}
    clearance_mm = nesting_clearance_mm(clearance_mm, paper_mm)
    sibling_mm = None if paper_mm is None else max(clearance_mm, sibling_gap_mm(paper_mm))
    fitted, moves = fit_hierarchy(meshes, parents, order, clearance_mm / mm_per_unit, edges, mm_per_unit,
                                  None if sibling_mm is None else sibling_mm / mm_per_unit)
    refs, created = {}, []
    for g in order:
        # geometry and provenance only: an unchanged mesh keeps its ref, so nothing after re-runs
        refs[g], new = store.put_mesh("fitted", *fitted[g], attrs={"name": g, "step": "fit", "parent": parents[g],
                                                                  "input": papermesh_refs[g]})
        created += [refs[g]] if new else []
        if moves[g]["method"] != "none":
            logger.info("%s: %s, max move %.2f mm, mean %.2f mm, %d vertices (%.0f %%)", g, moves[g]["method"],
                        moves[g]["max_move"] * mm_per_unit, moves[g]["mean_move"] * mm_per_unit,
                        moves[g]["moved_vertices"], 100 * moves[g]["moved_share"])
    out_moves = {g: {"fit": m["method"], "max_move_mm": m["max_move"] * mm_per_unit,
                     "mean_move_mm": m["mean_move"] * mm_per_unit, "moved_vertices": m["moved_vertices"],
                     "moved_share": m["moved_share"]} for g, m in moves.items()}
    return {"refs": refs, "created": created, "moves": out_moves, "clearance_mm": clearance_mm,
            "sibling_clearance_mm": sibling_mm}
