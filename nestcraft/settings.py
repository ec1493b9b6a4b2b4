"""Process-wide defaults applied before Prefect is imported: no telemetry, a patient ephemeral server.

Prefect runs on its embedded ephemeral server by default (no set-up). Its server telemetry tries to reach
the internet and its 20 s start-up timeout is too short on a 2-core machine, so both are changed here unless
the user set them. OpenBLAS runs one thread per process: the parallel work goes to worker processes (one per
core), whose BLAS threads would only contend with each other, and a product's result then cannot depend on how
many cores the machine has (Colin27: every output byte-identical with 1 thread and with the default). Everything
can be overridden from the environment; it holds for processes that import nestcraft before numpy (the CLI, the
workers).
"""

from __future__ import annotations

import os
from pathlib import Path

PREFECT_DEFAULTS = {
    "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
    "DO_NOT_TRACK": "1",
    "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "120",
    "PYOPENGL_PLATFORM": "egl",
    "OPENBLAS_NUM_THREADS": "1",
}


def apply_defaults() -> None:
    """Set the environment defaults above where the user has not set them."""
    for key, value in PREFECT_DEFAULTS.items():
        os.environ.setdefault(key, value)
    try:  # Prefect creates its home without parents and then fails to open its database
        prefect_home().mkdir(parents=True, exist_ok=True)
    except OSError:
        pass


def prefect_home() -> Path:
    return Path(os.environ.get("PREFECT_HOME", Path.home() / ".prefect")).expanduser()


def results_dir(store_url: str | None = None) -> str:
    """Where Prefect keeps the JSON cache records of nestcraft's steps (tiny; they point into the store):
    `$NESTCRAFT_RESULTS` if set (a location every machine sees), else inside the store (`<store>/_results`),
    so that a warm store is a warm cache for any process on any machine; without a store,
    `$PREFECT_HOME/nestcraft-results`."""
    configured = os.environ.get("NESTCRAFT_RESULTS")
    if configured:
        return str(Path(configured).expanduser()) if "://" not in configured else configured
    if store_url:
        text = str(store_url).rstrip("/")
        return f"{text}/_results" if "://" in text else os.path.join(os.path.abspath(text), "_results")
    return str(prefect_home() / "nestcraft-results")


def default_store() -> str:
    """The artifact store: `$NESTCRAFT_STORE`, else `.nestcraft/store.zarr` in the working directory."""
    return os.environ.get("NESTCRAFT_STORE", str(Path(".nestcraft") / "store.zarr"))
