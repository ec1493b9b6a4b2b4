"""Labels checked from the written PDF itself: no text box over another or over a line or tab outline, caps
at least 2 mm, every planned label where the plan put it; short piece codes; split pieces numbered on both
patches; the placement on its own (a crowded corner, a face too small)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from bench.unfold import DATA, read_off
from nestcraft.netcheck import check_net, split_groups
from nestcraft.tasks.print.codes import _with_index, level_codes, piece_codes
from nestcraft.tasks.print.free_space import SheetSpace
from nestcraft.tasks.print.labels import MIN_CAP_MM, Request, cap_mm, place
from nestcraft.tasks.print.layout import layout
from nestcraft.tasks.print.pdf import write_pdf
from nestcraft.tasks.print.sheet import mark_number, sheet_plan
from nestcraft.tasks.unfold.unfolder import unfold
from tests.label_checks import sheet_problems

TAKAHASHI = ("bunny-128", "tiger-112", "kitten-122", "moneybox-128")


@pytest.fixture(scope="module")
def unfolded() -> dict:
    out = {}
    for name in TAKAHASHI:
        v, f = read_off(DATA / f"{name}.off")
        out[name] = unfold(v, f, name, seed=0, workers=1).pieces
    return out


def test_takahashi_labels_from_the_pdf(unfolded, tmp_path):
    for name, pieces in unfolded.items():
        net = layout(pieces, "A4", size_mm=None, model_extent=175.0)
        plans = [sheet_plan(net, k) for k in range(len(net.pages))]
        assert all(p.small == p.unfit == 0 for p in plans), name
        write_pdf(net, tmp_path / f"{name}.pdf", name)
        problems, smallest, found = sheet_problems(tmp_path / f"{name}.pdf", plans)
        assert problems == [], (name, problems[:5])
        assert smallest >= MIN_CAP_MM - 1e-3, (name, smallest)
        assert found == sum(len(p.numbers) + len(p.names) for p in plans), name
        numbers = [lab for p in plans for lab in p.numbers]
        assert min(cap_mm(lab.size_pt) for lab in numbers) >= MIN_CAP_MM
        assert sum(" " in lab.text for lab in numbers) > len(numbers) / 2  # most carry the piece code


def test_split_pieces_number_both_sides(unfolded, tmp_path):
    net = layout(unfolded["bunny-128"], "A4", size_mm=160.0, model_extent=175.0)
    groups = [g for g in split_groups(net.pieces) if len(g) > 1]
    assert groups and check_net(net) == []
    plans = [sheet_plan(net, k) for k in range(len(net.pages))]
    bare = [lab.text.split(" ")[-1] for p in plans for lab in p.numbers]
    for group in groups:
        labels = {t.label for p in group for t in p.tabs}
        assert len(labels) == sum(len(p.tabs) for p in group)  # unique over the patches
        cut_in = [{tuple(sorted(e)) for e in p.cuts.tolist()} for p in group]
        between = {t.label for p in group for t in p.tabs if sum(tuple(sorted(t.edge)) in c for c in cut_in) == 2}
        assert between  # some cut edges run between patches
        for label in labels:  # once on the tab, once along the edge, whichever patches they are in
            assert bare.count(mark_number(label)) == 2, label
    codes = piece_codes(net.pieces)
    assert {codes[p.name].tag for p in groups[0]} == {f"B.{k}" for k in range(1, len(groups[0]) + 1)}
    write_pdf(net, tmp_path / "split.pdf", "split")
    problems, smallest, found = sheet_problems(tmp_path / "split.pdf", plans)
    assert problems == [] and found == sum(len(p.numbers) + len(p.names) for p in plans)
    small = sum(p.small + p.unfit for p in plans)
    assert small == 0 and smallest >= MIN_CAP_MM - 1e-3


def test_codes_short_unique_and_deterministic():
    from nestcraft.net import Piece

    names = ["head/top", "head/bottom", "brain/top", "brain/bottom", "thalamus", "striatum-left",
             "striatum-right", "hippocampus-left", "hippocampus-right"]
    pieces = [Piece(n, 0, np.zeros((3, 3)), np.zeros((1, 3), np.int64), np.zeros((1, 3, 2)), np.zeros((0, 2)))
              for n in names]
    codes = piece_codes(pieces)
    assert [codes[n].code for n in names] == ["H1", "H2", "B1", "B2", "T", "SL", "SR", "HL", "HR"]
    assert codes["head/bottom"].level == "head" and codes["thalamus"].piece == "thalamus"
    clash = level_codes(["head", "heart", "hand", "brain", "brainstem", "x-ray"])
    assert len(set(clash.values())) == 6 and clash["x-ray"] == "XR"
    assert (clash["head"], clash["heart"], clash["hand"], clash["brain"]) == ("HEAD", "HEAR", "HA", "BRAIN")
    assert clash == level_codes(["head", "heart", "hand", "brain", "brainstem", "x-ray"])
    numbered = ["cytoplasm/top", "cytoplasm/bottom", "chloroplast-1", "chloroplast-2", "chloroplast-12", "golgi"]
    got = piece_codes([Piece(n, 0, np.zeros((3, 3)), np.zeros((1, 3), np.int64), np.zeros((1, 3, 2)),
                             np.zeros((0, 2))) for n in numbered])
    printed = [got[n].code for n in numbered]  # numbers whole where letters clash: short codes
    assert len(set(printed)) == len(printed) and all(len(c) <= 4 for c in printed), printed
    assert printed == ["CY1", "CY2", "C1", "C2", "C12", "G"]
    assert level_codes(["a-2", "a-3"], {"a-2": 3}) == {"a-2": "A2", "a-3": "A3"}  # numbers only on a clash
    assert level_codes(["2-brain", "stem"]) == {"2-brain": "B", "stem": "S"}  # a leading number left out
    assert level_codes(["2-brain", "3-brain"]) == {"2-brain": "2B", "3-brain": "3B"}
    assert [_with_index("A2", k, 3) for k in (1, 2)] == ["A2-1", "A2-2"]  # never read as a level A21


def _req(tri: np.ndarray, k: int, texts, near=()) -> Request:
    p, q = tri[k], tri[(k + 1) % 3]
    d = q - p
    angle = float(np.degrees(np.arctan2(-d[1], d[0])))
    angle = angle - 180 if angle > 90 else angle + 180 if angle <= -90 else angle
    return Request(tuple(texts), (10.0, 7.8), (angle,), [tri, *near], 0.5 * (p + q), 0.5 * (p + q))


def test_two_numbers_at_one_corner_do_not_overlap():
    tri = np.array([[0.0, 0.0], [14.0, 0.0], [1.0, 9.0]])  # two cut edges meet at the sharp corner (14, 0)
    labels, small, unfit = place([_req(tri, 0, ("H1 88", "88")), _req(tri, 1, ("H1 89", "89"))])
    assert small == unfit == 0
    a, b = (shapely.Polygon(lab.corners()) for lab in labels)
    assert not a.intersects(b) and a.distance(b) >= 0.3
    room = shapely.Polygon(tri).buffer(-0.25)
    assert room.contains(a) and room.contains(b)


def test_a_face_too_small_sends_its_number_to_a_neighbour_with_a_leader():
    tiny = np.array([[0.0, 0.0], [4.0, 0.0], [2.0, 2.5]])
    big = np.array([[-1.0, 0.0], [-19.0, 0.0], [-10.0, 12.0]])  # a roomy face nearby
    (label,), small, unfit = place([_req(tiny, 0, ("H1 100", "100"), near=(big,))])
    assert small == unfit == 0 and label.text == "100" and cap_mm(label.size_pt) >= MIN_CAP_MM
    assert shapely.Polygon(big).buffer(-0.25).contains(shapely.Polygon(label.corners()))
    start, end = np.array(label.leader)
    assert np.allclose(end, [2.0, 0.0]) and not shapely.Polygon(label.corners()).intersects(
        shapely.LineString([start, end]))


def test_a_number_with_no_room_in_its_patch_goes_outside_next_to_its_edge():
    tiny = np.array([[0.0, 0.0], [4.0, 0.0], [2.0, 2.5]])  # too small for a 2 mm number, no neighbour face
    across = np.array([[-3.0, -1.2], [7.0, -1.2], [7.0, -12.0], [-3.0, -12.0]])  # another patch across edge 0
    space = SheetSpace([tiny, across], (-40.0, -40.0, 40.0, 40.0))
    req = _req(tiny, 0, ("H1 100", "100"))
    req.outside = (tiny[[0, 1]],)
    (label,), small, unfit = place([req], space=space)
    assert small == unfit == 0 and label.text == "100" and cap_mm(label.size_pt) >= MIN_CAP_MM
    box = shapely.Polygon(label.corners())
    for poly in (tiny, across):  # clear of both patches' outlines by the clearance
        assert box.distance(shapely.Polygon(poly)) >= 0.3 - 1e-9
    start, end = np.array(label.leader)
    assert end[1] == 0.0 and 1.2 - 1e-9 <= end[0] <= 2.8 + 1e-9  # it ends on the middle of the edge it names
    assert not box.intersects(shapely.LineString([start, end]))
    assert not shapely.LineString([start, end]).intersects(shapely.Polygon(across))  # and passes no patch
    without, small, unfit = place([req])  # no sheet space given: the last resorts, under the floor
    assert small + unfit == 1 and cap_mm(without[0].size_pt) < MIN_CAP_MM


def test_sheet_numbers_stay_in_the_printable_area(unfolded):
    net = layout(unfolded["kitten-122"], "A4", size_mm=None, model_extent=175.0)
    for k in range(len(net.pages)):
        x0, y0, x1, y1 = net.usable(k)
        for lab in sheet_plan(net, k).numbers:
            c = lab.corners()
            assert (c >= (x0, y0)).all() and (c <= (x1, y1)).all(), lab


def test_a_long_name_fits_a_thin_patch_away_from_its_faces_centres():
    from nestcraft.net import Piece
    from nestcraft.tasks.print.labels import ink_box
    from nestcraft.tasks.print.sheet import NAME_PT, name_label

    x0, y0, x1, y1 = ink_box("CHLOROPLASTXX", NAME_PT[-1], True)
    w, h = x1 - x0 + 6.0, y1 - y0 + 1.8  # room for the name at its smallest size, centred, and little more
    tris = np.array([[[0.0, 0.0], [w, 0.0], [w, h]], [[0.0, 0.0], [w, h], [0.0, h]]])
    piece = Piece("chloroplast-3", 0, np.zeros((4, 3)), np.array([[0, 1, 2], [0, 2, 3]]), tris, np.zeros((0, 2)))
    label, ok = name_label(piece, ("CHLOROPLASTXX chloroplast-3", "CHLOROPLASTXX"))
    assert ok and label.text == "CHLOROPLASTXX" and cap_mm(label.size_pt, bold=True) >= MIN_CAP_MM
    room = shapely.Polygon([(0, 0), (w, 0), (w, h), (0, h)]).buffer(-0.3, join_style="mitre")
    assert room.contains(shapely.Polygon(label.corners()))


def test_glyph_boxes_read_on_first_use_equal_the_whole_glyph_table():
    """The labels' font boxes are read glyph by glyph when first asked for (start-up): every one equals the box
    of the eagerly decompiled table, and an unknown glyph has none."""
    from fontTools.ttLib import TTFont

    from nestcraft.tasks.print import labels

    for bold in (False, True):
        font = TTFont(labels.BOLD_PATH if bold else labels.FONT_PATH)
        glyf = font["glyf"]
        lazy = labels._font(bold)[2]
        for name in font.getGlyphOrder():
            g = glyf[name]
            assert lazy.get(name) == ((g.xMin, g.yMin, g.xMax, g.yMax) if hasattr(g, "xMin") else None), name
        assert lazy.get("no-such-glyph") is None
        font.close()


def test_a_hemmed_in_number_is_placed_again_first():
    """Two tiny faces share one roomy neighbour; the first number takes it, so the second has nowhere legible.
    Placed again with the hemmed-in number first, both get a legible place (the first one a farther face)."""
    from nestcraft.tasks.print import labels

    t0 = np.array([[0.0, 0.0], [4.0, 0.0], [2.0, 2.5]])
    t1 = np.array([[10.0, 0.0], [14.0, 0.0], [12.0, 2.5]])
    shared = np.array([[3.0, -5.0], [10.0, -5.0], [10.0, -1.5], [3.0, -1.5]])  # room for one number only
    spare = np.array([[-20.0, 0.0], [-13.0, 0.0], [-13.0, 3.5], [-20.0, 3.5]])  # farther, for the first
    reqs = [_req(t0, 0, ("H1 100", "100"), near=(shared, spare)), _req(t1, 0, ("H1 101", "101"), near=(shared,))]
    (a, b), small, unfit = place(reqs)
    assert small == unfit == 0 and cap_mm(a.size_pt) >= MIN_CAP_MM and cap_mm(b.size_pt) >= MIN_CAP_MM
    assert shapely.Polygon(shared).contains(shapely.Polygon(b.corners()))
    assert shapely.Polygon(spare).contains(shapely.Polygon(a.corners()))
    assert not shapely.Polygon(a.corners()).intersects(shapely.Polygon(b.corners()))
    rounds = labels.PROMOTE_ROUNDS
    try:  # in one round only (request order) the second number finds no legible place
        labels.PROMOTE_ROUNDS = 0
        (_, b1), small, unfit = place(reqs)
    finally:
        labels.PROMOTE_ROUNDS = rounds
    assert small + unfit == 1 and cap_mm(b1.size_pt) < MIN_CAP_MM


def test_the_room_bound_never_skips_a_face_a_box_fits():
    """try_region skips a face when the box's half short side plus the clearance exceeds 2 * area / perimeter:
    on random triangles and boxes, wherever feasible_centres finds room, the bound allows it."""
    from nestcraft.tasks.print.labels import CLEAR_MM, feasible_centres, inradius_bound

    rng = np.random.default_rng(0)
    fits = 0
    for _ in range(3000):
        tri = rng.uniform(0.0, 12.0, (3, 2))
        a, b = sorted(rng.uniform(0.2, 3.0, 2))[::-1] if rng.random() < 0.8 else rng.uniform(0.2, 3.0, 2)
        if len(feasible_centres(tri, a, b, float(rng.uniform(-90, 90)), CLEAR_MM)):
            fits += 1
            assert min(a, b) + CLEAR_MM <= inradius_bound(tri) + 1e-9
    assert fits > 100  # the check saw many boxes that fit
    side = 10.0  # exact for a triangle: the incircle of an equilateral triangle
    tri = np.array([[0.0, 0.0], [side, 0.0], [side / 2, side * np.sqrt(3) / 2]])
    assert np.isclose(inradius_bound(tri), side / (2 * np.sqrt(3)))


def _count_calls(monkeypatch, cls, name: str) -> list[int]:
    """Count the calls of cls.name (a list of one count, read after the calls)."""
    count, real = [0], getattr(cls, name)

    def counted(*args, **kwargs):
        count[0] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(cls, name, counted)
    return count


def test_a_page_of_faces_far_too_small_stops_searching_after_hopeless_max(monkeypatch):
    """40 faces far too small for any number, each naming a side on the patch outline, with 80 as small faces
    near and no free sheet space: after HOPELESS_MAX numbers of a round searched the sheet space and farther
    faces in vain, the others do not (a bounded count of sheet-space searches and box tries); all are still
    reported unfit, and the roomy face's own number is legible and clear of every other label."""
    from nestcraft.tasks.print import labels
    from nestcraft.tasks.print.labels import Placer

    tris = [np.array([[1.5 * k, 0.0], [1.5 * k + 1.2, 0.0], [1.5 * k + 0.6, 1.0]]) for k in range(40)]
    fillers = [t - (0.0, 2.0) for t in tris] + [t - (0.0, 4.0) for t in tris]  # near faces, as small, no homes
    roomy = np.array([[0.0, 3.0], [20.0, 3.0], [10.0, 15.0]])
    reqs = []
    for k, tri in enumerate(tris):
        req = _req(tri, 0, (f"H1 {100 + k}", str(100 + k)), near=fillers)
        req.outside = (tri[[0, 1]],)
        reqs.append(req)
    reqs.append(_req(roomy, 0, ("H1 99", "99")))
    space = SheetSpace([*tris, *fillers, roomy], (-0.1, -0.1, 60.0, 1.1))  # a strip too thin for any number
    counts = {}
    for cap in (5, 10**6):
        monkeypatch.setattr(labels, "HOPELESS_MAX", cap)
        searches = _count_calls(monkeypatch, SheetSpace, "place")
        tries = _count_calls(monkeypatch, Placer, "try_region")
        out, small, unfit = place(reqs, space=space)
        monkeypatch.undo()
        counts[cap] = searches[0], tries[0]
        legible = [cap_mm(lab.size_pt) >= MIN_CAP_MM for lab in out]
        assert small + unfit == len(out) - sum(legible) == 40  # every number under the floor reported
        assert legible[-1] and out[-1].leader is None and shapely.Polygon(roomy).contains(
            shapely.Polygon(out[-1].corners()))
        boxes = [shapely.Polygon(lab.corners()) for lab in out]
        for i in np.flatnonzero(legible):  # a legible number is clear of every other label
            assert all(not boxes[i].intersects(boxes[j]) for j in range(len(out)) if j != i)
    rounds = 2  # the hemmed-in numbers placed again once: none found a place, so no third round
    assert counts[5][0] == rounds * 2 * 5  # the near and the farther sheet space, by HOPELESS_MAX numbers a round
    assert counts[10**6][0] == rounds * 2 * 40  # unbounded: by every number, every round
    assert counts[5][1] < counts[10**6][1] / 2  # and fewer faces tried: the near ones only


