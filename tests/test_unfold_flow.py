"""`nestcraft unfold`: mesh file to duplex PDF, SVG sheets and net export, cached and deterministic."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from datetime import UTC, datetime

import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

from nestcraft.cli import app
from nestcraft.net import FORMAT, Net
from nestcraft.netcheck import check_net

from .conftest import TAKAHASHI, icosphere

BUNNY = next(p for p in TAKAHASHI if p.name == "bunny-128.off")


def _cli(args):
    return CliRunner().invoke(app, args)


@pytest.fixture(scope="module")
def unfolded(tmp_path_factory, prefect_harness):
    root = tmp_path_factory.mktemp("unfold")
    args = ["unfold", str(BUNNY), "-o", str(root / "bunny.pdf"), "--svg", str(root / "svg"),
            "--net", str(root / "bunny.net.json"), "--store", str(root / "store.zarr")]
    first = _cli(args)
    return root, args, first


def test_outputs_are_one_valid_patch(unfolded):
    root, args, first = unfolded
    assert first.exit_code == 0, first.output
    net = Net.load(root / "bunny.net.json")
    assert check_net(net) == []
    assert len(net.pieces) == 1 and len(net.pieces[0].faces_3d) == 128
    doc = json.loads((root / "bunny.net.json").read_text())
    assert doc["format"] == FORMAT and doc["units"] == "mm"
    assert len(net.pieces[0].tabs) == len(net.pieces[0].cuts)
    assert (root / "bunny.pdf").read_bytes().startswith(b"%PDF")
    svg = (root / "svg" / "sheet-1.svg").read_text()
    assert all(f'id="{layer}"' in svg for layer in ("cut", "mountain", "valley"))


def test_rerun_is_cached_and_pdf_is_byte_identical(unfolded, tmp_path):
    root, args, first = unfolded
    again = _cli(args)
    assert again.exit_code == 0 and "4/4" in again.output  # every step from the cache
    # A fresh store computes everything again: same mesh and seed, same bytes.
    fresh = _cli(["unfold", str(BUNNY), "-o", str(tmp_path / "b.pdf"), "--store", str(tmp_path / "s.zarr")])
    assert fresh.exit_code == 0 and "0/4" in fresh.output
    assert (tmp_path / "b.pdf").read_bytes() == (root / "bunny.pdf").read_bytes()


def test_without_a_server_the_steps_run_directly_and_share_the_flows_cache(unfolded, tmp_path, monkeypatch):
    """No PREFECT_API_URL: `nestcraft unfold` calls the cached steps without a flow run (no API client, so no
    temporary server); `--flow` then finds every step in the same cache, and the PDF is the same."""
    import prefect.client.orchestration
    import prefect.context

    def no_api(*args, **kwargs):
        raise AssertionError("a Prefect API client was opened")

    args = ["unfold", str(BUNNY), "-o", str(tmp_path / "direct.pdf"), "--store", str(tmp_path / "s.zarr"),
            "--net", str(tmp_path / "direct.net.json")]
    with monkeypatch.context() as m:
        m.delenv("PREFECT_API_URL", raising=False)
        m.setattr(prefect.client.orchestration, "get_client", no_api)
        m.setattr(prefect.context, "get_client", no_api)
        direct = _cli(args)
    assert direct.exit_code == 0 and "0/4" in direct.output, direct.output
    as_flow = _cli(args[:3] + [str(tmp_path / "flow.pdf")] + args[4:6] + ["--flow"])
    assert as_flow.exit_code == 0 and "4/4" in as_flow.output, as_flow.output
    assert (tmp_path / "direct.pdf").read_bytes() == (tmp_path / "flow.pdf").read_bytes()
    assert (tmp_path / "direct.pdf").read_bytes() == (unfolded[0] / "bunny.pdf").read_bytes()
    assert (tmp_path / "direct.net.json").read_bytes() == (unfolded[0] / "bunny.net.json").read_bytes()


SETTLE_TRIES = 120  # half-second polls of the API: a minute on a loaded machine
OCTA = next(p for p in TAKAHASHI if p.name == "octa-008.off")
NO_PREFECT = ("import atexit, sys\n"
              "atexit.register(lambda: print('prefect loaded:', 'prefect' in sys.modules))\n"  # after the app's hooks
              "from nestcraft.cli import app\n"
              "app()\n")


def test_a_direct_unfold_imports_no_prefect_and_a_flow_reuses_its_work(prefect_harness, tmp_path):
    """`nestcraft unfold` of a small mesh, a fresh process and a fresh store: Prefect is never imported; a
    flow run on the same store then finds all four steps cached, and a flow run on a fresh store writes the
    same net and PDF, byte for byte; both flow runs show their four task runs in the API."""
    env = {**os.environ, "PREFECT_HOME": str(tmp_path / "prefect-home")}
    env.pop("PREFECT_API_URL", None)
    store = str(tmp_path / "s.zarr")
    run = subprocess.run([sys.executable, "-c", NO_PREFECT, "unfold", str(OCTA), "-o", str(tmp_path / "d.pdf"),
                          "--net", str(tmp_path / "d.json"), "--store", store], cwd=tmp_path, env=env,
                         capture_output=True, text=True, check=False)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert "prefect loaded: False" in run.stdout and "0/4" in run.stdout, run.stdout
    since = datetime.now(UTC)
    again = _cli(["unfold", str(OCTA), "-o", str(tmp_path / "f.pdf"), "--store", store, "--flow"])
    assert again.exit_code == 0 and "4/4" in again.output, again.output
    fresh = _cli(["unfold", str(OCTA), "-o", str(tmp_path / "g.pdf"), "--net", str(tmp_path / "g.json"),
                  "--store", str(tmp_path / "fresh.zarr"), "--flow"])
    assert fresh.exit_code == 0 and "0/4" in fresh.output, fresh.output
    assert (tmp_path / "g.json").read_bytes() == (tmp_path / "d.json").read_bytes()
    assert (tmp_path / "g.pdf").read_bytes() == (tmp_path / "d.pdf").read_bytes()
    assert sorted(_task_runs("octa-008", since).values()) == [  # the two flow runs, each with its four task runs
        (("layout[octa-008]", "Cached"), ("load[octa-008]", "Cached"), ("pdf[octa-008]", "Cached"),
         ("unfold[octa-008]", "Cached")),
        (("layout[octa-008]", "Completed"), ("load[octa-008]", "Completed"), ("pdf[octa-008]", "Completed"),
         ("unfold[octa-008]", "Completed"))]


def _task_runs(item: str, since: datetime) -> dict[str, tuple[tuple[str, str], ...]]:
    """Flow run id -> (task run name, state name) of the unfold steps' task runs for `item`, in the API, of
    the flow runs started since `since`."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import (
        FlowRunFilter,
        FlowRunFilterId,
        FlowRunFilterStartTime,
        TaskRunFilter,
        TaskRunFilterName,
    )

    from tests.shared_prefect import drain_client_workers

    names = [f"{step}[{item}]" for step in ("load", "unfold", "layout", "pdf")]
    drain_client_workers()  # the task runs' states travel as events, which the server records after the flow ends
    with get_client(sync_client=True) as client:
        for _ in range(SETTLE_TRIES):  # until the server has recorded every final state, or give up and show them
            flows = client.read_flow_runs(
                flow_run_filter=FlowRunFilter(start_time=FlowRunFilterStartTime(after_=since)))
            runs = client.read_task_runs(
                flow_run_filter=FlowRunFilter(id=FlowRunFilterId(any_=[f.id for f in flows])),
                task_run_filter=TaskRunFilter(name=TaskRunFilterName(any_=names)))
            if all(run.state is not None and run.state.is_final() for run in runs):
                break
            time.sleep(0.5)
    out: dict[str, list[tuple[str, str]]] = {}
    for run in runs:
        out.setdefault(str(run.flow_run_id), []).append((run.name, run.state.name))
    return {k: tuple(sorted(v)) for k, v in out.items()}


