"""The assembly guide: build order from the nesting (given or read from bounding boxes), the opened level's
picture shows its child, patch joins of a split piece, the pages in the PDF (even count, deterministic)."""

from __future__ import annotations

import numpy as np
import pytest
from pypdf import PdfReader
from pypdf.generic import ContentStream

from nestcraft.netcheck import split_groups
from nestcraft.tasks.print.guide import guide_steps, level_tints, lid_and_base, one_mesh, render_opened, sections
from nestcraft.tasks.print.layout import layout
from nestcraft.tasks.print.pdf import write_pdf
from nestcraft.tasks.print.preview import render
from nestcraft.tasks.unfold.unfolder import unfold
from tests.pdf_pages import page_texts
from tests.test_netcheck import box_mesh


def _box(name: str, size, corner, n=(1, 1, 1)):
    v, f, _ = box_mesh(size, n)
    return unfold(v + np.asarray(corner, float), f, name, seed=0, workers=1).pieces


@pytest.fixture(scope="module")
def nested():
    """A 40 mm shell cut into top and bottom halves, a 10 mm core on the bottom (no surfaces touch: a tie in
    depth would be drawn in pyrender's scene order) and a 4 mm seed inside the core."""
    pieces = (_box("shell/top", (40, 40, 20), (0, 0, 20), (2, 2, 1)) + _box("shell/bottom", (40, 40, 20), (0, 0, 0),
                                                                           (2, 2, 1))
              + _box("core", (10, 10, 10), (15, 15, 21)) + _box("seed", (4, 4, 4), (18, 18, 24)))
    return layout(pieces, "A4", size_mm=80.0, model_extent=40.0)


def test_build_order_innermost_first(nested):
    steps = guide_steps(nested)
    assert [s.level for s in steps] == ["seed", "core", "shell"]
    assert [(s.parent, s.children) for s in steps] == [("core", []), ("shell", ["seed"]), (None, ["core"])]
    given = guide_steps(nested, {"shell": None, "core": "shell", "seed": "core"})
    assert [(s.level, s.parent, s.children) for s in given] == [(s.level, s.parent, s.children) for s in steps]
    flat = guide_steps(nested, {"shell": None, "core": "shell", "seed": "shell"})  # as the caller says
    assert [s.level for s in flat] == ["core", "seed", "shell"] and flat[-1].children == ["core", "seed"]
    assert [len(g) for _, g in sections(flat)] == [2, 1]  # the two leaves inside the shell make one section
    lid, base, d = lid_and_base(steps[-1].pieces)
    assert [p.name for p in base] == ["shell/bottom"] and [p.name for p in lid] == ["shell/top"]
    assert d[2] > 0.99  # the lid lifts along +z, away from the bottom


def test_opened_level_shows_its_child(nested):
    steps = guide_steps(nested)
    by_level = {s.level: s for s in steps}
    tints = level_tints(steps)
    img = render_opened(by_level["shell"], by_level, tints).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    assert tints["core"][1] == tints["core"][2] and tints["shell"][1] > tints["shell"][2] + 0.1
    core = (np.abs(g - b) <= 3) & (r - g > 12)  # the core's tint: red over equal green and blue
    shell = (g - b > 8) & (r > g)  # the shell's: warm, green over blue
    assert core.sum() > 200 and shell.sum() > 20 * core.sum()  # the core is seen inside the opened shell


def test_guide_pages_in_the_pdf(nested, tmp_path):
    info = write_pdf(nested, tmp_path / "g.pdf", "nested", guide=True)
    assert info.guide_pages >= 2 and info.guide_pages % 2 == 0
    assert info.pages == 2 + info.guide_pages + 2 * info.sheets
    text = page_texts(tmp_path / "g.pdf")
    guide = " ".join(text[2:2 + info.guide_pages])
    assert "Assembly guide" in guide
    assert guide.index("Step 1: seed (SE)") < guide.index("Step 2: core (C)") < guide.index("Step 3: shell (SH1/SH2)")
    assert "Put seed (SE) into C as in the picture." in " ".join(guide.split())
    assert "Put core (C) into SH2 as in the picture, then close it with SH1." in " ".join(guide.split())
    assert "sheet 1 front" in text[2 + info.guide_pages]
    write_pdf(nested, tmp_path / "again.pdf", "nested", guide=True)
    assert (tmp_path / "again.pdf").read_bytes() == (tmp_path / "g.pdf").read_bytes()
    reader = PdfReader(str(tmp_path / "g.pdf"))
    drawn = sum(op == b"Do" for page in reader.pages[2:2 + info.guide_pages]
                for _, op in ContentStream(page.get_contents(), reader).operations)
    assert drawn == 4 + 2  # a preview per piece, a picture per opened level (core and shell)


def test_split_piece_joins():
    pieces = _box("box", (40, 40, 40), (0, 0, 0), (2, 2, 2))
    net = layout(pieces, "A4", size_mm=230.0, model_extent=40.0)
    group = next(g for g in split_groups(net.pieces) if len(g) > 1)
    (step,) = guide_steps(net)
    (piece,) = step.pieces
    assert piece.code == "B" and len(piece.sheets) == len(group) and piece.joins
    tags = {f"B.{k}": p for k, p in enumerate(group, 1)}
    for a, b, nums in piece.joins:
        cuts_a = {tuple(sorted(e)) for e in tags[a].cuts.tolist()}
        cuts_b = {tuple(sorted(e)) for e in tags[b].cuts.tolist()}
        tabs = {t.label: tuple(sorted(t.edge)) for t in tags[a].tabs + tags[b].tabs}
        assert all(n in tabs and tabs[n] in cuts_a & cuts_b for n in nums), (a, b, nums)
    shared = set()
    for i, p in enumerate(group):
        for q in group[i + 1:]:
            shared |= {tuple(sorted(e)) for e in p.cuts.tolist()} & {tuple(sorted(e)) for e in q.cuts.tolist()}
    assert sum(len(nums) for *_, nums in piece.joins) == len(shared)  # every edge between patches, once


def test_a_depth_tie_goes_to_the_first_part_every_time():
    """Two coincident squares, red then blue: pyrender draws separate meshes in the order of a set of nodes (a
    tie then goes to either), one mesh in face order, so the red one wins every time, however objects lie in
    memory."""
    v = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    seen, junk = set(), []
    for k in range(6):
        junk.append([object() for _ in range(50 * k)])  # other addresses for the next objects
        img = render([one_mesh([(v, f, (1.0, 0.0, 0.0)), (v, f, (0.0, 0.0, 1.0))])], size=(64, 48))
        seen.add(img.tobytes())
        r, g, b = (int(c) for c in img[24, 32])
        assert r > 100 and g < 20 and b < 20, (r, g, b)
    assert len(seen) == 1
    mesh = one_mesh([(v, f, (1.0, 0.0, 0.0)), (v + 1.0, f, (0.0, 0.0, 1.0))])
    assert mesh.faces.tolist() == f.tolist() + (f + 4).tolist() and mesh.vertices.shape == (8, 3)
    assert mesh.face_colours.tolist() == [[255, 0, 0]] * 2 + [[0, 0, 255]] * 2
