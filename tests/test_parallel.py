"""Parallel steps: a build with worker processes gives the same files as a serial one, byte for byte."""

from __future__ import annotations

import logging

import pytest

from nestcraft import workers
from nestcraft.caching import _named
from nestcraft.errors import BudgetError
from nestcraft.flows.build import build_model
from nestcraft.tasks.cut import level_cut
from nestcraft.tasks.unfold.unfolder import unfold_papermesh

from .test_build_flow import write_model

pytestmark = pytest.mark.slow  # catalog builds: minutes each (infra/test.sh --fast skips them)


@pytest.fixture(scope="module")
def builds(tmp_path_factory, prefect_harness):
    root = tmp_path_factory.mktemp("parallel")
    entry = write_model(root / "catalog")
    calls: list[str] = []
    real_call = workers.StepPool.call

    def counted(self, fn, kwargs, **options):
        calls.append(fn.__name__)
        return real_call(self, fn, kwargs, **options)

    def submitted(fn, kwargs):  # the cut step's planes, sent from the build's process
        calls.append(fn.__name__)
        return workers.submit(fn, kwargs)

    workers.StepPool.call = counted
    level_cut.submit = submitted
    try:
        serial = build_model(str(entry), str(root / "serial"), str(root / "serial.zarr"), workers=1)
        serial_calls = list(calls)
        parallel = build_model(str(entry), str(root / "parallel"), str(root / "parallel.zarr"), workers=2)
    finally:
        workers.StepPool.call = real_call
        level_cut.submit = workers.submit
    return root, serial, parallel, serial_calls, calls[len(serial_calls):]


def test_parallel_and_serial_builds_give_byte_identical_files(builds):
    root, serial, parallel, _, _ = builds
    assert not any(r.cached for r in serial.records) and not any(r.cached for r in parallel.records)
    pdf = next(r.result for r in serial.records if r.step == "pdf")
    assert pdf["guide_pages"] >= 2  # the assembly guide's renders are in the compared PDF
    for name in ("nested.pdf", "nested.net.json", "pieces/skin-top.ply", "pieces/skin-bottom.ply",
                 "pieces/core.ply", "papermeshes/skin.ply", "papermeshes/core.ply",
                 "svg/sheet-1.svg"):  # the SVG drawn in a worker beside the PDF
        assert (root / "serial" / name).read_bytes() == (root / "parallel" / name).read_bytes(), name
    assert [(r.step, r.label) for r in serial.records] == [(r.step, r.label) for r in parallel.records]
    assert [r.result.get("ref") for r in serial.records] == [r.result.get("ref") for r in parallel.records]


def test_one_worker_runs_in_process_and_two_run_every_step_in_workers(builds):
    """Every step's body runs in a worker, but the cut's, which sends each plane it tries (its cut and each
    stability pose) to one."""
    root, serial, parallel, serial_calls, parallel_calls = builds
    assert serial_calls == []
    steps = [r.step for r in parallel.records]
    plane_jobs = ("cut_plane", "check_pose")  # the cut step's planes and their stability poses
    assert sorted(c for c in parallel_calls if c not in plane_jobs) == sorted(_fn_name(s) for s in steps if s != "cut")
    tried = sum(sum(a["cut_s"] > 0 for a in r.result["attempts"]) for r in parallel.records if r.step == "cut")
    assert steps.count("cut") >= 1 and parallel_calls.count("cut_plane") >= tried
    tested = sum(sum(a["reason"] == "ok" or a["reason"].startswith("unstable") for a in r.result["attempts"])
                 for r in parallel.records if r.step == "cut")
    assert tested >= 1 and parallel_calls.count("check_pose") >= tested  # each tested plane's poses: own jobs


def _fn_name(step: str) -> str:
    return {"load": "load_structure", "hierarchy": "detect_hierarchy", "approximate": "approximate_group",
            "fit": "fit_nesting", "viewpoint": "rank_level_views", "cut": "cut_level_step",
            "unfold": "unfold_papermesh", "layout": "layout_pieces", "plan": "plan_sheets", "pdf": "print_pdf"}[step]


def test_task_runs_are_named_after_their_item():
    assert _named(unfold_papermesh, "head/top").task_run_name == "unfold[head/top]"


def _fails(problem: str) -> dict:
    raise BudgetError(problem, "group 'brain'", outer_cut=True)


def _logs(name: str) -> dict:
    from prefect import get_run_logger

    get_run_logger().warning("%s: %d faces", name, 12)
    return {"name": name}


def test_workers_send_back_log_lines_and_domain_errors(caplog):
    with workers.step_workers(2) as pool:
        with caplog.at_level(logging.WARNING, logger="nestcraft"):
            result, seconds = pool.call(_logs, {"name": "lens"})
        assert result == {"name": "lens"} and seconds >= 0
        assert "lens: 12 faces" in caplog.text
        with pytest.raises(BudgetError) as err:
            pool.call(_fails, {"problem": "no cut"})
    assert err.value.problem == "no cut" and err.value.source == "group 'brain'" and err.value.outer_cut
