"""Page fitting: a piece that does not fit a page is split by cuts along folds into patches that each fit.

Pieces are real unfoldings (Takahashi meshes and a 150-face sphere) at scales where the single patch is
1.3, 2 and 5 times too large for an A4 printable area; every result is checked independently: an
explicit rotation that fits the page, the net checker on the patches, faces once each and congruent,
one tab and matching labels on every new cut edge, and at least the area lower bound of patches.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from nestcraft.bench import takahashi_mesh as read_off
from nestcraft.errors import UnfoldError
from nestcraft.net import Net
from nestcraft.netcheck import check_net, check_split, signed_areas_2d
from nestcraft.tasks.unfold.pagefit import (
    FaceTooBigError,
    area_lower_bound,
    piece_points,
    split_group_to_fit,
    split_to_fit,
)
from nestcraft.tasks.unfold.rectfit import fit_scale, fits_page
from nestcraft.tasks.unfold.unfolder import prefix_labels, unfold
from nestcraft.tolerances import TOL

DATA = Path(__file__).parent / "data" / "takahashi"
A4_USABLE = (190.0, 253.0)  # A4 less 10 mm margins and the 12 mm header and footer bands
NXT = [1, 2, 0]


def sphere_150() -> tuple[np.ndarray, np.ndarray]:
    """A 150-face icosphere-like papermesh: the hull of 77 Fibonacci points, faces outward."""
    i = np.arange(77) + 0.5
    phi, theta = np.arccos(1 - 2 * i / 77), np.pi * (1 + 5 ** 0.5) * i
    v = 90.0 * np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1)
    f = ConvexHull(v).simplices
    normal = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    inward = np.einsum("ij,ij->i", normal, v[f].mean(axis=1)) < 0
    f[inward] = f[inward][:, ::-1]
    return v, f


@pytest.fixture(scope="module")
def pieces() -> dict:
    out = {}
    for name in ("tiger-112", "kitten-122", "bunny-128"):
        v, f = read_off(DATA / f"{name}.off")
        out[name] = unfold(v, f, name, seed=0, workers=1).piece
    v, f = sphere_150()
    assert len(f) == 150
    out["sphere-150"] = unfold(v, f, "sphere-150", seed=0, workers=1).piece
    return out


def single_fit(piece) -> float:
    return fit_scale(piece_points(piece), A4_USABLE)[0]


def pair(a, b) -> tuple[int, int]:
    return (int(min(a, b)), int(max(a, b)))


def edges_of(faces) -> set:
    return {pair(t[i], t[NXT[i]]) for t in np.asarray(faces).tolist() for i in range(3)}


def verify_split(piece, out, scale: float) -> None:
    """Every fact the split promises, checked without trusting pagefit's bookkeeping."""
    n = len(out)
    assert n >= 2
    assert [p.name for p in out] == [f"{piece.name}.{k}" for k in range(1, n + 1)]
    for p in out:  # an explicit rotation puts each patch (faces and tabs) inside the printable area
        pts = piece_points(p) * scale
        _, angle = fit_scale(pts, A4_USABLE)
        c, s = np.cos(angle), np.sin(angle)
        turned = pts @ np.array([[c, s], [-s, c]])
        size = np.ptp(turned, axis=0)
        assert size[0] <= A4_USABLE[0] + 1e-6 and size[1] <= A4_USABLE[1] + 1e-6, (p.name, size)
        assert fits_page(pts, A4_USABLE)
        assert np.array_equal(p.vertices_3d, piece.vertices_3d)
    assert check_split(out) == []
    assert check_net(Net([], out)) == [], "no overlaps inside any patch, tabs included"
    got = sorted(map(tuple, np.concatenate([p.faces_3d for p in out]).tolist()))
    assert got == sorted(map(tuple, np.asarray(piece.faces_3d).tolist())), "every face exactly once"
    v3 = np.asarray(piece.vertices_3d)
    for p in out:
        f3, f2 = np.asarray(p.faces_3d), np.asarray(p.faces_2d)
        d3 = np.linalg.norm(v3[f3[:, NXT]] - v3[f3], axis=2)
        d2 = np.linalg.norm(f2[:, NXT] - f2, axis=2)
        assert (np.abs(d2 - d3) <= TOL.congruence_rel * d3 + TOL.congruence_mm).all(), "2D faces congruent"
        assert (signed_areas_2d(f2) < 0).all(), "y down, counter-clockwise as seen, like the input"
    old_folds = {pair(*f.edge) for f in piece.folds}
    old_cuts = {pair(*c) for c in np.asarray(piece.cuts)}
    owner = {}
    for k, p in enumerate(out):
        for e in edges_of(p.faces_3d):
            owner.setdefault(e, set()).add(k)
    between = {e for e, ks in owner.items() if len(ks) == 2}
    new = between & old_folds
    assert new, "the split cuts some folds"
    tabs = {}
    for p in out:
        for t in p.tabs:
            tabs.setdefault(pair(*t.edge), []).append(t.label)
    all_cuts = set().union(*({pair(*c) for c in np.asarray(p.cuts)} for p in out))
    assert all_cuts >= new and all_cuts <= old_cuts | between
    numbers = []
    for e in sorted(all_cuts):
        assert len(tabs.get(e, [])) == 1, f"cut edge {e} has {len(tabs.get(e, []))} tabs"
        numbers.append(int(tabs[e][0]))
    assert len(set(numbers)) == len(numbers), "labels unique within the piece"
    for e in new:
        sides = [out[k].edge_labels.get(e) for k in sorted(owner[e])]
        assert sides[0] == sides[1] == tabs[e][0], f"new cut {e}: labels {sides}, tab {tabs[e][0]}"
    old_label = {pair(*t.edge): t.label for t in piece.tabs}
    assert all(tabs[e][0] == old_label[e] for e in all_cuts & old_cuts if old_label.get(e)), \
        "existing cuts keep their numbers"
    area = float(np.abs(signed_areas_2d(np.asarray(piece.faces_2d))).sum())
    area += sum(0.5 * abs(float(np.cross(q[:-1] - q[0], q[1:] - q[0]).sum()))
                for q in (np.asarray(t.polygon) for t in piece.tabs))
    bound = int(np.ceil(area * scale**2 / (A4_USABLE[0] * A4_USABLE[1]) - 1e-9))
    assert area_lower_bound(piece, scale, A4_USABLE) == bound
    assert bound <= n <= 3 * bound + 1, f"{n} patches against the area lower bound {bound}"


