"""bench/before_after.py reads both commits' outputs: the old and new build summaries, the unfold table and
pytest's counts, and its table marks failures and missing commands (the figures themselves are not tested)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[1] / "bench/before_after.py"


@pytest.fixture(scope="module")
def ba():
    spec = importlib.util.spec_from_file_location("before_after", _PATH)
    module = importlib.util.module_from_spec(spec)
    sys.modules["before_after"] = module  # dataclasses look their module up by name
    spec.loader.exec_module(module)
    return module


def test_old_build_summary(ba) -> None:
    """68820fe's line: 'T s (P s pipeline, S s Prefect start-up)'."""
    line = ("12 steps, 12 ran, 0 cached; 137.9 s (112.9 s pipeline, 24.9 s Prefect start-up); 31 PDF pages at "
            "180 mm; outputs in build/colin27/")
    assert ba.parse_build(line) == {"reported_wall": 137.9, "pipeline": 112.9, "startup": 24.9, "pdf_pages": 31}


def test_new_build_summary(ba) -> None:
    """main's line: the stopwatch split, also for a build reused whole."""
    line = ("12 steps, the last build reused whole (entry, sources, code and outputs unchanged; Prefect not "
            "started); 2.4 s wall: 1.9 s imports, 0.0 s start-up, 0.3 s pipeline, 0.2 s finishing; 31 PDF pages at "
            "180 mm (9 sheets, 22 patches, 61 % of the printable area used); outputs in build/colin27/")
    assert ba.parse_build(line) == {"reported_wall": 2.4, "imports": 1.9, "startup": 0.0, "pipeline": 0.3,
                                    "finishing": 0.2, "pdf_pages": 31}
    assert ba.parse_build("no summary: Traceback ...") == {}


def test_unfold_table(ba) -> None:
    out = """[5/5] pdf: 1 item, 1 ran, 0 cached, 0.5 s
octa-008.off -> /tmp/o.pdf
┏━━━━━━━┳━━━━━━━━━━━┳━━━━━━━━━┳━━━━━━━┳━━━━━━━━━━┳━━━━━━━━━━┳━━━━━━━━━┳━━━━━━━━━━━━━━┓
┃ faces ┃ cut edges ┃ patches ┃ pages ┃     size ┃ unfold s ┃ total s ┃ steps cached ┃
┡━━━━━━━╇━━━━━━━━━━━╇━━━━━━━━━╇━━━━━━━╇━━━━━━━━━━╇━━━━━━━━━━╇━━━━━━━━━╇━━━━━━━━━━━━━━┩
│     8 │         5 │       7 │     4 │ 103.1 mm │     0.03 │     2.2 │          0/4 │
└───────┴───────────┴─────────┴───────┴──────────┴──────────┴─────────┴──────────────┘
wrote /tmp/o.pdf"""
    assert ba.parse_unfold(out) == {"faces": 8, "cut_edges": 5, "patches": 7, "pages": 4, "size": 103.1,
                                    "unfold_s": 0.03, "total_s": 2.2}


def test_pytest_counts(ba) -> None:
    out = ("tests/test_x.py::test_y FAILED\n"
           "==== 2 failed, 410 passed, 2 skipped, 3 deselected in 1001.20s (0:16:41) ====")
    assert ba.parse_pytest(out) == {"failed": 2, "passed": 410, "skipped": 2, "deselected": 3, "pytest_s": 1001.2}
    assert ba.parse_pytest("ERROR: usage: pytest [options]\n") == {}


def test_table_marks_failures_and_missing(ba) -> None:
    """A failed run is counted, not timed; a repo without the command says 'none'; the ratio is of medians."""
    run = ba.Run
    unfold = ba.Row("unfold", "wall", [run("before", 0, 40.0, 0, [1.0], [2.0], {"patches": 1}),
                                       run("before", 1, 30.0, 2, [1.0], [2.0], {"patches": 7}),
                                       run("after", 0, 4.0, 0, [2.0], [3.0], {"patches": 1}),
                                       run("after", 1, 6.0, 0, [2.0], [3.0], {"patches": 1})],
                    load0=[1.0, 1.0, 1.0], load1=[3.0, 2.0, 1.0])
    fast = ba.Row("fast loop", "suite", [run("after", 0, 170.0, 0, [1.0], [1.0], {"passed": 300})],
                  load0=[1.0], load1=[1.0], none=["before"])
    lines = ba.table([unfold, fast], ["before", "after"])
    assert lines[2] == "| unfold | 40.0 [1/2 failed: exit 2] [patches 1, 7] | 5.0 (4.0) | 8.0× | 1.00 → 3.00 |"
    assert lines[3] == "| fast loop | none | 170 s: 300 passed (exit 0) | - | 1.00 → 1.00 |"
