"""A Dask nanny for the local cluster that gives its worker process longer to end when the cluster closes.

distributed's nanny allows a worker process 4 s to stop and 5 s to be joined after a kill, then raises
TimeoutError. On a loaded machine that raised at the end of a finished catalog run, and it leaves the cluster
'closing' for good (a second close waits forever). `flows/deploy.py` names this class by its import path, so
the deployments import no Dask until a local cluster is made.
"""

from __future__ import annotations

from typing import Literal

from distributed import Nanny

CLOSE_S = 30.0  # a worker process's graceful stop gets 0.8 x this, then it is killed and joined within this


class PatientNanny(Nanny):
    """`Nanny` whose close allows at least `CLOSE_S` (the cluster asks for the default 5 s)."""

    async def close(self, timeout: float = CLOSE_S, reason: str = "nanny-close") -> Literal["OK"]:
        return await super().close(timeout=max(timeout, CLOSE_S), reason=reason)