def test_faces_option_approximates_first(unfolded, tmp_path):
    root = unfolded[0]
    v, f = icosphere(5, 50.0)
    v = v * (1 + 0.1 * np.sin(3 * v[:, :1] / 50.0))
    src = tmp_path / "blob.stl"
    trimesh.Trimesh(v, f).export(src)
    res = _cli(["unfold", str(src), "--faces", "60", "-o", str(tmp_path / "blob.pdf"), "--net",
                str(tmp_path / "blob.json"), "--store", str(root / "store.zarr")])
    assert res.exit_code == 0, res.output
    net = Net.load(tmp_path / "blob.json")
    assert check_net(net) == [] and len(net.pieces[0].faces_3d) <= 60


def test_open_mesh_refused_unless_allowed(unfolded, tmp_path):
    root = unfolded[0]
    v, f = icosphere(2, 40.0)
    src = tmp_path / "cup.ply"
    trimesh.Trimesh(v, f[v[f].mean(axis=1)[:, 2] < 20], process=False).export(src)
    res = _cli(["unfold", str(src), "-o", str(tmp_path / "cup.pdf"), "--store", str(root / "store.zarr")])
    assert res.exit_code == 2 and "cup.ply: mesh has 1 holes" in res.output
    ok = _cli(["unfold", str(src), "-o", str(tmp_path / "cup.pdf"), "--allow-open", "--net",
               str(tmp_path / "cup.json"), "--store", str(root / "store.zarr")])
    assert ok.exit_code == 0, ok.output
    net = Net.load(tmp_path / "cup.json")
    assert check_net(net, allow_open=True) == []
    assert check_net(net) != []  # the strict check still sees the hole


