"""The catalog flow on a Dask cluster of processes, as across machines: workers started in another working
directory with an empty PREFECT_HOME find a warm store's steps cached (the cache lives with the store), and
ten cold catalog builds in a row, entries built at the same time in two worker processes, never abort and give
the same bytes."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import pytest

from nestcraft.flows.deploy import PATIENT_NANNY

from .prefect_server import prefect_server
from .tiny_catalog import write_pebble

pytestmark = pytest.mark.slow  # a Prefect server, a Dask cluster and a dozen catalog builds (~3 min)

OUTPUTS = ("{name}.pdf", "{name}.net.json", "papermeshes/pebble.ply", "preview.png")  # its one group: pebble
CLOSE_TIMEOUT_S = 120  # closing the local Dask cluster, at most


@pytest.fixture(scope="module")
def api(tmp_path_factory):
    with prefect_server(tmp_path_factory.mktemp("prefect")) as url:
        yield url


@pytest.fixture(scope="module")
def cluster(tmp_path_factory, api):
    """Two single-threaded Dask worker processes started in their own working directory, with an empty
    PREFECT_HOME, this module's Prefect API and no configured results location (as on another host)."""
    from distributed import Client, LocalCluster

    elsewhere, home = tmp_path_factory.mktemp("worker-cwd"), tmp_path_factory.mktemp("worker-home")
    saved = os.environ.pop("NESTCRAFT_RESULTS", None)  # the head, too, keeps the cache with the store
    here = os.getcwd()
    os.chdir(elsewhere)  # the workers' processes start here
    try:
        dask = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                            worker_class=PATIENT_NANNY, env={"PREFECT_HOME": str(home), "PREFECT_API_URL": api})
    finally:
        os.chdir(here)
    client = Client(dask)
    try:
        yield dask, client, elsewhere, home
    finally:
        client.close()
        # A nanny waits a fixed 9 s for its worker process to be joined and then raises TimeoutError (a loaded
        # machine can take longer), but closes regardless. The cluster then stays 'closing', and a second
        # close() would wait for that status to change forever (it hung the suite once): close once, bounded.
        with contextlib.suppress(TimeoutError):
            dask.close(timeout=CLOSE_TIMEOUT_S)
        if saved is not None:
            os.environ["NESTCRAFT_RESULTS"] = saved


def _catalog(folder: Path) -> Path:
    write_pebble(folder, name="pebble")
    write_pebble(folder, rx=26.0, name="stone")
    return folder


def _on_dask(address: str, api: str, *args, **kwargs) -> list[dict]:
    from prefect.settings import PREFECT_API_URL, temporary_settings

    from nestcraft.flows.deploy import catalog_on_dask

    with temporary_settings({PREFECT_API_URL: api}):
        return catalog_on_dask(address)(*args, **kwargs)


def _bytes(out_root: Path, rows: list[dict]) -> dict[str, bytes]:
    files = {f"{r['entry']}/{p.format(name=r['entry'])}" for r in rows for p in OUTPUTS}
    return {f: (out_root / f).read_bytes() for f in sorted(files)}


def test_workers_elsewhere_with_an_empty_prefect_home_find_a_warm_store_cached(cluster, api, tmp_path):
    from prefect.settings import PREFECT_API_URL, temporary_settings

    from nestcraft.flows.catalog import build_catalog

    dask, client, elsewhere, home = cluster
    assert set(client.run(os.getcwd).values()) == {str(elsewhere)}
    assert set(client.run(lambda: os.environ["PREFECT_HOME"]).values()) == {str(home)}
    catalog, store, out = _catalog(tmp_path / "catalog"), tmp_path / "store.zarr", tmp_path / "build"
    with temporary_settings({PREFECT_API_URL: api}):
        warm = build_catalog(str(catalog), str(out), str(store), workers=1)  # on the head: a warm store
    assert sorted(r["entry"] for r in warm) == ["pebble", "stone"] and all(r["ran"] > 0 for r in warm), warm
    before = _bytes(out, warm)
    rows = _on_dask(dask.scheduler_address, api, str(catalog), str(out), str(store), force=True)
    assert sorted(r["entry"] for r in rows) == ["pebble", "stone"]
    assert all(r["steps"] > 0 and r["ran"] == 0 for r in rows), rows  # every step from the store's cache
    assert all(Path(r["out_dir"]) == out / r["entry"] for r in rows)  # where the head looks
    assert _bytes(out, rows) == before
    assert sorted(p.name for p in elsewhere.iterdir()) == []  # nothing relative landed in the workers' folder
    assert not (home / "nestcraft-results").exists() and (store / "_results").is_dir()


def test_ten_concurrent_catalog_builds_in_a_row_never_abort_and_agree(cluster, api, tmp_path):
    dask, client, _, _ = cluster
    pids = set(client.run(os.getpid).values())
    catalog = _catalog(tmp_path / "catalog")
    first = None
    for i in range(10):  # each into a fresh store: every step runs, both workers run native code at once
        out = tmp_path / f"build-{i}"
        rows = _on_dask(dask.scheduler_address, api, str(catalog), str(out), str(tmp_path / f"store-{i}.zarr"))
        assert sorted(r["entry"] for r in rows) == ["pebble", "stone"] and all(r["ran"] > 0 for r in rows), rows
        got = _bytes(out, rows)
        first = first or got
        assert got == first, f"build {i} differs"
    assert set(client.run(os.getpid).values()) == pids  # no worker aborted and was replaced
