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


def pytest_collection_modifyitems(config, items):
    """Schedule for `pytest -n auto --dist loadgroup` (infra/test.sh): every module but the SPREAD ones stays
    on one worker (its module fixtures, often a build, are set up once), and the modules holding slow tests
    are sent first, the shipped-catalog builds before all, so no long test starts last beside an idle worker.
    A module's tests stay together and in their order (a module fixture is set up once per run of them)."""
    rank: dict[str, int] = {}
    for item in items:
        name = item.path.name
        slow = item.get_closest_marker("slow") is not None
        rank[name] = min(rank.get(name, 2), 0 if name == "test_shipped_catalog.py" else 1 if slow else 2)
        if name not in SPREAD:
            item.add_marker(pytest.mark.xdist_group(name))
    order = {id(item): k for k, item in enumerate(items)}
    first = {}
    for item in items:
        first.setdefault(item.path.name, order[id(item)])
    items.sort(key=lambda i: (rank[i.path.name], first[i.path.name], order[id(i)]))
TAKAHASHI = sorted((DATA / "takahashi").glob("*.off"))
STARTUP_TIMEOUT_S = 600  # Prefect test server start-up (a bound on waiting, not a measured budget)


@pytest.fixture(scope="session")
def prefect_harness():
    """A real Prefect server with a temporary database, shared by every flow test of the session. It may take
    minutes to start on a machine shared by several sessions (120 s timed out at a load of 14 on 2 cores)."""
    from prefect.testing.utilities import prefect_test_harness

    with prefect_test_harness(server_startup_timeout=STARTUP_TIMEOUT_S):
        yield


def icosphere(subdivisions: int = 3, radius: float = 1.0, centre=(0.0, 0.0, 0.0)):
    """(vertices, faces) of an icosphere: a closed genus-0 test mesh."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(m.vertices) + np.asarray(centre), np.asarray(m.faces, dtype=np.int64)