def test_too_big_names_the_largest_size_that_fits(unfolded, tmp_path):
    root = unfolded[0]
    res = _cli(["unfold", str(BUNNY), "-o", str(tmp_path / "big.pdf"), "--size-mm", "900",
                "--store", str(root / "store.zarr")])
    assert res.exit_code == 2 and "the largest size at which every face fits is" in res.output
    assert not (tmp_path / "big.pdf").exists()


def test_bad_files(unfolded, tmp_path):
    root = unfolded[0]
    res = _cli(["unfold", str(tmp_path / "none.off"), "-o", str(tmp_path / "x.pdf")])
    assert res.exit_code == 2 and "none.off: file not found" in res.output
    v, f = icosphere(1, 40.0)
    fin = tmp_path / "fin.off"
    shutil.copy(BUNNY, tmp_path / "copy.off")
    trimesh.Trimesh(np.vstack([v, [[0, 0, 99.0]]]), np.vstack([f, [[f[0, 0], f[0, 1], len(v)]]]),
                    process=False).export(fin)
    res = _cli(["unfold", str(fin), "-o", str(tmp_path / "x.pdf"), "--store", str(root / "store.zarr")])
    assert res.exit_code == 2 and "fin.off: non-manifold mesh" in res.output
    res = _cli(["unfold", str(tmp_path / "copy.off"), "-o", str(tmp_path / "x.pdf"), "--paper", "A5"])
    assert res.exit_code == 2 and "paper 'A5' is not known" in res.output


def test_the_summary_counts_the_printed_patches_and_cut_edges(tmp_path):
    """A star too large for one page: the table gives the patches and cut edges of the printed net (the page
    splits' included), and its sheets and PDF pages, not the unfolder's single patch."""
    star = next(p for p in TAKAHASHI if p.name == "star-024.off")
    res = _cli(["unfold", str(star), "-o", str(tmp_path / "s.pdf"), "--net", str(tmp_path / "s.json"),
                "--size-mm", "400", "--store", str(tmp_path / "s.zarr")])
    assert res.exit_code == 0, res.output
    net = Net.load(tmp_path / "s.json")
    header = next(ln for ln in res.output.splitlines() if "cut edges" in ln)
    row = next(ln for ln in res.output.splitlines() if ln.startswith("│"))
    cells = dict(zip([c.strip() for c in header.strip("┃").split("┃")],
                     [c.strip() for c in row.strip("│").split("│")], strict=True))
    labels = {str(t.label) for p in net.pieces for t in p.tabs}  # one tab per cut edge
    assert int(cells["patches"]) == len(net.pieces) > 1 and int(cells["cut edges"]) == len(labels)
    assert int(cells["sheets"]) == len(net.pages) < int(cells["PDF pages"])
    assert f"the unfolder made 1 patch(es), split into {len(net.pieces)}" in res.output


