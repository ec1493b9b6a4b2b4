"""Source URIs stay inside their package's or catalog's folder: `..`, absolute paths, symlinks pointing out and
percent escapes are refused with one line naming the entry field and the URI, for every scheme."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import pytest
from typer.testing import CliRunner

from nestcraft import sources
from nestcraft.catalog import load_entry
from nestcraft.cli import app
from nestcraft.errors import CatalogError, InputError
from nestcraft.sources import resolve_source, resolve_sources

ENTRY = """
name: probe
title: Probe
provenance: synthetic
licence: CC0
options: {{faces: 60, size_mm: 80}}
structures:
  - {{name: skin, source: {{mesh: "{spec}"}}, colour: "#aabbcc"}}
"""


@pytest.fixture
def layout(tmp_path, monkeypatch):
    """A fake Debian data package `fake-data` at `pkg/`, a catalog folder beside it, and a secret outside both."""
    pkg, catalog, outside = tmp_path / "pkg", tmp_path / "catalog", tmp_path / "elsewhere"
    for d in (pkg / "sub", catalog / "sub", outside):
        d.mkdir(parents=True)
    for d in (pkg, catalog, outside):
        (d / "ball.off").write_text("OFF\n0 0 0\n")
    (pkg / "sub" / "ok.off").write_text("OFF\n0 0 0\n")
    (pkg / "out.off").symlink_to(outside / "ball.off")
    (pkg / "sub" / "outdir").symlink_to(outside, target_is_directory=True)
    (pkg / "in.off").symlink_to(pkg / "sub" / "ok.off")  # a symlink that stays inside is fine
    (catalog / "out.off").symlink_to(outside / "ball.off")
    (catalog / "outdir").symlink_to(outside, target_is_directory=True)
    monkeypatch.setitem(sources.DEBIAN_ROOTS, "fake-data", (str(pkg),))
    return pkg, catalog, outside


def test_paths_inside_their_folder_resolve(layout):
    pkg, catalog, _ = layout
    assert resolve_source("deb:fake-data/sub/ok.off", catalog, "e") == pkg / "sub" / "ok.off"
    assert resolve_source("deb:fake-data/in.off", catalog, "e").resolve() == (pkg / "sub" / "ok.off").resolve()
    assert resolve_source("sub/../ball.off", catalog, "e") == (catalog / "ball.off").resolve()
    # a literal folder named `%2e%2e` inside the catalog is just a folder: nothing is URL-decoded
    (catalog / "%2e%2e").mkdir()
    (catalog / "%2e%2e" / "ball.off").write_text("OFF\n0 0 0\n")
    assert resolve_source("%2e%2e/ball.off", catalog, "e") == (catalog / "%2e%2e" / "ball.off").resolve()


@pytest.mark.parametrize("spec, expected", [
    ("deb:fake-data/../elsewhere/ball.off", "'..' segment"),
    ("deb:fake-data/sub/../../elsewhere/ball.off", "'..' segment"),
    ("deb:fake-data/./ball.off", "'.' or '..' segment"),
    ("deb:fake-data/sub//ok.off", "empty"),
    ("deb:fake-data//etc/passwd", "absolute path"),
    ("deb:fake-data/\\etc\\passwd", "absolute path"),
    ("deb:fake-data/%2e%2e/elsewhere/ball.off", "percent escape"),
    ("deb:fake-data/%2E%2E%2Felsewhere/ball.off", "percent escape"),
    ("deb:fake-data/out.off", "outside the Debian package folder"),
    ("deb:fake-data/sub/outdir/ball.off", "outside the Debian package folder"),
    ("deb:fake-data", "must be deb:<package>/<path"),
    ("deb:/etc/passwd", "must be deb:<package>/<path"),
    ("pypi:mne/../../../bin/mne", "'..' segment"),
    ("pypi:mne//etc/passwd", "absolute path"),
    ("pypi:mne/mne/%2e%2e/x.py", "percent escape"),
    ("../elsewhere/ball.off", "escapes the catalog folder"),
    ("sub/../../elsewhere/ball.off", "escapes the catalog folder"),
    ("out.off", "escapes the catalog folder"),
    ("outdir/ball.off", "escapes the catalog folder"),
    ("/etc/passwd", "must be relative"),
    ("file:///etc/passwd", "must be relative"),
    ("file:../elsewhere/ball.off", "must be relative"),
    ("sub/\x00/ball.off", "NUL"),
])
def test_escapes_are_refused_naming_the_uri(layout, spec, expected):
    _, catalog, _ = layout
    with pytest.raises(CatalogError) as info:
        resolve_source(spec, catalog, "probe: structures.skin.source.mesh")
    message = str(info.value)
    assert expected in message and "probe: structures.skin.source.mesh" in message
    assert "\n" not in message
    if "\x00" not in spec:
        assert repr(spec) in message or spec in message


def test_the_installed_record_entry_outside_the_package_is_refused():
    """mne's RECORD lists `../../../bin/mne` (its console script): a real file, outside site-packages."""
    files = [str(f) for f in importlib.metadata.distribution("mne").files or []]
    assert "../../../bin/mne" in files
    with pytest.raises(CatalogError, match=r"'\.\.' segment"):
        resolve_source("pypi:mne/../../../bin/mne", Path("."), "e")
    assert resolve_source("pypi:mne/mne/data/fsaverage/fsaverage-trans.fif", Path("."), "e").is_file()


