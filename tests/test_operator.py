"""Operator errors: a missing folder, store or entry name prints one line naming it and exits 2, no traceback;
read commands never create a store; an up-to-date entry asked into a new output folder still gets its files."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from nestcraft import __version__
from nestcraft.cli import app

from .test_build_flow import write_model


def _cli(args: list[str], **env):
    return CliRunner().invoke(app, args, env=env or None)


def _one_error_line(res, *words: str) -> None:
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), res.output
    assert "Traceback" not in res.output
    for w in words:
        assert w in lines[0], (w, lines[0])


def test_version():
    res = _cli(["--version"])
    assert res.exit_code == 0 and res.output.strip() == f"nestcraft {__version__}"


@pytest.mark.parametrize("command", [["store", "ls"], ["store", "gc"], ["store", "gc", "--dry-run"],
                                     ["store", "verify"]])
def test_read_commands_on_a_missing_store_exit_2_and_create_nothing(tmp_path, command):
    missing = tmp_path / "no" / "store.zarr"
    _one_error_line(_cli([*command, "--store", str(missing)]), str(missing), "store not found")
    assert not (tmp_path / "no").exists()
    default = tmp_path / "default.zarr"  # the same through $NESTCRAFT_STORE
    _one_error_line(_cli(command, NESTCRAFT_STORE=str(default)), str(default), "store not found")
    assert not default.exists()


@pytest.mark.parametrize("command", [["catalog", "validate"], ["catalog", "build"]])
def test_a_missing_catalog_folder_exits_2(tmp_path, command):
    missing = tmp_path / "nowhere"
    _one_error_line(_cli([*command, str(missing)]), str(missing), "catalog folder not found")
    empty = tmp_path / "empty"
    empty.mkdir()
    _one_error_line(_cli([*command, str(empty)]), str(empty), "no catalog entries")
    a_file = tmp_path / "file.yaml"
    a_file.write_text("name: x\n")
    _one_error_line(_cli([*command, str(a_file)]), str(a_file), "not a folder")


def test_an_unknown_entry_name_exits_2_naming_it_and_the_entries(tmp_path):
    write_model(tmp_path / "catalog")
    store = tmp_path / "store.zarr"
    res = _cli(["catalog", "build", str(tmp_path / "catalog"), "--only", "nested", "--only", "nosuch",
                "--store", str(store), "--out", str(tmp_path / "build")])
    _one_error_line(res, "'nosuch'", "entries: nested")
    assert not store.exists() and not (tmp_path / "build").exists()  # refused before anything was built


def test_the_catalog_flow_refuses_unknown_names_too(tmp_path):
    from nestcraft.errors import NestcraftError
    from nestcraft.flows.catalog import catalog_entries

    write_model(tmp_path / "catalog")
    assert [p.name for p in catalog_entries(tmp_path / "catalog", ["nested"])] == ["nested.yaml"]
    with pytest.raises(NestcraftError, match="no entry named 'other'"):
        catalog_entries(tmp_path / "catalog", ["other"])


@pytest.mark.slow
def test_an_up_to_date_entry_built_into_a_new_out_gets_its_files(tmp_path, prefect_harness):
    from nestcraft.flows.catalog import build_catalog

    folder = tmp_path / "catalog"
    write_model(folder)
    store = str(tmp_path / "store.zarr")
    first = build_catalog(str(folder), str(tmp_path / "a"), store, workers=1)
    assert first[0]["ran"] > 0 and (tmp_path / "a" / "nested" / "nested.pdf").exists()
    assert build_catalog(str(folder), str(tmp_path / "a"), store, workers=1)[0]["out_dir"] == "(up to date)"
    moved = build_catalog(str(folder), str(tmp_path / "b"), store, workers=1)
    assert moved[0]["ran"] == 0 and moved[0]["steps"] == first[0]["steps"]  # every step from the cache
    for name in ("nested.pdf", "nested.net.json", "svg/sheet-1.svg"):
        assert (tmp_path / "b" / "nested" / name).read_bytes() == (tmp_path / "a" / "nested" / name).read_bytes()
    assert (tmp_path / "b" / "nested" / "preview.png").stat().st_size > 10_000
    assert build_catalog(str(folder), str(tmp_path / "b"), store, workers=1)[0]["out_dir"] == "(up to date)"


def test_step_counter_says_which_step_of_how_many():
    from nestcraft.progress import BUILD_STEPS, StepCounter

    lines: list[str] = []
    seen: list[tuple[int, int, int]] = []
    counter = StepCounter(BUILD_STEPS, on_update=lambda st: seen.append((st.index, st.started, st.done)),
                          on_step_done=lambda st: lines.append(st.line()))
    for label in ("skin", "core"):  # a mapped step: both start, then both end
        counter("start", "load", label)
    counter("done:ran", "load", "skin")
    counter("done:cached", "load", "core")
    counter("start", "pdf", "nested")  # steps a build does not need are passed over
    counter("done:ran", "pdf", "nested")
    assert lines[0].startswith("[1/12] load: 2 items, 1 ran, 1 cached, ") and len(lines) == 1
    counter.close()
    assert lines[1].startswith("[12/12] pdf: 1 item, 1 ran, 0 cached, ")
    assert seen[:4] == [(1, 1, 0), (1, 2, 0), (1, 2, 1), (1, 2, 2)]


def test_step_counter_ends_overlapping_steps_once_all_their_items_have():
    """The flow starts a step's items as soon as their inputs are there: the hierarchy beside the
    approximations, a level's cut while the next level's views are still ranked."""
    from nestcraft.progress import BUILD_STEPS, StepCounter

    lines: list[str] = []
    counter = StepCounter(BUILD_STEPS, on_step_done=lambda st: lines.append(st.line()))
    counter("start", "hierarchy", "all groups")
    for g in ("skin", "core"):
        counter("start", "approximate", g)
    counter("done:ran", "hierarchy", "all groups")
    assert [ln.split(":")[0] for ln in lines] == ["[2/12] hierarchy"]
    counter("done:ran", "approximate", "skin")
    counter("done:ran", "approximate", "core")
    for g in ("skin", "core"):
        counter("start", "viewpoint", g)
    counter("done:ran", "viewpoint", "skin")
    counter("start", "cut", "skin")  # the core's views still running
    counter("done:ran", "cut", "skin")
    assert [ln.split(":")[0] for ln in lines] == ["[2/12] hierarchy", "[3/12] approximate"]
    counter("done:cached", "viewpoint", "core")
    counter("start", "cut", "core")
    counter("done:ran", "cut", "core")
    assert lines[-1].startswith("[5/12] viewpoint: 2 items, 1 ran, 1 cached, ")
    counter.close()
    assert lines[-1].startswith("[6/12] cut: 2 items, 2 ran, 0 cached, ") and len(lines) == 4


@pytest.mark.slow
def test_cli_build_prints_one_line_per_step_and_writes_build_log(tmp_path, prefect_harness):
    entry = write_model(tmp_path / "catalog")
    out = tmp_path / "out"
    res = _cli(["build", str(entry), "--out", str(out), "--store", str(tmp_path / "store.zarr"), "-j", "1"])
    assert res.exit_code == 0, res.output
    steps = [ln for ln in res.output.splitlines() if ln.startswith("[")]
    assert [ln.split(":")[0] for ln in steps] == ["[1/12] load", "[2/12] hierarchy", "[3/12] approximate",
                                                  "[4/12] fit", "[5/12] viewpoint", "[6/12] cut", "[7/12] unfold",
                                                  "[8/12] layout", "[9/12] plan", "[12/12] pdf"]
    assert steps[6].startswith("[7/12] unfold: 3 items, 3 ran, 0 cached, ")
    log = (out / "build.log").read_text().splitlines()
    assert log[0].startswith("nestcraft ") and "nested @ " in log[0]
    assert sum(" ran " in ln for ln in log[1:-1]) == 14 and log[-1].startswith("14 steps, 14 ran, 0 cached")


def test_build_passes_paper_size_and_margin_overrides_to_the_flow(tmp_path, monkeypatch):
    """`build --paper --size-mm --margin-mm` validates them, then hands them to build_model as `overrides`."""
    import nestcraft.flows.build as build_flow
    from nestcraft.errors import NestcraftError

    calls: list[tuple[tuple, dict]] = []

    def fake_build(*args, **kwargs):
        calls.append((args, kwargs))
        raise NestcraftError("stopped before building", "fake")

    monkeypatch.setattr(build_flow, "build_model", fake_build)
    entry = write_model(tmp_path / "catalog")
    store = tmp_path / "store.zarr"
    base = ["build", str(entry), "--store", str(store), "-j", "1"]
    _one_error_line(_cli([*base, "--paper", "Letter", "--size-mm", "180", "--margin-mm", "8"]), "stopped before")
    assert calls[-1][1]["overrides"] == {"paper": "Letter", "size_mm": 180.0, "margin_mm": 8.0}
    _one_error_line(_cli(base), "stopped before")
    assert "overrides" not in calls[-1][1] or not calls[-1][1]["overrides"]  # no options: the entry's own
    n = len(calls)
    _one_error_line(_cli([*base, "--paper", "A5x"]), "--paper", "'A5x'")
    _one_error_line(_cli([*base, "--size-mm", "0"]), "--size-mm", "> 0")
    _one_error_line(_cli([*base, "--paper", "100x100", "--margin-mm", "60"]), "margin_mm", "leaves no room")
    assert len(calls) == n and not store.exists()  # refused before the flow: nothing started, nothing stored


@pytest.mark.parametrize("paper", ["A4", "A3", "Letter", "Legal", "Tabloid", "250x350"])
def test_unfold_accepts_every_paper(paper, tmp_path, monkeypatch):
    import nestcraft.flows.unfold as unfold_flow
    from nestcraft.errors import NestcraftError

    seen: list[str] = []

    def fake_unfold(mesh, out, faces, paper, *args, **kwargs):
        seen.append(paper)
        raise NestcraftError("stopped before unfolding", mesh)

    monkeypatch.setattr(unfold_flow, "unfold_direct", fake_unfold)
    mesh = tmp_path / "m.stl"
    mesh.write_text("solid m\nendsolid m\n")
    _one_error_line(_cli(["unfold", str(mesh), "-o", str(tmp_path / "m.pdf"), "--paper", paper]), "stopped before")
    assert seen == [paper]
