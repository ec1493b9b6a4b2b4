"""One Prefect test server for all pytest-xdist workers of a run, instead of one per worker (each costs ~13 CPU s
of database migrations and imports, and up to a minute of waiting on a busy machine).

A worker whose collected tests use it launches it right after collection, under a file lock in a folder the
controller made for the run, so it boots while the workers run other tests; the fixture waits for its URL.
It is the server `prefect_test_harness` runs (the same uvicorn command, a throwaway SQLite database), under a
watchdog that ends it when the run's controller process is gone. The controller stops it at the end of the
run (`stop_shared_server`), so it outlives any one worker (one may finish while another still uses it).
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

STATE = "prefect-server.json"  # {"pgid": ...}: written when the server is launched
URL = "prefect-server.url"  # written by the watchdog once the server answers (FAILED if it gave up)

# The watchdog: picks a port, runs the server as its child (again on another port if uvicorn exits with 3, the
# port taken meanwhile), writes the URL once healthy (or FAILED), and ends the server when the controller
# (argv[1]) is gone or on SIGTERM; exits with the server's code.
WATCHDOG = """
import os, signal, socket, subprocess, sys, time, urllib.request
from pathlib import Path
owner, folder, cmd = int(sys.argv[1]), Path(sys.argv[2]), sys.argv[3:]
stopping = []
signal.signal(signal.SIGTERM, lambda *_: stopping.append(1))
def alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True
def healthy(url):
    try:
        with urllib.request.urlopen(url + "/health", timeout=2) as r:
            return r.status == 200
    except OSError:
        return False
def running():
    return server.poll() is None and not stopping and alive(owner)
for _ in range(5):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}/api"
    server = subprocess.Popen([c.replace("{port}", str(port)) for c in cmd])
    while running() and not healthy(url):
        time.sleep(0.2)
    if server.poll() != 3:
        break
if running():
    (folder / "url.tmp").write_text(url)
    os.replace(folder / "url.tmp", folder / "prefect-server.url")
else:
    (folder / "FAILED").write_text("")
while running():
    time.sleep(0.5)
if server.poll() is None:
    server.terminate()
    try:
        server.wait(timeout=30)
    except subprocess.TimeoutExpired:
        server.kill()
sys.exit(server.wait())
"""


def launch(folder: Path, owner_pid: int) -> None:
    """Start the run's server in the background unless a worker did already (call early: it boots while the
    workers run other tests). The watchdog gets its own session, so one killpg ends it and the server."""
    import prefect

    with open(folder / "prefect-server.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if (folder / STATE).exists():
            return
        env = {**os.environ, "PREFECT_UI_ENABLED": "0", "PREFECT__SERVER_EPHEMERAL": "1",
               "PREFECT__SERVER_FINAL": "1", "PREFECT_HOME": str(folder / "home"),
               "PREFECT_SERVER_DATABASE_CONNECTION_URL": f"sqlite+aiosqlite:///{folder / 'prefect-test.db'}"}
        env.pop("PREFECT_API_URL", None)
        cmd = [sys.executable, "-m", "uvicorn", "--app-dir", str(prefect.__module_path__.parent), "--factory",
               "prefect.server.api.server:create_app", "--host", "127.0.0.1", "--port", "{port}",
               "--log-level", "error", "--lifespan", "on"]  # what prefect_test_harness runs
        with open(folder / "server.log", "ab") as log:
            proc = subprocess.Popen([sys.executable, "-c", WATCHDOG, str(owner_pid), str(folder), *cmd], env=env,
                                    stdout=log, stderr=log, start_new_session=True)
        (folder / STATE).write_text(json.dumps({"pgid": proc.pid}))


def shared_server_url(folder: Path, owner_pid: int, timeout_s: float) -> str:
    """The API URL of the run's server (launched here if no worker has yet), once it answers."""
    launch(folder, owner_pid)
    deadline = time.monotonic() + timeout_s  # a bound on waiting, not a measured budget
    while time.monotonic() < deadline:
        if (folder / "FAILED").exists():
            break
        if (folder / URL).exists():
            url = (folder / URL).read_text()
            if _healthy(url):
                return url
        time.sleep(0.2)
    raise RuntimeError(f"the shared Prefect test server did not start (see {folder / 'server.log'})")


def _healthy(url: str) -> bool:
    try:
        with urllib.request.urlopen(f"{url}/health", timeout=2) as r:
            return r.status == 200
    except OSError:
        return False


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