CASES = [("tiger-112", 1.3, (2, 2)), ("tiger-112", 2.0, (3, 6)), ("kitten-122", 2.0, (3, 6)),
         ("sphere-150", 1.3, (2, 2)), ("sphere-150", 2.0, (3, 6)), ("bunny-128", 1.3, (2, 2))]


@pytest.mark.parametrize(("name", "factor", "expect"), CASES)
def test_split_patches_fit_and_pass_the_checker(pieces, name, factor, expect):
    piece = pieces[name]
    scale = factor * single_fit(piece)
    out = split_to_fit(piece, scale, A4_USABLE, seed=0)
    verify_split(piece, out, scale)
    assert expect[0] <= len(out) <= expect[1]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["tiger-112", "sphere-150"])
def test_many_patches(pieces, name):
    piece = pieces[name]
    scale = 5.0 * single_fit(piece)
    out = split_to_fit(piece, scale, A4_USABLE, seed=0)
    verify_split(piece, out, scale)
    assert len(out) >= 10


def test_same_seed_same_patches(pieces):
    piece = pieces["kitten-122"]
    scale = 2.0 * single_fit(piece)
    a, b = (split_to_fit(piece, scale, A4_USABLE, seed=3) for _ in range(2))
    assert [p.name for p in a] == [p.name for p in b]
    for p, q in zip(a, b, strict=True):
        assert np.array_equal(p.faces_3d, q.faces_3d) and np.array_equal(p.faces_2d, q.faces_2d)
        assert [(t.edge, t.label, t.polygon.tolist()) for t in p.tabs] == \
            [(t.edge, t.label, t.polygon.tolist()) for t in q.tabs]
        assert p.edge_labels == q.edge_labels


def test_a_piece_that_fits_is_returned_unchanged(pieces):
    piece = pieces["tiger-112"]
    out = split_to_fit(piece, 0.99 * single_fit(piece), A4_USABLE)
    assert len(out) == 1 and out[0] is piece


def test_prefixed_labels_and_no_edge_labels_continue_the_numbering(pieces):
    """Labels carrying a piece code keep it on new cuts; a piece read back from the store (no edge
    labels, only tab labels) still gets matching labels on both sides of every cut."""
    piece = dataclasses.replace(prefix_labels(pieces["bunny-128"], "H1-"), edge_labels={})
    scale = 1.6 * single_fit(piece)
    out = split_to_fit(piece, scale, A4_USABLE)
    old = {int(t.label[3:]) for t in piece.tabs}
    labels = {t.label for p in out for t in p.tabs}
    assert all(lab.startswith("H1-") for lab in labels)
    new = {int(lab[3:]) for lab in labels} - old
    assert new and min(new) > max(old)
    for p in out:
        assert {e for e in p.edge_labels} == {pair(*c) for c in np.asarray(p.cuts)}
    assert check_split(out) == [] and check_net(Net([], out)) == []


def test_y_up_input_gives_y_up_patches(pieces):
    piece = pieces["sphere-150"]
    flip = np.array([1.0, -1.0])
    up = dataclasses.replace(piece, faces_2d=np.asarray(piece.faces_2d) * flip,
                             tabs=[dataclasses.replace(t, polygon=np.asarray(t.polygon) * flip) for t in piece.tabs])
    scale = 2.0 * single_fit(piece)
    down, out = split_to_fit(piece, scale, A4_USABLE), split_to_fit(up, scale, A4_USABLE)
    assert len(out) == len(down)
    assert all((signed_areas_2d(np.asarray(p.faces_2d)) > 0).all() for p in out)
    assert check_split(out, y_down=False) == [] and check_net(Net([], out), y_down=False) == []
    assert all(fits_page(piece_points(p) * scale, A4_USABLE) for p in out)


