"""Crash safety of real builds: `store gc` in a loop beside a cold build removes nothing it uses; a build killed
with SIGKILL early, mid-way and late, then rebuilt into the same store, gives a clean build's bytes, and
`store verify` passes with no partial artifact left."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from nestcraft.cli import app
from nestcraft.store import Store
from tests.prefect_server import prefect_server
from tests.tiny_catalog import TINY as ENTRY

pytestmark = pytest.mark.slow



NESTCRAFT = str(Path(sys.executable).parent / "nestcraft")
ENV = dict(os.environ, PYOPENGL_PLATFORM="egl", PREFECT_SERVER_ANALYTICS_ENABLED="false", DO_NOT_TRACK="1")
ENV.pop("NESTCRAFT_GC_GRACE_MINUTES", None)  # the default grace period


@pytest.fixture(scope="module")
def api(tmp_path_factory):
    """One Prefect server for every build of this module (each build would start its own otherwise)."""
    with prefect_server(tmp_path_factory.mktemp("prefect")) as url:
        yield url


def _start(root: Path, name: str, store: Path, results: Path, api: str) -> subprocess.Popen:
    """`nestcraft build` of the tiny entry in its own process group (with its workers)."""
    env = dict(ENV, PREFECT_HOME=str(root / "prefect"), NESTCRAFT_RESULTS=str(results), PREFECT_API_URL=api)
    log = open(root / f"{name}.log", "a")  # noqa: SIM115 - closed with the process
    return subprocess.Popen([NESTCRAFT, "build", str(root / "tiny.yaml"), "--out", str(root / name),
                             "--store", str(store), "-j", "1"],
                            env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def _finish(proc: subprocess.Popen, root: Path, name: str) -> None:
    assert proc.wait(timeout=1800) == 0, (root / f"{name}.log").read_text()[-3000:]


def _outputs(out: Path) -> dict[str, bytes]:
    return {p: (out / p).read_bytes() for p in ("tiny.pdf", "tiny.net.json")}


@pytest.fixture(scope="module")
def clean(tmp_path_factory, api):
    """A clean cold build: its outputs and how many artifacts it writes."""
    root = tmp_path_factory.mktemp("clean")
    (root / "tiny.yaml").write_text(ENTRY)
    _finish(_start(root, "out", root / "s.zarr", root / "results", api), root, "out")
    return _outputs(root / "out"), len(Store(root / "s.zarr").refs())


def test_gc_in_a_loop_beside_a_cold_build(clean, api, tmp_path):
    (tmp_path / "tiny.yaml").write_text(ENTRY)
    store_path = tmp_path / "s.zarr"
    Store(store_path)
    proc = _start(tmp_path, "out", store_path, tmp_path / "results", api)
    runs, removed = 0, []
    while proc.poll() is None:
        result = subprocess.run([NESTCRAFT, "store", "gc", "--store", str(store_path)], capture_output=True,
                                text=True, env=ENV)
        assert result.returncode == 0, result.stderr
        removed += [line for line in result.stdout.splitlines() if line.startswith("removed ")]
        runs += 1
    _finish(proc, tmp_path, "out")
    assert runs >= 3
    assert removed == []
    assert _outputs(tmp_path / "out") == clean[0]


def test_sigkill_early_mid_late_then_rebuild(clean, api, tmp_path):
    outputs, total = clean
    (tmp_path / "tiny.yaml").write_text(ENTRY)
    store_path, results = tmp_path / "s.zarr", tmp_path / "results"
    store = Store(store_path)
    killed_at = []
    for point in (1, total // 2, total - 1):  # artifacts in the store when the build is killed
        proc = _start(tmp_path, "out", store_path, results, api)
        while proc.poll() is None and len(store.refs()) < point:
            time.sleep(0.05)
        assert proc.poll() is None, f"the build ended before {point} artifacts"
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        killed_at.append(len(store.refs()))
        problems = CliRunner().invoke(app, ["store", "verify", "--store", str(store_path)])
        assert problems.exit_code == 0, problems.output  # what is in the store is whole, even right after a kill
    assert killed_at == sorted(killed_at) and killed_at[-1] < total
    proc = _start(tmp_path, "out", store_path, results, api)
    _finish(proc, tmp_path, "out")
    assert _outputs(tmp_path / "out") == outputs
    verify = CliRunner().invoke(app, ["store", "verify", "--store", str(store_path)])
    assert verify.exit_code == 0 and f"{len(store.refs())} artifacts, 0 bad" in verify.output
    assert store.incomplete() == []
    assert store.leftovers() == store.temporaries()  # any write-aside folder is a killed writer's
    store.gc()
    assert store.temporaries() == [] and store.verify() == []
    assert all(store.exists(r) for r in store.manifests()["tiny"]["refs"])
