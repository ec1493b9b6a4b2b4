"""Deployment entry points: the catalog flow on Dask, the rebuild-on-change check, and `serve()`.

`infra/prefect.yaml` names these as `flows/<file>.py:<flow>` for `prefect deploy` (deployments `catalog-hourly`,
`catalog-on-change`, `catalog-nightly-dask`, `model`); `python flows/deploy.py` serves the same schedules from
this process without a work pool, under other names (`served-...`), so both can be used against one server.

The Dask scheduler's address is read when a run starts, never when deploying: the flow's `dask_address`
parameter, else the Prefect Variable `nestcraft-dask-address`, else `$NESTCRAFT_DASK_ADDRESS` in the run's
environment, else a local cluster of single-threaded processes.
"""

from __future__ import annotations

import os
from datetime import timedelta

from prefect import flow, get_run_logger

from nestcraft.flows.build import build_model
from nestcraft.flows.catalog import build_catalog, rebuild_changed
from nestcraft.settings import default_store
from nestcraft.store import absolute_url

DASK_VARIABLE = "nestcraft-dask-address"
PATIENT_NANNY = "nestcraft.flows.dask_nanny.PatientNanny"  # the local cluster's nanny, by import path
CHANGE_INTERVAL_S = 120  # the rebuild-on-change check: a changed source is rebuilt within about 2 minutes


def dask_runner(address: str | None = None, n_workers: int = 2):
    """Prefect's Dask task runner: an existing scheduler (`address`, else `$NESTCRAFT_DASK_ADDRESS`), or a local
    cluster of `n_workers` single-threaded processes."""
    from prefect_dask import DaskTaskRunner

    address = address or os.environ.get("NESTCRAFT_DASK_ADDRESS")
    if address:
        return DaskTaskRunner(address=address)
    return DaskTaskRunner(cluster_kwargs={"n_workers": n_workers, "threads_per_worker": 1, "processes": True,
                                          "dashboard_address": None, "worker_class": PATIENT_NANNY})


def catalog_on_dask(address: str | None = None, n_workers: int = 2):
    """The catalog flow with whole models spread over Dask workers."""
    return build_catalog.with_options(name="build-catalog-on-dask", task_runner=dask_runner(address, n_workers))


def resolve_dask_address(explicit: str | None = None) -> str | None:
    """The scheduler to use, looked up now (at run time): `explicit`, the Prefect Variable, the environment."""
    if explicit:
        return explicit
    try:
        from prefect.variables import Variable

        value = Variable.get(DASK_VARIABLE, default=None)
    except Exception:  # noqa: BLE001 - no API or no such variable: the environment decides
        value = None
    return str(value) if value else os.environ.get("NESTCRAFT_DASK_ADDRESS") or None


@flow(name="build-catalog-dask")
def build_catalog_dask(catalog_dir: str = "catalog", out_root: str = "build", store_url: str | None = None,
                       names: list[str] | None = None, force: bool = False, dask_address: str | None = None,
                       n_workers: int = 2) -> list[dict]:
    """The catalog flow on Dask, its scheduler resolved when this run starts (`resolve_dask_address`)."""
    address = resolve_dask_address(dask_address)
    get_run_logger().info("Dask: %s", address or f"a local cluster of {n_workers} processes")
    return catalog_on_dask(address, n_workers)(catalog_dir, out_root, store_url, names, force)


def served_deployments() -> list:
    """What `python flows/deploy.py` serves: the catalog in `$NESTCRAFT_CATALOG` (default `catalog`) built
    into `$NESTCRAFT_OUT` (default `build`) and the default store, hourly (`$NESTCRAFT_CRON`), on change
    (every `$NESTCRAFT_CHANGE_INTERVAL_S` seconds, default 120) and nightly on Dask; plus one model on demand."""
    params = {"catalog_dir": os.path.abspath(os.environ.get("NESTCRAFT_CATALOG", "catalog")),
              "out_root": absolute_url(os.environ.get("NESTCRAFT_OUT", "build")),
              "store_url": absolute_url(default_store())}
    interval = float(os.environ.get("NESTCRAFT_CHANGE_INTERVAL_S") or CHANGE_INTERVAL_S)
    return [
        build_catalog.to_deployment(name="served-catalog-hourly", cron=os.environ.get("NESTCRAFT_CRON", "0 * * * *"),
                                    parameters=params),
        rebuild_changed.to_deployment(name="served-catalog-on-change", interval=timedelta(seconds=interval),
                                      parameters=params, concurrency_limit=_one_at_a_time()),
        build_catalog_dask.to_deployment(name="served-catalog-nightly-dask", cron="30 2 * * *",
                                         parameters={**params, "force": True}),
        build_model.to_deployment(name="served-model"),
    ]


def _one_at_a_time():
    """At most one on-change run at a time; a check that comes due while one is still building is cancelled
    (on a busy machine a rebuild outlasts the interval, and piled-up runs would rebuild the same entry)."""
    from prefect.client.schemas.objects import ConcurrencyLimitConfig, ConcurrencyLimitStrategy

    return ConcurrencyLimitConfig(limit=1, collision_strategy=ConcurrencyLimitStrategy.CANCEL_NEW)


__all__ = ["build_model", "build_catalog", "build_catalog_dask", "rebuild_changed", "catalog_on_dask",
           "dask_runner", "resolve_dask_address", "served_deployments"]


if __name__ == "__main__":  # serve the schedules: only entries whose inputs changed are rebuilt
    from prefect import serve

    serve(*served_deployments())
