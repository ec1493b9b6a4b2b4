"""One Prefect test server for all pytest-xdist workers of a run, instead of one per worker (each costs ~13 CPU s
of database migrations and imports, and up to a minute of waiting on a busy machine).

The first worker that needs it starts it, under a file lock in a folder the controller made for the run, and
records its URL there; the other workers read the URL. It is the server `prefect_test_harness` runs (the
same uvicorn command, a throwaway SQLite database), started through a watchdog that ends it when the run's
controller process is gone. The controller stops it at the end of the run (`stop_shared_server`), so it
outlives any one worker (a worker may finish its last tests while another still uses the server).
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

STATE = "prefect-server.json"
UVICORN_PORT_IN_USE = 3  # uvicorn's exit code when the port was taken meanwhile

# Runs the server as its child; ends it when the controller (argv[1]) is gone, or on SIGTERM; exits with its code.
WATCHDOG = """
import os, signal, subprocess, sys, time
owner, cmd = int(sys.argv[1]), sys.argv[2:]
server = subprocess.Popen(cmd)
signal.signal(signal.SIGTERM, lambda *_: server.terminate())
def alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True
while server.poll() is None and alive(owner):
    time.sleep(1.0)
if server.poll() is None:
    server.terminate()
    try:
        server.wait(timeout=30)
    except subprocess.TimeoutExpired:
        server.kill()
sys.exit(server.wait())
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _healthy(url: str) -> bool:
    try:
        with urllib.request.urlopen(f"{url}/health", timeout=2) as r:
            return r.status == 200
    except OSError:
        return False


def _start(folder: Path, owner_pid: int, timeout_s: float) -> dict:
    """Start the server and its watchdog (own session, so one killpg ends both); wait until healthy."""
    import prefect

    env = {**os.environ, "PREFECT_UI_ENABLED": "0", "PREFECT__SERVER_EPHEMERAL": "1", "PREFECT__SERVER_FINAL": "1",
           "PREFECT_HOME": str(folder / "home"),
           "PREFECT_SERVER_DATABASE_CONNECTION_URL": f"sqlite+aiosqlite:///{folder / 'prefect-test.db'}"}
    env.pop("PREFECT_API_URL", None)
    log = open(folder / "server.log", "ab")  # noqa: SIM115 (kept open by the child)
    for _ in range(5):  # a new port when another process took it between the probe and uvicorn's bind
        port = _free_port()
        cmd = [sys.executable, "-m", "uvicorn", "--app-dir", str(prefect.__module_path__.parent), "--factory",
               "prefect.server.api.server:create_app", "--host", "127.0.0.1", "--port", str(port),
               "--log-level", "error", "--lifespan", "on"]
        proc = subprocess.Popen([sys.executable, "-c", WATCHDOG, str(owner_pid), *cmd], env=env, stdout=log,
                                stderr=log, start_new_session=True)
        url = f"http://127.0.0.1:{port}/api"
        deadline = time.monotonic() + timeout_s  # a bound on waiting, not a measured budget
        while proc.poll() is None and time.monotonic() < deadline and not _healthy(url):
            time.sleep(0.2)
        if proc.poll() == UVICORN_PORT_IN_USE:
            continue
        if proc.poll() is None and _healthy(url):
            return {"url": url, "pgid": proc.pid}
        stop({"pgid": proc.pid})
        raise RuntimeError(f"the shared Prefect test server did not start (see {folder / 'server.log'})")
    raise RuntimeError("the shared Prefect test server found no free port in 5 tries")


def shared_server_url(folder: Path, owner_pid: int, timeout_s: float) -> str:
    """The API URL of the run's server, started here if no worker has started it yet."""
    with open(folder / "prefect-server.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        state = folder / STATE
        if state.exists():
            return json.loads(state.read_text())["url"]
        info = _start(folder, owner_pid, timeout_s)
        state.write_text(json.dumps(info))
        return info["url"]


def stop(info: dict, timeout_s: float = 60.0) -> None:
    """End the watchdog's process group (the watchdog and the server) and wait until it is gone."""
    pgid = int(info["pgid"])
    try:
        os.killpg(pgid, signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            os.killpg(pgid, 0)  # raises once no process of the group is left
            time.sleep(0.2)
        os.killpg(pgid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def stop_shared_server(folder: Path) -> None:
    """At the end of the run (controller): stop the server if a worker started one; remove the folder."""
    state = folder / STATE
    if state.exists():
        stop(json.loads(state.read_text()))
    shutil.rmtree(folder, ignore_errors=True)


def drain_client_workers() -> None:
    """Send this process's pending run logs and events to the server (what `prefect_test_harness` does on exit)."""
    import inspect

    from prefect.events.worker import EventsWorker
    from prefect.logging.handlers import APILogWorker
    from prefect.utilities.asyncutils import run_coro_as_sync

    async def drain() -> None:
        try:
            result = APILogWorker.instance().drain()
            if inspect.isawaitable(result):
                await result
        except RuntimeError:  # never started
            pass
        result = EventsWorker.drain_all()
        if inspect.isawaitable(result):
            await result

    run_coro_as_sync(drain())
