"""Test set-up: offscreen rendering via EGL, quiet Prefect, one throwaway Prefect server per session."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

_HOME = tempfile.mkdtemp(prefix="nestcraft-prefect-")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ["PREFECT_HOME"] = _HOME
os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
os.environ.setdefault("DO_NOT_TRACK", "1")
os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

DATA = Path(__file__).parent / "data"
SPREAD = {"test_shipped_catalog.py", "test_unfold.py"}  # independent items, sent to any worker one by one
# Modules sharing a per-process cache, kept on one worker (test_plane_search._coarse_outer: 2.8 CPU s each)
TOGETHER = dict.fromkeys(["test_plane_search.py", "test_plane_jobs.py", "test_plane_reserve.py",
                          "test_cut_fast_stop.py"], "plane-search")


def pytest_collection_modifyitems(config, items):
    """Schedule for `pytest -n auto --dist loadgroup` (infra/test.sh): every module but the SPREAD ones stays
    on one worker (its module fixtures, often a build, are set up once; the TOGETHER modules share a worker and
    a cache), and the modules holding slow tests are sent first, the shipped-catalog builds before all, so no
    long test starts last beside an idle worker.
    A module's tests stay together and in their order (a module fixture is set up once per run of them)."""
    rank: dict[str, int] = {}
    for item in items:
        name = item.path.name
        slow = item.get_closest_marker("slow") is not None
        rank[name] = min(rank.get(name, 2), 0 if name == "test_shipped_catalog.py" else 1 if slow else 2)
        if name not in SPREAD:
            item.add_marker(pytest.mark.xdist_group(TOGETHER.get(name, name)))
    order = {id(item): k for k, item in enumerate(items)}
    first = {}
    for item in items:
        first.setdefault(item.path.name, order[id(item)])
    items.sort(key=lambda i: (rank[i.path.name], first[i.path.name], order[id(i)]))
    workerinput = getattr(config, "workerinput", {})
    if SHARED in workerinput and any("prefect_harness" in item.fixturenames for item in items):
        from tests.shared_prefect import launch

        launch(Path(workerinput[SHARED]), workerinput[SHARED + "_owner"])  # boots while other tests run
TAKAHASHI = sorted((DATA / "takahashi").glob("*.off"))
STARTUP_TIMEOUT_S = 600  # Prefect test server start-up (a bound on waiting, not a measured budget)


SHARED = "nestcraft_shared_dir"  # workerinput key: the run's folder for state shared by the xdist workers


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    """xdist controller, per worker: the run's shared folder and the controller's pid (tests/shared_prefect.py)."""
    config = node.config
    if not hasattr(config, "_nestcraft_shared"):
        config._nestcraft_shared = tempfile.mkdtemp(prefix="nestcraft-tests-")
    node.workerinput[SHARED] = config._nestcraft_shared
    node.workerinput[SHARED + "_owner"] = os.getpid()


def pytest_unconfigure(config):
    """xdist controller, at the end of the run: stop the workers' shared Prefect server."""
    folder = getattr(config, "_nestcraft_shared", None)
    if folder is not None:
        from tests.shared_prefect import stop_shared_server

        stop_shared_server(Path(folder))


@pytest.fixture(scope="session")
def prefect_harness(request):
    """A real Prefect server with a temporary database, shared by every flow test of the session (under xdist,
    by every worker's: see tests/shared_prefect.py). It may take minutes to start on a machine shared by
    several sessions (120 s timed out at a load of 14 on 2 cores)."""
    workerinput = getattr(request.config, "workerinput", {})
    if SHARED not in workerinput:
        from prefect.testing.utilities import prefect_test_harness

        with prefect_test_harness(server_startup_timeout=STARTUP_TIMEOUT_S):
            yield
        return
    import prefect.context
    from prefect.settings import PREFECT_API_URL, temporary_settings

    from tests.shared_prefect import drain_client_workers, shared_server_url

    url = shared_server_url(Path(workerinput[SHARED]), workerinput[SHARED + "_owner"], STARTUP_TIMEOUT_S)
    with temporary_settings(updates={PREFECT_API_URL: url}), \
            prefect.context._temporary_global_settings_context(prefect.context.get_settings_context()):
        yield
        drain_client_workers()  # as prefect_test_harness does: this worker's logs and events reach the server


def icosphere(subdivisions: int = 3, radius: float = 1.0, centre=(0.0, 0.0, 0.0)):
    """(vertices, faces) of an icosphere: a closed genus-0 test mesh."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(m.vertices) + np.asarray(centre), np.asarray(m.faces, dtype=np.int64)