def test_the_legibility_note_counts_numbers_under_the_floor_and_a_size_that_lifts_them():
    """The PDF step's note: how many numbers are under 2 mm cap, and the least size (in 5 mm steps) at which the
    smallest of them, scaled with the model, reaches the floor; none when all are legible."""
    from types import SimpleNamespace

    from nestcraft.tasks.print.labels import Label, legibility_note

    legible = [Label("12", 0.0, 0.0, 0.0, 10.0), Label("13", 5.0, 0.0, 0.0, 7.8)]
    assert legibility_note([SimpleNamespace(numbers=legible, unfit=0)], 65.0) is None
    tiny = [Label("14", 0.0, 5.0, 0.0, 5.0), Label("15", 5.0, 5.0, 0.0, 4.0)]
    plans = [SimpleNamespace(numbers=legible, unfit=0), SimpleNamespace(numbers=tiny, unfit=1)]
    note = legibility_note(plans, 65.0)
    least = float(note.split("--size-mm ")[1].split()[0])
    smallest = cap_mm(4.0)
    assert note.startswith("2 of 4 edge numbers are under 2 mm cap height at 65 mm") and "1 found no" in note
    assert least % 5 == 0 and smallest * least / 65.0 >= MIN_CAP_MM > smallest * (least - 5.0) / 65.0
    assert "--size-mm" not in legibility_note(plans, None)
