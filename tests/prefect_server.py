"""A real Prefect server on 127.0.0.1 for the tests that need one outside this process (Dask workers, a
served deployment, a work-pool worker): `prefect server start` as a subprocess with its own PREFECT_HOME."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

BIN = Path(sys.executable).parent
ENV = dict(os.environ, PYOPENGL_PLATFORM="egl", PREFECT_SERVER_ANALYTICS_ENABLED="false", DO_NOT_TRACK="1")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def prefect_server(home: Path, ui: bool = False) -> Iterator[str]:
    """Start a server with its database in `home`; yields its API URL once healthy; stops it after. With `ui`,
    the dashboard served with it talks to this server's port (by default its pages call 127.0.0.1:4200)."""
    port = free_port()
    env = dict(ENV, PREFECT_HOME=str(home))
    if ui:
        env["PREFECT_SERVER_UI_API_URL"] = f"http://127.0.0.1:{port}/api"
    env.pop("PREFECT_API_URL", None)
    server = subprocess.Popen([str(BIN / "prefect"), "server", "start", "--host", "127.0.0.1", "--port", str(port)],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    url = f"http://127.0.0.1:{port}/api"
    try:
        for _ in range(600):
            try:
                with urllib.request.urlopen(f"{url}/health", timeout=2):
                    break
            except OSError:
                assert server.poll() is None, "the Prefect server did not start"
                time.sleep(0.5)
        yield url
    finally:
        stop(server)


def stop(proc: subprocess.Popen) -> None:
    """End a process started in its own session, and its children."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
