"""The dashboard: a build's flow run is named after its entry and carries its artifacts (summary, tables,
previews, links); a failed build's summary is the one-line reason; every build writes build.log."""

from __future__ import annotations

import json
import logging

import pytest

from nestcraft.flows.build import build_model
from nestcraft.reports import _WarningLog, artifact_key

from .test_build_flow import write_model


def _run_and_artifacts(state):
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterId

    run_id = state.state_details.flow_run_id
    with get_client(sync_client=True) as client:
        run = client.read_flow_run(run_id)
        arts = client.read_artifacts(flow_run_filter=FlowRunFilter(id=FlowRunFilterId(any_=[run_id])))
    return run, {a.key: a for a in arts}


@pytest.fixture(scope="module")
def built(tmp_path_factory, prefect_harness):
    root = tmp_path_factory.mktemp("dashboard")
    entry = write_model(root / "catalog")
    state = build_model(str(entry), str(root / "out"), str(root / "store.zarr"), workers=1, return_state=True)
    assert state.is_completed(), state.message
    return root, state.result(), *_run_and_artifacts(state)


@pytest.mark.slow
def test_the_run_is_named_after_the_entry(built):
    _, _, run, _ = built
    assert run.name.startswith("nested @ 20"), run.name


@pytest.mark.slow
def test_the_summary_names_every_step_and_piece_with_table_2(built):
    root, result, _, arts = built
    assert {"nested-summary", "nested-table-2", "nested-steps", "nested-pieces", "nested-pdf", "nested-svg",
            "nested-net", "nested-preview", "nested-preview-cutaway", "nested-open-skin"} <= set(arts)
    md = arts["nested-summary"].data
    assert arts["nested-summary"].type == "markdown"
    for step in ("load", "hierarchy", "approximate", "fit", "viewpoint", "cut", "unfold", "layout", "pdf"):
        assert f"| {step} |" in md, step
    for piece in ("skin/top", "skin/bottom", "core"):
        assert f"| {piece} |" in md, piece
    row = json.loads(arts["nested-table-2"].data)[0]
    assert row["model"] == "nested" and row["pieces"] == 3 and row["patches"] == 3
    assert row["faces per level"] == ", ".join(f"{g} {v['faces']}" for g, v in result.groups.items())
    assert row["sheets"] == len(list((root / "out" / "svg").glob("sheet-*.svg"))) >= 1
    assert row["cut s"] > 0 and row["stability s"] > 0 and row["unfold s"] > 0  # a cold build: all ran
    assert "largest move mm" in md and "| skin | #" in md  # the stability figures of the cut level
    assert md.count("](data:image/png;base64,") == len([p for p in arts if p.startswith("nested-preview")
                                                        or p.startswith("nested-open")])
    steps = json.loads(arts["nested-steps"].data)
    assert [(s["step"], s["item"]) for s in steps] == [(r.step, r.label) for r in result.records]


@pytest.mark.slow
def test_previews_are_embedded_images_and_outputs_file_urls(built):
    """A preview is published as the picture itself (a data URI: a browser on the dashboard never loads file://
    images), its description naming the file; the PDF and net are links to the files."""
    import base64
    import io

    from PIL import Image

    root, _, _, arts = built
    out = (root / "out").resolve()
    art = arts["nested-preview"]
    assert art.type == "image" and art.data.startswith("data:image/png;base64,")
    with Image.open(io.BytesIO(base64.b64decode(art.data.split(",", 1)[1]))) as shown, \
            Image.open(out / "preview.png") as saved:
        assert max(shown.size) == min(800, max(saved.size))
        assert abs(shown.size[0] / shown.size[1] - saved.size[0] / saved.size[1]) < 0.02
    assert (out / "preview.png").as_uri() in art.description
    assert (out / "nested.pdf").as_uri() in arts["nested-pdf"].data
    assert (out / "nested.net.json").as_uri() in arts["nested-net"].data


@pytest.mark.slow
def test_build_log_has_one_line_per_step(built):
    root, result, run, _ = built
    log = (root / "out" / "build.log").read_text().splitlines()
    assert run.name in log[0]
    assert len(log) == len(result.records) + 2  # header, steps, totals (no warnings in this build)
    for line, r in zip(log[1:], result.records, strict=False):
        assert line.startswith(f"{r.step}[{r.label}] ") and line.split()[-3] == "ran", line
    assert log[-1].startswith(f"{len(result.records)} steps, {len(result.records)} ran, 0 cached")


@pytest.mark.slow
def test_a_failed_build_shows_the_one_line_reason(built, tmp_path):
    root, _, _, _ = built
    entry = write_model(tmp_path / "catalog", data_from=root / "catalog")
    (tmp_path / "catalog" / "skin.stl").write_bytes((tmp_path / "catalog" / "skin.stl").read_bytes()[:200])
    state = build_model(str(entry), str(tmp_path / "out"), str(tmp_path / "store.zarr"), workers=1,
                        return_state=True)
    assert state.is_failed()
    run, arts = _run_and_artifacts(state)
    assert run.name.startswith("nested @ ")
    md = arts["nested-summary"].data
    reason = md.split("**")[1]
    assert "skin.stl" in reason and "\n" not in reason and "Traceback" not in md
    assert reason in (tmp_path / "out" / "build.log").read_text()


def test_warnings_are_collected_per_flow_run():
    handler = _WarningLog()
    for run, level, msg in (("a", logging.WARNING, "thin rim"), ("b", logging.WARNING, "other run"),
                            ("a", logging.INFO, "not a warning"), ("a", logging.ERROR, "the failure"),
                            (None, logging.WARNING, "no run")):
        rec = logging.LogRecord("prefect.task_runs", level, __file__, 1, msg, None, None)
        if run:
            rec.flow_run_id, rec.task_run_name = run, "cut[skin]"
        if level >= handler.level:
            handler.handle(rec)
    assert handler.pop("a") == ["warning: cut[skin]: thin rim"] and handler.pop("a") == []
    assert handler.pop("b") == ["warning: cut[skin]: other run"]


def test_artifact_keys_are_valid():
    assert artifact_key("Colin27") == "colin27"
    assert artifact_key("plant_cell", "open-Cyto plasm") == "plant-cell-open-cyto-plasm"


def test_table_2_counts_stability_only_for_cuts_that_ran():
    """A cut served from the cache spent none of the stability seconds its level records (they were measured when
    it ran): Table 2 gave a negative cut time for a warm build before."""
    from types import SimpleNamespace

    from nestcraft.reports import table2_row
    from nestcraft.results import StepRecord

    levels = {"brain": {"stability_s": 3.14, "faces": 150}, "head": {"stability_s": 2.0, "faces": 150}}

    def row(cached_brain: bool, cached_head: bool) -> dict:
        records = [StepRecord("cut", "brain", cached_brain, 0.19 if cached_brain else 5.0),
                   StepRecord("cut", "head", cached_head, 0.1 if cached_head else 4.0)]
        result = SimpleNamespace(entry="m", records=records, levels=levels, groups=levels, seconds=9.0, pieces={},
                                 files=[], pages=2)
        return table2_row(result)

    warm = row(True, True)
    assert warm["cut s"] == 0.29 and warm["stability s"] == 0
    cold = row(False, False)
    assert cold["cut s"] == round(9.0 - 5.14, 2) and cold["stability s"] == 5.14
    mixed = row(True, False)
    assert mixed["cut s"] == round(0.19 + 4.0 - 2.0, 2) and mixed["stability s"] == 2.0
