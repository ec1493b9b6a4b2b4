"""The local Dask cluster of the catalog flow closes its worker processes with a longer allowance than
distributed's default (which raised TimeoutError at the end of a finished run on a loaded machine)."""

from __future__ import annotations

import os

import pytest
from distributed import LocalCluster, Nanny
from distributed.utils import import_term

from nestcraft.flows.dask_nanny import CLOSE_S, PatientNanny
from nestcraft.flows.deploy import dask_runner

pytestmark = pytest.mark.slow  # a Dask cluster's start and close (~5 s)


def test_the_catalog_flows_local_cluster_closes_its_workers_with_the_longer_allowance(monkeypatch):
    kwargs = dask_runner(n_workers=1).cluster_kwargs
    assert import_term(kwargs["worker_class"]) is PatientNanny
    asked: list[float] = []
    kill = Nanny.kill

    async def recording_kill(self, timeout: float = 5, **rest):
        asked.append(timeout)
        return await kill(self, timeout=timeout, **rest)

    monkeypatch.setattr(Nanny, "kill", recording_kill)
    environ = dict(os.environ)  # a nanny sets OMP_NUM_THREADS=1 and others in this process before it spawns
    cluster = LocalCluster(**{**kwargs, "n_workers": 1})
    try:
        assert [type(w) for w in cluster.workers.values()] == [PatientNanny]
        pid = next(iter(cluster.workers.values())).process.pid
    finally:
        cluster.close()
        os.environ.clear()
        os.environ.update(environ)
    assert asked == [CLOSE_S] and CLOSE_S > 5  # distributed's own default is 5
    assert str(cluster.status) == "Status.closed"
    assert not _alive(pid)  # the worker process was joined


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True
