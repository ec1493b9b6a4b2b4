"""The model flow against Prefect's real cache: warm rebuilds run nothing, changes re-run only dependants,
bad input exits 2 with one line and leaves the store as it was."""

from __future__ import annotations

import shutil
from pathlib import Path

import nibabel as nib
import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

from nestcraft.cli import app
from nestcraft.flows.build import build_model
from nestcraft.net import Net
from nestcraft.netcheck import check_net
from nestcraft.store import Store
from nestcraft.tasks.nesting.fit import inside, min_distance
from nestcraft.tolerances import TOL

from .conftest import icosphere

ENTRY = """
name: nested
title: Two nested blobs and a label-map core
provenance: synthetic test data
licence: CC0
options: {{faces: {faces}, size_mm: 80, clearance_mm: {clearance}}}
structures:
  - {{name: skin, source: {{mesh: skin.stl}}, colour: "{colour}"}}
  - {{name: core, source: {{volume: labels.nii.gz, labels: [2]}}, colour: "#a04040"}}
groups:
  core: {{faces: {core_faces}{core_extra}}}
  skin: {{view: {view}}}
"""


def _blob(subdiv: int, radius: float, bumps: float, seed: int):
    v, f = icosphere(subdiv, radius)
    rng = np.random.default_rng(seed)
    d = v / np.linalg.norm(v, axis=1, keepdims=True)
    k = rng.normal(size=(3, 3))
    r = radius * (1 + bumps * np.sin(d @ k[0] * 2) * np.cos(d @ k[1] * 3))
    return d * r[:, None] * np.array([1.0, 0.85, 0.7]), f


