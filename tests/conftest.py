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
TAKAHASHI = sorted((DATA / "takahashi").glob("*.off"))


@pytest.fixture(scope="session")
def prefect_harness():
    """A real Prefect server with a temporary database, shared by every flow test of the session."""
    from prefect.testing.utilities import prefect_test_harness

    with prefect_test_harness(server_startup_timeout=120):
        yield


def icosphere(subdivisions: int = 3, radius: float = 1.0, centre=(0.0, 0.0, 0.0)):
    """(vertices, faces) of an icosphere: a closed genus-0 test mesh."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(m.vertices) + np.asarray(centre), np.asarray(m.faces, dtype=np.int64)