def test_pypi_symlink_out_of_the_package_folder_is_refused(tmp_path, monkeypatch):
    site, outside = tmp_path / "site", tmp_path / "elsewhere"
    (site / "toy").mkdir(parents=True)
    outside.mkdir()
    (outside / "secret.txt").write_text("x")
    (site / "toy" / "data.txt").symlink_to(outside / "secret.txt")
    (site / "toy" / "own.txt").write_text("y")

    class Dist:
        files = [importlib.metadata.PackagePath(p) for p in ("toy/data.txt", "toy/own.txt")]

        def locate_file(self, path):
            return site / path

    for f in Dist.files:
        f.dist = Dist()
    monkeypatch.setattr(importlib.metadata, "distribution", lambda name: Dist())
    assert resolve_source("pypi:toy/toy/own.txt", tmp_path, "e") == site / "toy" / "own.txt"
    with pytest.raises(CatalogError, match="outside the folder"):
        resolve_source("pypi:toy/toy/data.txt", tmp_path, "e")


def test_missing_files_are_input_errors(layout):
    _, catalog, _ = layout
    with pytest.raises(InputError, match="file not found"):
        resolve_source("deb:fake-data/sub/none.off", catalog, "e")
    with pytest.raises(InputError, match="not installed"):
        resolve_source("pypi:no-such-dist-xyz/a/b.txt", catalog, "e")


def test_entry_errors_name_the_field(layout):
    _, catalog, _ = layout
    path = catalog / "probe.yaml"
    path.write_text(ENTRY.format(spec="deb:fake-data/../elsewhere/ball.off"))
    with pytest.raises(CatalogError) as info:
        resolve_sources(load_entry(path), catalog)
    assert "probe: structures.skin.source.mesh" in str(info.value)
    assert "deb:fake-data/../elsewhere/ball.off" in str(info.value)


@pytest.mark.parametrize("spec", ["deb:mricron-data/../../../{outside}/ball.off", "{outside}/ball.off",
                                  "deb:fake-data/out.off", "out.off"])
def test_cli_exits_2_with_one_line(layout, spec):
    _, catalog, outside = layout
    spec = spec.format(outside=str(outside).lstrip("/"))
    if spec.startswith(str(outside).lstrip("/")):
        spec = "/" + spec
    (catalog / "probe.yaml").write_text(ENTRY.format(spec=spec))
    result = CliRunner().invoke(app, ["catalog", "validate", str(catalog)])
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "structures.skin.source.mesh" in lines[0]
