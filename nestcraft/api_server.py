"""The ephemeral Prefect API server runs behind the work, not beside it.

With no API configured, Prefect serves a flow from a temporary server in a child process (uvicorn and SQLite).
In a build it records every task run's states, events and logs: about 4 CPU s of a Colin27 build, on 2 cores
that the worker processes keep 90 % busy. None of it is on the build's path (task runs report their states as
events and do not wait for the server), so the server is given a lower scheduling priority: it takes the CPU
the work leaves, catches up in the build's gaps, and still records every run for the dashboard.

A server the user runs (`prefect server start`, `PREFECT_API_URL`) is not a child of the build and is left as it is.
"""

from __future__ import annotations

import os
import sys

SERVER_NICENESS = 10  # added to the ephemeral server's niceness (Linux: 10 gives it ~1/10 of a busy core's share)


def ephemeral_server_pids() -> list[int]:
    """Process ids of the ephemeral API servers this process started and that still run (none without one)."""
    server_module = sys.modules.get("prefect.server.api.server")  # never imported just to look
    if server_module is None:
        return []
    servers = getattr(getattr(server_module, "SubprocessASGIServer", None), "_instances", {}) or {}
    pids = []
    for server in list(servers.values()):
        process = getattr(server, "server_process", None)
        if process is not None and process.poll() is None:
            pids.append(int(process.pid))
    return pids


def yield_to_work(niceness: int = SERVER_NICENESS) -> list[int]:
    """Give the running ephemeral servers' threads at least `niceness` (a thread already that nice is left);
    returns the thread ids changed. Where priorities cannot be set (no `os.setpriority`, no permission) nothing
    changes: the build is only slower."""
    changed = []
    if not hasattr(os, "setpriority"):
        return changed
    for pid in ephemeral_server_pids():
        for tid in _threads(pid):
            try:
                if os.getpriority(os.PRIO_PROCESS, tid) < niceness:
                    os.setpriority(os.PRIO_PROCESS, tid, niceness)
                    changed.append(tid)
            except OSError:  # noqa: PERF203 - gone meanwhile, or not ours to change
                continue
    return changed


def _threads(pid: int) -> list[int]:
    """The thread ids of a process: Linux sets a priority per thread, and the server's database thread is
    already running (threads started later inherit the main thread's)."""
    try:
        return sorted(int(t) for t in os.listdir(f"/proc/{pid}/task"))
    except OSError:
        return [pid]
