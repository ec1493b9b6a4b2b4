"""Exports replace only files nestcraft wrote: `.nestcraft-outputs.json` lists them (name, sha256) per folder; a
re-export removes stale files listed there whose bytes are unchanged, never a user's file."""

from __future__ import annotations

import hashlib
import json

import numpy as np
from typer.testing import CliRunner

from nestcraft.cli import app
from nestcraft.store import Store
from nestcraft.tasks.print.export import (
    OUTPUTS_MANIFEST,
    export_papermeshes,
    export_previews,
    record_outputs,
    replace_outputs,
)

from .conftest import icosphere


def _listed(folder):
    return json.loads((folder / OUTPUTS_MANIFEST).read_text())["files"]


def test_only_listed_unchanged_files_are_removed(tmp_path):
    folder = tmp_path / "svg"
    folder.mkdir()
    for n in (1, 2, 3):
        (folder / f"sheet-{n}.svg").write_text(f"<svg>{n}</svg>")
    replace_outputs(folder, "sheet-*.svg", [folder / f"sheet-{n}.svg" for n in (1, 2, 3)])
    assert _listed(folder) == {f"sheet-{n}.svg": hashlib.sha256(f"<svg>{n}</svg>".encode()).hexdigest()
                               for n in (1, 2, 3)}
    (folder / "sheet-7.svg").write_text("<svg>the user's own</svg>")  # never written by nestcraft
    (folder / "sheet-3.svg").write_text("<svg>edited by the user</svg>")  # nestcraft's, since changed
    (folder / "notes.txt").write_text("mine")
    removed = replace_outputs(folder, "sheet-*.svg", [folder / "sheet-1.svg"])  # now one sheet only
    assert removed == [folder / "sheet-2.svg"]
    assert sorted(p.name for p in folder.iterdir()) == [OUTPUTS_MANIFEST, "notes.txt", "sheet-1.svg",
                                                        "sheet-3.svg", "sheet-7.svg"]
    assert list(_listed(folder)) == ["sheet-1.svg"]  # the edited sheet-3 is the user's from now on
    assert replace_outputs(folder, "sheet-*.svg", []) == [folder / "sheet-1.svg"]
    assert (folder / "sheet-7.svg").read_text() == "<svg>the user's own</svg>"


def test_a_folder_without_manifest_loses_nothing(tmp_path):
    """Outputs of a version before manifests (or anything else there) are not nestcraft's to delete."""
    (tmp_path / "sheet-2.svg").write_text("old")
    (tmp_path / "sheet-1.svg").write_text("new")
    assert replace_outputs(tmp_path, "sheet-*.svg", [tmp_path / "sheet-1.svg"]) == []
    assert (tmp_path / "sheet-2.svg").read_text() == "old"


def test_a_manifest_naming_paths_outside_the_folder_deletes_nothing(tmp_path):
    victim = tmp_path / "victim.ply"
    victim.write_bytes(b"x")
    folder = tmp_path / "out"
    folder.mkdir()
    digest = hashlib.sha256(b"x").hexdigest()
    (folder / OUTPUTS_MANIFEST).write_text(json.dumps({"files": {"../victim.ply": digest, "/etc/x.ply": digest}}))
    replace_outputs(folder, "*.ply", [])
    assert victim.read_bytes() == b"x"


def _mesh_store(tmp_path):
    store = Store(tmp_path / "s.zarr")
    refs = {}
    for name, (r, c) in {"outer": (3.0, (0, 0, 0)), "inner": (1.0, (0, 0, 0.2)), "old": (2.0, (0, 0, 0))}.items():
        v, f = icosphere(1, r, c)
        refs[name] = store.put_mesh("fitted", v, f, {"name": name})[0]
    v, f = icosphere(1, 3.0)
    top, bottom = v[:, 2] >= 0, v[:, 2] < 0
    src = np.where(top[f].all(axis=1), 0, -1)  # any per-face source: negative faces draw as caps
    refs["outer/top"] = store.put_mesh("cut", v, f, {"name": "top"}, source=src)[0]
    refs["outer/bottom"] = store.put_mesh("cut", v * [1, 1, 0.5], f, {"name": "bottom"}, source=-src - 1)[0]
    assert top.any() and bottom.any()
    return store, refs


