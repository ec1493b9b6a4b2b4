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
