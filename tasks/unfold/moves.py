"""Batched evaluation of candidate moves of the cut-tree search.

For each candidate the polygons split into three groups: those that move rigidly with the smaller side
of the tree (rows A: faces and the tabs they carry), those that change shape or disappear (tabs whose
corner wedges change, the tab of the edge that becomes a fold, and the new cut's tab, tried on both
sides), and the rest, which stay. Only pairs across groups can change, so all candidates are tested
together: rows A of every candidate against the stored polygons, then the new tabs against everything
of their own candidate. The energy change is the new pairs minus the current pairs that cross groups.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nestcraft.tasks.unfold.cuttree import hinge
from nestcraft.tasks.unfold.overlap import Frames, boxes, cross_overlaps, frames


@dataclass
class Batch:
    """Evaluated candidate moves: energy changes and what is needed to apply any one of them."""

    delta: np.ndarray  # (C,) int64
    kind: list  # per candidate: ("tree", edge_out, child, edge_in) or ("flip", edge)
    rot: np.ndarray  # (C, 2, 2)
    shift: np.ndarray  # (C, 2)
    rows_cand: np.ndarray  # new polygons: candidate of each row
    rows_id: np.ndarray  # polygon id of each row
    rows_poly: np.ndarray  # (R, 4, 2)
    rows_opt: np.ndarray  # -1, or the side option (0 child, 1 parent) of a new cut's tab
    pair_cand: np.ndarray  # new overlapping pairs: candidate, ids, option (-1 = any)
    pair_ids: np.ndarray
    pair_opt: np.ndarray
    best_opt: np.ndarray  # (C,) chosen option per tree candidate
    owners: np.ndarray  # (C, 2) owner face per option
    moving: list  # per candidate (lo, hi, sub)
    dblocked: np.ndarray  # (C,) change in blocked tabs
    rows_blocked: np.ndarray  # per row: whether the tab's edge is blocked after the move (new rows)
    rows_new: np.ndarray  # per row: a re-shaped, new or flipped tab (not a rigidly moved polygon)


def evaluate_moves(st, moves: list, flips: list) -> Batch:
    """Energy changes of tree moves `(edge_out, child, edge_in)` and tab flips, in one batch.

    `st` is the `CutTreeSearch` state (read only). See the module docstring.
    """
    g, t, nf, ne = st.g, st.tree, st.nf, st.ne
    n_tree = len(moves)
    kind = [("tree", *m) for m in moves] + [("flip", e) for e in flips]
    c_all = len(kind)
    ch = np.array([m[1] for m in moves], np.int64)
    ei = np.array([m[2] for m in moves], np.int64)
    lo = np.zeros(c_all, np.int64)
    hi = np.zeros(c_all, np.int64)
    sub = np.ones(c_all, bool)
    lo[:n_tree], hi[:n_tree] = t.tin[ch], t.tin[ch] + t.size[ch]
    sub[:n_tree] = 2 * t.size[ch] <= nf  # flips: empty moving set (lo = hi = 0, sub)

    def moving(c, faces):
        tf = t.tin[faces]
        return ((tf >= lo[c]) & (tf < hi[c])) == sub[c]

    rot = np.tile(np.eye(2), (c_all, 1, 1))
    shift = np.zeros((c_all, 2))
    if n_tree:
        fa, fb = g.edge_faces[ei, 0], g.edge_faces[ei, 1]
        a_moves = moving(np.arange(n_tree), fa)
        mover, anchor = np.where(a_moves, fa, fb), np.where(a_moves, fb, fa)
        rot[:n_tree], shift[:n_tree] = hinge(g, ei, mover, st.xy[mover], st.xy[anchor])
    # polygons that disappear or change shape (besides moving rigidly), per candidate
    gone_c, gone_id = [], []
    new_cand, new_edge, new_face, new_caps, new_opt = [], [], [], [], []
    other_caps = []  # caps on the other side of each re-shaped tab (whether it is blocked)
    owners = np.full((c_all, 2), -1, np.int64)
    for c, (e_out, child, e_in) in enumerate(moves):
        verts = (*g.edges[e_out], *g.edges[e_in])
        toggled = (e_out, e_in)
        caps = {}
        for v in set(int(x) for x in verts):
            for e, s, end, cap in st.shaper.vertex_caps(v, st.fold, toggled):
                caps[(e, s, end)] = cap
        near = np.unique(np.concatenate([st.vertex_edges[v] for v in verts]))
        reshaped = near[(st.owner[near] >= 0) & (near != e_in)]
        gone_c += [c] * (len(reshaped) + 1)
        gone_id += (nf + reshaped).tolist() + [nf + e_in]
        for e in reshaped.tolist():
            s = st.shaper.side(e, int(st.owner[e]))
            new_cand.append(c)
            new_edge.append(e)
            new_face.append(int(st.owner[e]))
            new_caps.append([caps.get((e, s, k), st.caps[e, s, k]) for k in (0, 1)])
            other_caps.append([caps.get((e, 1 - s, k), st.caps[e, 1 - s, k]) for k in (0, 1)])
            new_opt.append(-1)
        for o, f in enumerate((child, int(t.parent[child]))):
            s = st.shaper.side(e_out, f)
            owners[c, o] = f
            new_cand.append(c)
            new_edge.append(e_out)
            new_face.append(f)
            new_caps.append([caps.get((e_out, s, k), 0.0) for k in (0, 1)])
            other_caps.append(new_caps[-1])
            new_opt.append(o)
    for c, e in enumerate(flips, start=n_tree):
        f = int(g.edge_faces[e, 1] if st.owner[e] == g.edge_faces[e, 0] else g.edge_faces[e, 0])
        gone_c.append(c)
        gone_id.append(nf + e)
        owners[c, 0] = f
        new_cand.append(c)
        new_edge.append(e)
        new_face.append(f)
        new_caps.append(st.caps[e, st.shaper.side(e, f)].tolist())
        other_caps.append(st.caps[e, 1 - st.shaper.side(e, f)].tolist())
        new_opt.append(-1)
    stride = nf + ne
    gone = np.zeros((c_all, stride), bool)
    gone[np.array(gone_c, np.int64), np.array(gone_id, np.int64)] = True

    def is_gone(c, ids):
        return gone[c, ids]

    # rows A: polygons moving rigidly (faces of the moving side and their tabs, except gone ones)
    act = np.flatnonzero(st.active)
    act_face = st.face_of(act)
    rows_c, rows_i = [], []
    for c in range(n_tree):
        sel = act[moving(c, act_face)]
        sel = sel[~is_gone(c, sel)]
        rows_c.append(np.full(len(sel), c))
        rows_i.append(sel)
    ra_c = np.concatenate(rows_c).astype(np.int64) if rows_c else np.zeros(0, np.int64)
    ra_i = np.concatenate(rows_i).astype(np.int64) if rows_i else np.zeros(0, np.int64)
    ra_poly = np.einsum("rij,rvj->rvi", rot[ra_c], st.poly[ra_i]) + shift[ra_c][:, None, :]
    ra_fr = st.fr[ra_i].moved(rot[ra_c], shift[ra_c])
    ra_bb = boxes(ra_poly)
    act_fr = st.fr[act]
    hit = cross_overlaps(ra_poly, st.poly[act], st.eps, ra_bb, st.bb[act], ra_fr, act_fr)
    hc, hj = ra_c[hit[:, 0]], act[hit[:, 1]]
    ok = ~moving(hc, act_face[hit[:, 1]]) & ~is_gone(hc, hj)
    pair_cand = [hc[ok]]
    pair_ids = [np.stack([ra_i[hit[ok, 0]], hj[ok]], axis=1)]
    pair_opt = [np.full(int(ok.sum()), -1)]
    # rows B: re-shaped tabs, new cut tabs (two options) and flipped tabs
    nb_c = np.array(new_cand, np.int64)
    nb_e = np.array(new_edge, np.int64)
    nb_f = np.array(new_face, np.int64)
    nb_o = np.array(new_opt, np.int64)
    fxy = st.xy[nb_f]
    mv = moving(nb_c, nb_f)
    fxy = np.where(mv[:, None, None], np.einsum("rij,rvj->rvi", rot[nb_c], fxy) + shift[nb_c][:, None, :], fxy)
    nb_poly = st.tab_polys(nb_e, nb_f, fxy, np.array(new_caps, float).reshape(-1, 2))
    n_act, n_a = len(act), len(ra_i)
    reshaped_rows = np.flatnonzero(nb_o < 0)
    nb_fr = frames(nb_poly)
    targets = np.concatenate([st.poly[act], ra_poly, nb_poly[reshaped_rows]])
    t_fr = Frames.concat([act_fr, ra_fr, nb_fr[reshaped_rows]])
    hit = cross_overlaps(nb_poly, targets, st.eps, fa=nb_fr, fb=t_fr)
    r, j = hit[:, 0], hit[:, 1]
    rc = nb_c[r]
    ok = np.zeros(len(r), bool)
    tid = np.full(len(r), -1, np.int64)
    m0 = j < n_act  # stored polygons on the fixed side
    tid[m0] = act[j[m0]]
    ok[m0] = ~moving(rc[m0], act_face[j[m0]]) & ~is_gone(rc[m0], tid[m0])
    m1 = (j >= n_act) & (j < n_act + n_a)  # moved polygons of the same candidate
    tid[m1] = ra_i[j[m1] - n_act]
    ok[m1] = ra_c[j[m1] - n_act] == rc[m1]
    m2 = j >= n_act + n_a  # other re-shaped tabs of the same candidate (each pair once)
    r2 = reshaped_rows[np.maximum(j - n_act - n_a, 0)]
    tid[m2] = nf + nb_e[r2[m2]]
    ok[m2] = (nb_c[r2[m2]] == rc[m2]) & ((nb_o[r[m2]] >= 0) | (r2[m2] > r[m2]))
    pair_cand.append(rc[ok])
    pair_ids.append(np.stack([nf + nb_e[r[ok]], tid[ok]], axis=1))
    pair_opt.append(nb_o[r[ok]])
    pair_cand = np.concatenate(pair_cand)
    pair_ids = np.concatenate(pair_ids).astype(np.int64)
    pair_opt = np.concatenate(pair_opt)
    # energy change: new pairs minus the current pairs that disappear
    base = np.bincount(pair_cand[pair_opt < 0], minlength=c_all)
    opt_n = np.zeros((c_all, 2), np.int64)
    np.add.at(opt_n, (pair_cand[pair_opt >= 0], pair_opt[pair_opt >= 0]), 1)
    best_opt = (opt_n[:, 1] < opt_n[:, 0]).astype(np.int64)
    dropped = np.zeros(c_all, np.int64)
    if len(st.pairs):
        pf = st.face_of(st.pairs)
        cc = np.arange(c_all)[None, :]
        mp, mq = moving(cc, pf[:, :1]), moving(cc, pf[:, 1:])
        gone_p = is_gone(cc, st.pairs[:, :1]) | is_gone(cc, st.pairs[:, 1:])
        dropped = (gone_p | (mp != mq)).sum(axis=0)
    delta = base + opt_n[np.arange(c_all), best_opt] * (np.arange(c_all) < n_tree) - dropped
    # blocked tabs (fitting on neither side) after the move, and the change in their number
    fit = st.shaper.fits(nb_e, np.array(new_caps, float).reshape(-1, 2)) \
        | st.shaper.fits(nb_e, np.array(other_caps, float).reshape(-1, 2))
    out_fits = np.zeros(c_all, bool)
    np.logical_or.at(out_fits, nb_c[nb_o >= 0], fit[nb_o >= 0])
    rows_blocked = np.where(nb_o >= 0, ~out_fits[nb_c], ~fit)
    reshaped = nb_o < 0
    dblocked = np.zeros(c_all, np.int64)
    np.add.at(dblocked, nb_c[reshaped], rows_blocked[reshaped].astype(np.int64)
              - st.blocked[nb_e[reshaped]].astype(np.int64))
    if n_tree:
        dblocked[:n_tree] += (~out_fits[:n_tree]).astype(np.int64) - st.blocked[ei].astype(np.int64)
    rows_cand = np.concatenate([ra_c, nb_c])
    rows_id = np.concatenate([ra_i, nf + nb_e])
    rows_poly = np.concatenate([ra_poly, nb_poly])
    rows_opt = np.concatenate([np.full(len(ra_c), -1), nb_o])
    return Batch(delta, kind, rot, shift, rows_cand, rows_id, rows_poly, rows_opt, pair_cand, pair_ids,
                 pair_opt, best_opt, owners, [(lo[c], hi[c], sub[c]) for c in range(c_all)], dblocked,
                 np.concatenate([np.zeros(len(ra_c), bool), rows_blocked]),
                 np.concatenate([np.zeros(len(ra_c), bool), np.ones(len(nb_c), bool)]))