def test_build_outputs_keep_the_users_files(tmp_path):
    """`build --out`: a user's papermeshes/mine.ply, pieces/mine.ply and open-myphoto.png survive re-exports;
    what an earlier export wrote and this one does not (a level renamed) goes."""
    store, refs = _mesh_store(tmp_path)
    out = tmp_path / "out"
    for sub in ("papermeshes", "pieces"):
        (out / sub).mkdir(parents=True)
        (out / sub / "mine.ply").write_bytes(b"ply\nmine")
    (out / "open-myphoto.png").write_bytes(b"\x89PNG mine")
    (out / "preview-mine.png").write_bytes(b"\x89PNG mine too")

    first = export_papermeshes(store, {"outer": refs["outer"], "old": refs["old"]}, 10.0, out)
    export_papermeshes(store, {"outer-top": refs["outer/top"], "old-top": refs["outer/top"]}, 10.0, out,
                       folder="pieces")
    fitted = {"outer": refs["outer"], "inner": refs["inner"]}
    args = dict(children={"outer": ["inner"], "old": []}, colours={"outer": "#e0b090", "inner": "#a04040",
                "old": "#4040a0"}, depth={"outer": 0, "inner": 1, "old": 0}, mm_per_unit=10.0, out_dir=out)
    pieces = {"top": refs["outer/top"], "bottom": refs["outer/bottom"]}
    export_previews(store, {**fitted, "old": refs["old"]}, {"outer": pieces, "old": pieces}, **args)
    assert (out / "papermeshes" / "old.ply").exists() and (out / "open-old.png").exists()
    assert first == [out / "papermeshes" / "outer.ply", out / "papermeshes" / "old.ply"]

    export_papermeshes(store, {"outer": refs["outer"]}, 10.0, out)
    export_papermeshes(store, {"outer-top": refs["outer/top"]}, 10.0, out, folder="pieces")
    export_previews(store, fitted, {"outer": pieces}, **args)

    assert sorted(p.name for p in (out / "papermeshes").iterdir()) == [OUTPUTS_MANIFEST, "mine.ply", "outer.ply"]
    assert sorted(p.name for p in (out / "pieces").iterdir()) == [OUTPUTS_MANIFEST, "mine.ply", "outer-top.ply"]
    for sub in ("papermeshes", "pieces"):
        assert (out / sub / "mine.ply").read_bytes() == b"ply\nmine"
    assert (out / "open-myphoto.png").read_bytes() == b"\x89PNG mine"
    assert (out / "preview-mine.png").read_bytes() == b"\x89PNG mine too"
    assert not (out / "open-old.png").exists() and (out / "open-outer.png").exists()
    assert set(_listed(out)) == {"preview.png", "preview-cutaway.png", "open-outer.png"}


def test_unfold_keeps_the_users_sheets(tmp_path):
    """`nestcraft unfold --svg DIR`: a user's sheet-7.svg in DIR survives; a stale sheet nestcraft wrote goes."""
    v, f = icosphere(1, 30.0)
    mesh = tmp_path / "ico.off"
    import trimesh

    trimesh.Trimesh(v, f, process=False).export(mesh)
    svg, out = tmp_path / "svg", tmp_path / "out"
    svg.mkdir()
    (svg / "sheet-7.svg").write_text("<svg>the user's</svg>")
    (svg / "cut-me.svg").write_text("<svg>also the user's</svg>")
    args = ["unfold", str(mesh), "-o", str(out / "ico.pdf"), "--svg", str(svg), "--net", str(out / "ico.net.json"),
            "--store", str(tmp_path / "s.zarr")]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    sheets = sorted(p.name for p in svg.glob("sheet-*.svg"))
    assert "sheet-1.svg" in sheets and "sheet-7.svg" in sheets
    # as if an earlier unfold of a bigger net had written a second sheet
    (svg / "sheet-2.svg").write_text("<svg>nestcraft's old sheet 2</svg>")
    record_outputs([svg / "sheet-2.svg"])
    (out / "ico-old.net.json").write_text("{}")  # the user's, beside the outputs
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert not (svg / "sheet-2.svg").exists()
    assert (svg / "sheet-7.svg").read_text() == "<svg>the user's</svg>"
    assert (svg / "cut-me.svg").exists() and (out / "ico-old.net.json").exists()
    assert {"ico.pdf", "ico.net.json"} <= set(_listed(out))
