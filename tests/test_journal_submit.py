"""`Journal.submit` / `collect`: a step call started without waiting for it, so that the flow can start what
does not depend on it; a failure rolls back what every call wrote, the ones still running included."""

from __future__ import annotations

import time

import numpy as np
import pytest
import xarray as xr
from prefect import flow

from nestcraft.caching import Journal, step_task
from nestcraft.errors import NestingError
from nestcraft.store import Store
from nestcraft.workers import step_workers


@step_task("probe-write", version="1")
def write_after(name: str, seconds: float, store_url: str) -> dict:
    """Write one artifact after `seconds` (a slow call that is still running when another fails)."""
    time.sleep(seconds)
    ref, created = Store(store_url).put("probe", xr.Dataset({"x": ("i", np.arange(3.0))}, attrs={"name": name}))
    return {"ref": ref, "created": [ref] if created else []}


@step_task("probe-fail", version="1")
def fail_now(name: str, store_url: str) -> dict:
    raise NestingError(f"{name} cannot be nested", f"probe {name}")


@flow(name="journal-submit-probe")
def _overlapping(store_url: str, workers: int, fail: bool) -> tuple[list[tuple[str, str]], list[str]]:
    store = Store(store_url)
    journal = Journal(store)
    with step_workers(workers):
        try:
            slow = journal.submit(write_after, "slow", name="slow", seconds=1.0, store_url=store_url)
            if fail:
                journal.collect(journal.submit(fail_now, "bad", name="bad", store_url=store_url))
            quick = journal.run(write_after, "quick", name="quick", seconds=0.0, store_url=store_url)
            slow_result = journal.collect(slow)
        except BaseException:
            journal.rollback()
            raise
    assert quick["ref"] != slow_result["ref"]
    return [(r.step, r.label) for r in journal.records], store.refs()


@pytest.mark.parametrize("workers", [1, 2])
def test_a_submitted_call_is_collected_later_and_recorded_when_collected(prefect_harness, tmp_path, workers):
    records, refs = _overlapping(str(tmp_path / "store.zarr"), workers, fail=False)
    serial = [("probe-write", "slow"), ("probe-write", "quick")]  # one worker: run when submitted
    assert records == (serial if workers == 1 else serial[::-1])
    assert len([r for r in refs if r.startswith("probe/")]) == 2


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failure_rolls_back_the_calls_still_running(prefect_harness, tmp_path, workers):
    store_url = str(tmp_path / "store.zarr")
    with pytest.raises(NestingError, match="bad cannot be nested"):
        _overlapping(store_url, workers, fail=True)
    assert [r for r in Store(store_url).refs() if r.startswith("probe/")] == []  # the slow call's artifact too


@flow(name="journal-submit-order-probe")
def _ordered(store_url: str, labels: list[str]) -> list[str]:
    """Submit one write per label with 2 workers; the order in which their bodies were queued for the workers."""
    from nestcraft import workers

    sent: list[str] = []
    real = workers.StepPool.send

    def noted(self, fn, *args):
        if args and isinstance(args[-1], dict) and "name" in args[-1]:
            sent.append(args[-1]["name"])
        return real(self, fn, *args)

    workers.StepPool.send = noted
    try:
        journal = Journal(Store(store_url))
        with step_workers(2):
            journal.collect_all(journal.submit_all(write_after, {
                name: dict(name=name, seconds=0.0, store_url=store_url) for name in labels}))
    finally:
        workers.StepPool.send = real
    return sent


def test_the_items_are_queued_in_order(prefect_harness, tmp_path):
    """The items are queued for the workers in the flow's order (the largest first); Prefect's threads would
    send them in any order."""
    labels = [f"item-{k}" for k in range(6)]
    for round_ in range(3):
        assert _ordered(str(tmp_path / f"store-{round_}.zarr"), labels) == labels
