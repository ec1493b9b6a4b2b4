"""Cache keys: code versions cover every nestcraft module a step uses; file parameters count by content."""

from __future__ import annotations

from nestcraft.caching import _nestcraft_imports, code_version, step_key
from nestcraft.tasks.cut.level_cut import cut_level_step
from nestcraft.tasks.print.pdf import print_pdf


def test_code_version_covers_the_modules_a_step_imports():
    used = _nestcraft_imports("nestcraft.tasks.cut.level_cut")
    for module in ("nestcraft.tasks.cut.envelope", "nestcraft.tasks.cut.repair", "nestcraft.tasks.stability.assembly",
                   "nestcraft.tasks.stability.physics", "nestcraft.tolerances"):
        assert module in used  # a change to the geometry or the physics re-runs the cut step
    assert "nestcraft.tasks.unfold.unfolder" not in used and "nestcraft.tasks.print.pdf" not in used
    assert "nestcraft.tasks.stability.assembly" not in _nestcraft_imports("nestcraft.tasks.print.pdf")


def test_code_version_depends_on_the_version_and_the_code():
    a, b = code_version(cut_level_step.fn, "1"), code_version(cut_level_step.fn, "2")
    assert a != b and a.startswith("1:") and code_version(cut_level_step.fn, "1") == a
    assert code_version(print_pdf.fn, "1") != a


def test_file_parameters_count_by_content(tmp_path):
    one, two, other = tmp_path / "a.stl", tmp_path / "sub" / "b.stl", tmp_path / "c.stl"
    two.parent.mkdir()
    one.write_bytes(b"same bytes")
    two.write_bytes(b"same bytes")
    other.write_bytes(b"other bytes")
    key = lambda p: step_key("load", "1:x", {"path": str(p), "name": "skin"}, ("path",))  # noqa: E731
    assert key(one) == key(two) != key(other)