def test_a_face_larger_than_the_page_names_the_size_that_fits(pieces):
    piece = pieces["tiger-112"]
    with pytest.raises(FaceTooBigError) as err:
        split_to_fit(piece, 40.0, A4_USABLE)
    assert isinstance(err.value, UnfoldError)
    assert "tiger-112" in str(err.value) and "fits up to" in str(err.value)
    top = err.value.max_scale
    assert 0 < top < 40.0
    f = int(str(err.value.problem).split()[1])
    face = [np.asarray(piece.faces_2d)[f]] + [np.asarray(t.polygon) for t in piece.tabs
                                                 if t.polygon.shape and _on_face(piece, f, t)]
    pts = np.vstack(face)
    assert fits_page(pts * top * 0.999, A4_USABLE) and not fits_page(pts * top * 1.01, A4_USABLE)
    with pytest.raises(UnfoldError, match="scale"):
        split_to_fit(piece, -1.0, A4_USABLE)


def _on_face(piece, f: int, tab) -> bool:
    """Whether a tab's base is a side of face f in 2D."""
    tri = np.asarray(piece.faces_2d)[f]
    base = np.asarray(tab.polygon)[:2]
    return any(min(np.linalg.norm(base - tri[[k, NXT[k]]]), np.linalg.norm(base - tri[[NXT[k], k]])) < 1e-6
               for k in range(3))


def test_fit_scale_is_exact_against_a_fine_sweep():
    """The enumerated candidates find the true best rotation: never below a dense sweep, and a sweep
    around the answer finds nothing better."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        pts = rng.normal(size=(12, 2)) * rng.uniform(0.2, 3.0, size=2)
        w, h = rng.uniform(0.5, 3.0, size=2)
        best, angle = fit_scale(pts, (w, h))
        sweep = np.radians(np.arange(0.0, 180.0, 0.01))
        c, s = np.cos(sweep), np.sin(sweep)
        x, y = pts[:, :1] * c - pts[:, 1:] * s, pts[:, :1] * s + pts[:, 1:] * c
        fit = np.minimum(w / np.ptp(x, axis=0), h / np.ptp(y, axis=0))
        assert best >= fit.max() - 1e-12
        local = angle + np.radians(np.linspace(-0.5, 0.5, 2001))
        c, s = np.cos(local), np.sin(local)
        x, y = pts[:, :1] * c - pts[:, 1:] * s, pts[:, :1] * s + pts[:, 1:] * c
        assert np.minimum(w / np.ptp(x, axis=0), h / np.ptp(y, axis=0)).max() <= best + 1e-9
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert fits_page(square, (1.0, 1.0)) and not fits_page(square * 1.001, (1.0, 1.0))
    assert fits_page(np.array([[0, 0], [1.3, 0]]), (1.0, 1.0))  # a segment fits along the diagonal
    assert not fits_page(np.array([[0, 0], [1.5, 0]]), (1.0, 1.0))


def test_patches_of_an_already_split_piece_are_split_and_renumbered():
    """With no search budget the unfolder splits the initial tree into overlap-free patches; at a size
    where some of them do not fit the page they are split further, named <name>.1 .. <name>.m again,
    with cut numbers unique over the whole piece."""
    v, f = read_off(DATA / "tiger-112.off")
    group = unfold(v, f, "tiger", seed=0, workers=1, max_iterations=0).pieces
    assert len(group) >= 2
    scale = 1.3 * min(fit_scale(piece_points(p), A4_USABLE)[0] for p in group)  # the largest do not fit
    out = split_group_to_fit(group, scale, A4_USABLE)
    assert len(out) > len(group)
    assert [p.name for p in out] == [f"tiger.{k}" for k in range(1, len(out) + 1)]
    assert all(fits_page(piece_points(p) * scale, A4_USABLE) for p in out)
    assert check_split(out) == [] and check_net(Net([], out)) == []
    got = sorted(map(tuple, np.concatenate([p.faces_3d for p in out]).tolist()))
    assert got == sorted(map(tuple, f.tolist()))


@pytest.mark.slow
def test_near_the_face_limit_every_patch_still_fits(pieces):
    """At 90 % of the largest scale a face fits, patches hold a few faces each and still pass."""
    piece = pieces["tiger-112"]
    with pytest.raises(FaceTooBigError) as err:
        split_to_fit(piece, 100.0, A4_USABLE)
    scale = 0.9 * err.value.max_scale
    out = split_to_fit(piece, scale, A4_USABLE)
    verify_split(piece, out, scale)
    assert len(out) >= 20


def test_split_patches_lay_out_on_a4_and_pass_the_checker(pieces):
    """The page layout finds a rotation for every patch (they fit with SLACK_MM to spare) and the laid-out
    net passes the checker, pages included."""
    from nestcraft.tasks.print.layout import layout

    piece = pieces["tiger-112"]
    scale = 2.0 * single_fit(piece)
    out = split_to_fit(piece, scale, A4_USABLE)
    net = layout(out, "A4", size_mm=scale, model_extent=1.0)
    assert len(net.pages) >= len(out) // 2 and check_net(net) == []
