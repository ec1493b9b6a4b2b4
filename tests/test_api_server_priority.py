"""The ephemeral API server's threads run at a lower priority than the build (`nestcraft.api_server`)."""

from __future__ import annotations

import os
import subprocess
import sys
import types

import pytest

from nestcraft import api_server

pytestmark = pytest.mark.skipif(not hasattr(os, "setpriority") or not os.path.isdir("/proc/self/task"),
                                reason="per-thread priorities are Linux's")

THREADED_CHILD = ("import threading, time; [threading.Thread(target=time.sleep, args=(60,), daemon=True).start() "
                  "for _ in range(2)]; print('ready', flush=True); time.sleep(60)")


@pytest.fixture
def fake_server(monkeypatch):
    """A child process with three threads, registered as Prefect registers its ephemeral server."""
    child = subprocess.Popen([sys.executable, "-c", THREADED_CHILD], stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "ready"
    server = types.SimpleNamespace(server_process=child)
    module = types.SimpleNamespace(SubprocessASGIServer=types.SimpleNamespace(_instances={8123: server}))
    monkeypatch.setitem(sys.modules, "prefect.server.api.server", module)
    yield child
    child.kill()
    child.wait()


def test_every_thread_of_the_server_gets_the_niceness(fake_server):
    tids = sorted(int(t) for t in os.listdir(f"/proc/{fake_server.pid}/task"))
    assert len(tids) == 3
    base = os.getpriority(os.PRIO_PROCESS, os.getpid())
    assert all(os.getpriority(os.PRIO_PROCESS, t) == base for t in tids)
    assert api_server.ephemeral_server_pids() == [fake_server.pid]
    want = max(base, api_server.SERVER_NICENESS)
    changed = api_server.yield_to_work()
    assert sorted(changed) == (tids if base < api_server.SERVER_NICENESS else [])
    assert all(os.getpriority(os.PRIO_PROCESS, t) == want for t in tids)
    assert api_server.yield_to_work() == []  # already that nice: left as it is
    assert os.getpriority(os.PRIO_PROCESS, os.getpid()) == base  # the build itself is not slowed


def test_an_ended_server_or_none_is_left_alone(fake_server, monkeypatch):
    fake_server.kill()
    fake_server.wait()
    assert api_server.ephemeral_server_pids() == []
    assert api_server.yield_to_work() == []
    monkeypatch.delitem(sys.modules, "prefect.server.api.server")
    assert api_server.ephemeral_server_pids() == []  # Prefect's server module is never imported just to look
    assert "prefect.server.api.server" not in sys.modules