@pytest.mark.slow  # an approximation and an unfold (~4 s): the fast loop keeps its margin
def test_a_papermesh_far_from_its_mesh_is_warned_about(tmp_path):
    """`--faces 4` makes a tetrahedron of the bunny: it still unfolds, but the summary says how far it is from
    the mesh (measured, against the tolerances) and what to raise."""
    res = _cli(["unfold", str(BUNNY), "--faces", "4", "-o", str(tmp_path / "b.pdf"),
                "--store", str(tmp_path / "s.zarr")])
    assert res.exit_code == 0, res.output
    warned = [ln for ln in res.output.splitlines() if ln.startswith("warning: papermesh: ")]
    assert any(ln.startswith("warning: papermesh: Hausdorff ") and "of the diagonal exceeds 5% with 4 faces" in ln
               for ln in warned), res.output
    assert all("--faces" in ln for ln in warned)
    from nestcraft.cli import fidelity_warnings

    assert fidelity_warnings({"mean_error": 0.05, "hausdorff": 0.4, "bbox_diag": 10.0, "faces": 150}) == []


@pytest.mark.slow  # an approximation and an unfold (~4 s): the fast loop keeps its margin
def test_edges_printed_under_5_mm_are_warned_about_with_their_length(tmp_path):
    """`--faces 100` approximates for 5 mm edges at the 200 mm reference, but the net fits one page only at
    about 94 mm: the warning gives the shortest printed edge, which is the saved net's, and what to change."""
    res = _cli(["unfold", str(BUNNY), "--faces", "100", "-o", str(tmp_path / "b.pdf"), "--net",
                str(tmp_path / "b.json"), "--store", str(tmp_path / "s.zarr")])
    assert res.exit_code == 0, res.output
    line = next(ln for ln in res.output.splitlines() if "shortest edge prints at" in ln)
    printed = float(line.split("prints at ")[1].split(" mm")[0])
    piece = Net.load(tmp_path / "b.json").pieces[0]
    v, f = np.asarray(piece.vertices_3d), np.asarray(piece.faces_3d)
    shortest = np.linalg.norm(v[f] - v[np.roll(f, -1, axis=1)], axis=2).min()
    assert printed < 5.0 and printed == pytest.approx(shortest, abs=0.006) and "fewer --faces" in line


def test_check_command_passes_a_saved_net_and_names_a_moved_face(tmp_path):
    """`nestcraft check` on a net that unfold saved: valid, exit 0. The same net with one corner of one face
    moved by 0.01 mm: exit 1 and the face named (a 0.01 mm error passed the old 0.05 mm length tolerance).
    A file that is no net: exit 2."""
    star = next(p for p in TAKAHASHI if p.name == "star-024.off")
    made = _cli(["unfold", str(star), "-o", str(tmp_path / "s.pdf"), "--net", str(tmp_path / "s.json"),
                 "--store", str(tmp_path / "s.zarr")])
    assert made.exit_code == 0, made.output
    ok = _cli(["check", str(tmp_path / "s.json")])
    assert ok.exit_code == 0 and "valid (1 pieces, 1 patches, 24 faces" in ok.output, ok.output
    doc = json.loads((tmp_path / "s.json").read_text())
    doc["pieces"][0]["patches"][0]["faces_2d"][3][1][0] += 0.01
    (tmp_path / "moved.json").write_text(json.dumps(doc))
    bad = _cli(["check", str(tmp_path / "moved.json")])
    assert bad.exit_code == 1 and "2D edge lengths differ from 3D" in bad.stderr and "face 3 side" in bad.stderr
    (tmp_path / "x.json").write_text("{}")
    assert _cli(["check", str(tmp_path / "x.json")]).exit_code == 2