def write_model(folder: Path, faces: int = 120, core_faces: int = 60, clearance: float = 1.0,
                data_from: Path | None = None, colour: str = "#e0b090", view: int = 0, core_extra: str = "") -> Path:
    """The synthetic entry; `data_from` copies the data files of an earlier model (gzip stamps mtimes,
    so re-writing the NIfTI would change its bytes)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "nested.yaml"
    path.write_text(ENTRY.format(faces=faces, core_faces=core_faces, clearance=clearance, colour=colour,
                                 view=view, core_extra=core_extra))
    if data_from is not None:
        for name in ("skin.stl", "labels.nii.gz"):
            shutil.copyfile(data_from / name, folder / name)
        return path
    v, f = _blob(5, 80.0, 0.08, seed=1)
    v[:, 2] = np.maximum(v[:, 2], -40.0)  # a flat base, as a head cut at the neck: the model stands on it
    trimesh.Trimesh(v, f, process=False).export(folder / "skin.stl")
    grid = np.zeros((64, 64, 64), np.int16)
    i, j, k = np.mgrid[:64, :64, :64]
    grid[(i - 32) ** 2 / 1.2 + (j - 30) ** 2 + (k - 33) ** 2 < 14**2] = 2  # an ellipsoid, 1.5 mm voxels
    affine = np.diag([1.5, 1.5, 1.5, 1.0])
    affine[:3, 3] = -32 * 1.5
    nib.save(nib.Nifti1Image(grid, affine), folder / "labels.nii.gz")
    return path


def _ran(result) -> list[tuple[str, str]]:
    return sorted((r.step, r.label) for r in result.records if not r.cached)


@pytest.fixture(scope="module")
def model(tmp_path_factory, prefect_harness):
    root = tmp_path_factory.mktemp("model")
    entry = write_model(root / "catalog")
    store_url = str(root / "store.zarr")
    first = build_model(str(entry), str(root / "out"), store_url)
    return root, entry, store_url, first


def test_first_build_runs_every_step_and_nests(model):
    root, entry, store_url, first = model
    assert _ran(first) == sorted([("load", "skin"), ("load", "core"), ("hierarchy", "all groups"),
                                  ("approximate", "skin"), ("approximate", "core"), ("fit", "all groups"),
                                  ("viewpoint", "skin"), ("cut", "skin"), ("unfold", "skin/top"),
                                  ("unfold", "skin/bottom"), ("unfold", "core"), ("layout", "nested"),
                                  ("plan", "nested"), ("pdf", "nested")])
    assert first.parents == {"skin": None, "core": "skin"}
    assert (root / "out" / "nested.pdf").read_bytes().startswith(b"%PDF")
    net = Net.load(root / "out" / "nested.net.json")
    assert check_net(net) == [] and sorted(p.name for p in net.pieces) == ["core", "skin/bottom", "skin/top"]
    for name in ("preview.png", "preview-cutaway.png", "open-skin.png"):
        assert (root / "out" / name).stat().st_size > 10_000
    outer = trimesh.load(root / "out" / "papermeshes" / "skin.ply", process=False)
    inner = trimesh.load(root / "out" / "papermeshes" / "core.ply", process=False)
    for m, budget in ((outer, 120), (inner, 60)):
        assert m.is_watertight and m.is_winding_consistent and m.volume > 0
        assert len(m.faces) <= budget and m.euler_number == 2
    # Printed at 80 mm: the inner papermesh is inside its parent with >= 1 mm clearance (print mm).
    assert inside(inner.vertices, inner.faces, outer.vertices, outer.faces)
    assert min_distance(inner.vertices, inner.faces, outer.vertices, outer.faces) >= 1.0 - 1e-6


def test_cut_pieces_are_closed_and_clear_of_the_inner_level(model):
    """Each piece of the cut skin: closed, genus 0, outward, no self-intersections, apart from the core and the
    other piece, the top above and the bottom below the plane; the assembled and opened poses stood."""
    from nestcraft.meshcheck import mesh_report

    root, entry, store_url, first = model
    level = first.levels["skin"]
    n = np.array(level["normal"])
    core = trimesh.load(root / "out" / "papermeshes" / "core.ply", process=False)
    pieces = {name: trimesh.load(root / "out" / "pieces" / f"skin-{name}.ply", process=False)
              for name in ("top", "bottom")}
    for name, m in pieces.items():
        r = mesh_report(m.vertices, m.faces)
        assert r.closed_manifold and r.components == 1 and r.genus == 0 and r.volume > 0, name
        assert r.self_intersections == 0, name
        assert min_distance(m.vertices, m.faces, core.vertices, core.faces) > 0.1, name  # mm
    assert min_distance(pieces["top"].vertices, pieces["top"].faces, pieces["bottom"].vertices,
                        pieces["bottom"].faces) == 0.0  # they meet along the cap
    top_z, bottom_z = (pieces[k].vertices @ n for k in ("top", "bottom"))
    assert top_z.min() >= bottom_z.max() - 1e-6 * np.abs(top_z).max()
    assert n[2] > 0  # the lid is lifted upwards
    stab = level["stability"]
    assert stab["checked"] and set(stab["poses"]) == {"assembled", "opened"}
    for pose in stab["poses"].values():
        for body in pose:
            assert body["rest_move_mm"] <= 2.0 and body["rest_turn_deg"] <= 2.0 and not body["failed"]
            assert body["settle_move_mm"] <= 3.0 and body["settle_turn_deg"] <= 8.0
    assert [b["name"] for b in stab["poses"]["opened"]] == ["bottom", "core"]


@pytest.mark.slow  # fast: the colour and clearance reruns, test_cut's start
def test_forcing_the_second_view_reruns_only_the_cut_and_what_follows(model, tmp_path):
    root, entry, store_url, first = model
    # attempts list every distinct plane up to the chosen one: start just after it
    chosen = next(k for k, a in enumerate(first.levels["skin"]["attempts"]) if a["reason"] == "ok")
    changed = write_model(tmp_path / "catalog", view=chosen + 1, data_from=entry.parent)
    build_model(str(entry), str(tmp_path / "first"), store_url)  # the first build's artifacts are all in the store
    result = build_model(str(changed), str(tmp_path / "out"), store_url)
    ran = _ran(result)
    assert ("cut", "skin") in ran and {step for step, _ in ran} <= {"cut", "unfold", "layout", "plan", "pdf"}
    assert ("unfold", "core") not in ran
    assert result.levels["skin"]["view_rank"] != first.levels["skin"]["view_rank"]
    assert result.levels["skin"]["attempts"][0]["reason"].startswith("skipped: start")
    assert check_net(Net.load(tmp_path / "out" / "nested.net.json")) == []


def test_second_build_is_all_cache_hits(model):
    root, entry, store_url, first = model
    before = Store(store_url).refs()
    again = build_model(str(entry), str(root / "out"), store_url)
    assert _ran(again) == [] and len(again.records) == len(first.records)
    assert Store(store_url).refs() == before


def test_changing_clearance_reruns_fit_and_what_follows(model, tmp_path):
    root, entry, store_url, first = model
    changed = write_model(tmp_path / "catalog", clearance=2.0, data_from=entry.parent)
    result = build_model(str(changed), str(tmp_path / "out"), store_url)
    ran = _ran(result)
    assert ("fit", "all groups") in ran
    assert {step for step, _ in ran} <= {"fit", "viewpoint", "cut", "unfold", "layout", "plan", "pdf"}
    assert not any(step in ("load", "approximate") for step, _ in ran)


def test_changing_a_colour_reruns_only_the_pdf(model, tmp_path):
    root, entry, store_url, first = model
    changed = write_model(tmp_path / "catalog", colour="#3070c0", data_from=entry.parent)
    result = build_model(str(changed), str(tmp_path / "out"), store_url)
    assert _ran(result) == [("pdf", "nested")]
    assert (tmp_path / "out" / "nested.pdf").read_bytes() != (root / "out" / "nested.pdf").read_bytes()


@pytest.mark.slow
def test_changing_one_budget_reruns_that_group_and_fit(model, tmp_path):
    root, entry, store_url, first = model
    changed = write_model(tmp_path / "catalog", core_faces=40, data_from=entry.parent)
    result = build_model(str(changed), str(tmp_path / "out"), store_url)
    assert _ran(result) == sorted([("approximate", "core"), ("fit", "all groups"), ("viewpoint", "skin"),
                                   ("cut", "skin"), ("unfold", "skin/top"), ("unfold", "skin/bottom"),
                                   ("unfold", "core"), ("layout", "nested"), ("plan", "nested"), ("pdf", "nested")])


@pytest.mark.slow
def test_changing_one_groups_min_edge_reruns_its_approximation_and_what_follows(model, tmp_path):
    root, entry, store_url, first = model
    changed = write_model(tmp_path / "catalog", core_extra=", min_edge_mm: 2.5", data_from=entry.parent)
    result = build_model(str(changed), str(tmp_path / "out"), store_url)
    ran = _ran(result)
    assert ("approximate", "core") in ran and ("approximate", "skin") not in ran
    assert {step for step, _ in ran} <= {"approximate", "fit", "viewpoint", "cut", "unfold", "layout", "plan",
                                         "pdf"}
    stats = next(r.result["stats"] for r in result.records if r.step == "approximate" and r.label == "core")
    before = next(r.result["stats"] for r in first.records if r.step == "approximate" and r.label == "core")
    # the option reached it: 5 mm edges cap the core below its 60-face budget, its own 2.5 mm lift the cap (a
    # lower limit allows shorter edges but demands none: the 60-face papermesh may keep every edge over 5 mm)
    assert 2.5 <= stats["min_edge_mm"] and TOL.min_edge_mm <= before["min_edge_mm"]
    assert before["faces"] < stats["faces"] and not any("edges under" in n for n in stats["notes"])
    assert {("fit", "all groups"), ("cut", "skin"), ("unfold", "core"), ("pdf", "nested")} <= set(ran)


def test_deleted_artifacts_are_rebuilt(model, tmp_path):
    root, entry, store_url, first = model
    store = Store(store_url)
    # the core's piece (a 0.2 s unfold; any step's artifact goes the same way, a papermesh costs seconds)
    piece = next(r.result["ref"] for r in first.records if r.step == "unfold" and r.label == "core")
    store.delete(piece)
    result = build_model(str(entry), str(tmp_path / "out"), store_url)
    assert store.exists(piece)
    assert _ran(result) == [("unfold", "core")]  # same content again: everything after it is cached


def _cli(args):
    return CliRunner().invoke(app, args)


def _stl(folder: Path, vertices, faces) -> None:
    trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces), process=False).export(folder / "skin.stl")


def _holed(d: Path) -> None:
    v, f = icosphere(3, 80.0)
    _stl(d, v, f[v[f].mean(axis=1)[:, 2] < 50])


def _nan(d: Path) -> None:
    v, f = icosphere(3, 80.0)
    v[5] = np.nan
    _stl(d, v, f)


def _fin(d: Path) -> None:
    v, f = icosphere(3, 80.0)
    _stl(d, np.vstack([v, [[0, 0, 200.0]]]), np.vstack([f, [[f[0, 0], f[0, 1], len(v)]]]))


def _empty_stl(d: Path) -> None:
    (d / "skin.stl").write_bytes(b"\0" * 80 + (0).to_bytes(4, "little"))


@pytest.mark.parametrize("breakage, message", [
    (lambda d: (d / "skin.stl").unlink(), "skin.stl: file not found"),
    (lambda d: (d / "skin.stl").write_bytes((d / "skin.stl").read_bytes()[:5000]), "skin.stl: truncated STL"),
    (_empty_stl, "skin.stl: mesh is empty"),
    (_holed, "skin.stl: mesh has 1 holes"),
    (_nan, "vertices have NaN or infinite coordinates"),
    (_fin, "skin.stl: non-manifold mesh"),
    (lambda d: (d / "nested.yaml").write_text((d / "nested.yaml").read_text().replace("licence: CC0\n", "")),
     "licence: required field missing"),
    (lambda d: (d / "labels.nii.gz").write_bytes(b"\x1f\x8b garbage"), "labels.nii.gz"),
    (lambda d: (d / "nested.yaml").write_text((d / "nested.yaml").read_text().replace("faces: 60", "faces: 3")),
     "groups.core.faces"),
    (lambda d: (d / "nested.yaml").write_text((d / "nested.yaml").read_text() + "colour: red\n"),
     "colour: unknown field"),
    (lambda d: (d / "nested.yaml").write_text((d / "nested.yaml").read_text().replace("skin.stl", "../skin.stl")),
     "escapes the catalog folder"),
    (lambda d: (d / "nested.yaml").write_text((d / "nested.yaml").read_text().replace("view: 0", "view: 300")),
     "cannot open level 'skin': cut: no valid cut in 0 attempts"),  # fails after load ... fit ran: rolled back
    (lambda d: (d / "nested.yaml").write_text((d / "nested.yaml").read_text().replace("view: 0", "view: 300")),
     "try more planes (options.cut_attempts, now 6), start at another view (groups.skin.view)"),
])
def test_bad_input_exits_2_with_one_line_and_store_untouched(model, tmp_path, breakage, message):
    """Each mistake: exit code 2, the last line names the file and the problem, the store is unchanged."""
    root, entry, store_url, first = model
    folder = tmp_path / "catalog"
    bad = write_model(folder, data_from=entry.parent)
    breakage(folder)
    before = Store(store_url).refs()
    res = _cli(["build", str(bad), "--store", store_url, "--out", str(tmp_path / "out")])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.strip().splitlines() if ln.strip()]
    assert message in res.output and lines[-1].startswith("error:")
    assert Store(store_url).refs() == before


def test_cli_build_prints_summary_and_store_commands(model, tmp_path):
    root, entry, store_url, first = model
    res = _cli(["build", str(entry), "--store", store_url, "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    assert "steps, 0 ran" in res.output and "papermeshes" in res.output
    assert (tmp_path / "out" / "preview.png").stat().st_size > 10_000
    ls = _cli(["store", "ls", "--store", store_url])
    assert ls.exit_code == 0 and "papermesh/" in ls.output and "nested" in ls.output
    store = Store(store_url)
    orphan, _ = store.put("papermesh", store.get(first.records[0].result["ref"]).assign_attrs(name="orphan"))
    gc = _cli(["store", "gc", "--store", store_url])
    assert gc.exit_code == 0 and f"removed {orphan}" in gc.output
    assert not store.exists(orphan)
    assert all(store.exists(r) for r in store.manifests()["nested"]["refs"])


def test_cli_approximate_prints_fidelity(tmp_path):
    v, f = _blob(5, 60.0, 0.1, seed=3)
    src = tmp_path / "blob.ply"
    trimesh.Trimesh(v, f, process=False).export(src)
    out = tmp_path / "blob-80.ply"
    res = _cli(["approximate", str(src), "--faces", "80", "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert "mean err" in res.output and "Hausdorff" in res.output
    m = trimesh.load(out, process=False)
    assert m.is_watertight and len(m.faces) <= 80 and m.euler_number == 2
    bad = _cli(["approximate", str(src), "--faces", "3", "-o", str(out)])
    assert bad.exit_code == 2 and "face budget 3" in bad.output


@pytest.mark.slow
def test_catalog_flow_rebuilds_only_what_changed(model, tmp_path):
    from nestcraft.flows.catalog import build_catalog

    root, entry, store_url, first = model
    folder = tmp_path / "catalog"
    write_model(folder, data_from=entry.parent)
    # The same entry content was built into this store before (the fingerprint ignores paths): up to date.
    rows = build_catalog(str(folder), str(tmp_path / "build"), store_url)
    assert [r["entry"] for r in rows] == ["nested"]
    forced = build_catalog(str(folder), str(tmp_path / "build"), store_url, force=True)
    assert forced[0]["out_dir"] != "(up to date)" and forced[0]["ran"] == 0  # every step from the cache
    again = build_catalog(str(folder), str(tmp_path / "build"), store_url)
    assert again == [{"entry": "nested", "steps": 0, "ran": 0, "out_dir": "(up to date)"}]
    (folder / "skin.stl").write_bytes((folder / "skin.stl").read_bytes()[:-50] + bytes(50))  # a mesh edit
    changed = build_catalog(str(folder), str(tmp_path / "build"), store_url)
    assert changed[0]["out_dir"] != "(up to date)" and changed[0]["ran"] > 0


@pytest.mark.slow
def test_a_fresh_store_gives_the_same_pdf_net_and_pieces(model, tmp_path):
    """Same inputs and seed, same print: a cold build in a new store repeats every byte of the first."""
    root, entry, store_url, first = model
    again = build_model(str(entry), str(tmp_path / "out"), str(tmp_path / "store.zarr"))
    assert len(again.executed) == len(first.records)  # nothing came from the first store
    for name in ("nested.pdf", "nested.net.json", "pieces/skin-top.ply", "pieces/skin-bottom.ply"):
        assert (tmp_path / "out" / name).read_bytes() == (root / "out" / name).read_bytes(), name
