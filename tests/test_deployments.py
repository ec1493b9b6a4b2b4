"""Deployments against a real Prefect server on 127.0.0.1: the served schedules (`python flows/deploy.py`) build
the catalog, and after one source file is edited the rebuild-on-change deployment rebuilds that entry alone; a
`prefect deploy` from infra/prefect.yaml run by a process work pool's worker completes."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .prefect_server import BIN, ENV, prefect_server, stop
from .tiny_catalog import write_mesh_pebble

pytestmark = pytest.mark.slow  # a server, a served process, a worker and five small builds (~4 min)

ROOT = Path(__file__).resolve().parents[1]
CANCELLED_TRIES = 3  # triggers of the on-change run that another run's slot may cancel
INTERVAL_S = 45  # the on-change schedule this test serves (the deployments' default is 120 s)


@pytest.fixture(scope="module")
def api(tmp_path_factory):
    with prefect_server(tmp_path_factory.mktemp("prefect")) as url:
        yield url


def _env(api: str, home: Path, **extra: str) -> dict[str, str]:
    env = dict(ENV, PREFECT_API_URL=api, PREFECT_HOME=str(home), **extra)
    env.pop("NESTCRAFT_RESULTS", None)
    return env


def _client(api: str):
    from prefect.settings import PREFECT_API_URL, temporary_settings

    return temporary_settings({PREFECT_API_URL: api})


def _runs(api: str, flow_name: str) -> list:
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowFilter, FlowFilterName

    with _client(api), get_client(sync_client=True) as client:
        return client.read_flow_runs(flow_filter=FlowFilter(name=FlowFilterName(any_=[flow_name])), limit=200)


def _rows(api: str, flow_run_id) -> list[dict]:
    """The on-change run's table artifact (the entries it rebuilt; none when nothing changed)."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import ArtifactFilter, ArtifactFilterFlowRunId

    with _client(api), get_client(sync_client=True) as client:
        found = client.read_artifacts(artifact_filter=ArtifactFilter(flow_run_id=ArtifactFilterFlowRunId(
            any_=[flow_run_id])))
    return [row for a in found if a.key == "catalog-changes" for row in
            (json.loads(a.data) if isinstance(a.data, str) else a.data)]


def _run_deployment(api: str, name: str, **parameters):
    from prefect.deployments import run_deployment

    with _client(api):
        return run_deployment(name, parameters=parameters or None, timeout=900)


def _wait_for_deployment(api: str, name: str, proc: subprocess.Popen) -> None:
    from prefect.client.orchestration import get_client

    for _ in range(240):
        assert proc.poll() is None, "the serving process ended"
        try:
            with _client(api), get_client(sync_client=True) as client:
                client.read_deployment_by_name(name)
            return
        except Exception:  # noqa: BLE001 - not registered yet
            time.sleep(1)
    raise AssertionError(f"{name} was never registered")


def _on_change_deployment(api: str):
    from prefect.client.orchestration import get_client

    with _client(api), get_client(sync_client=True) as client:
        deployment = client.read_deployment_by_name("catalog-on-change/served-catalog-on-change")
        return deployment, client.read_deployment_schedules(deployment.id)


def _pause(api: str, deployment_id) -> None:
    from prefect.client.orchestration import get_client

    with _client(api), get_client(sync_client=True) as client:
        client.pause_deployment(deployment_id)
    for _ in range(600):  # a run the schedule started before the pause finishes first (limit 1, CANCEL_NEW)
        if not any(r.state and (r.state.is_running() or r.state.is_pending())
                   for r in _runs(api, "catalog-on-change")):
            return
        time.sleep(1)
    raise AssertionError("a scheduled on-change run never finished")


def _run_on_change_alone(api: str, deployment_id):
    """Trigger the on-change deployment once no other run of it holds its single slot. The scheduler service
    may have computed an auto-scheduled run just before the pause and inserted it just after (the pause
    deletes only what exists), and such a run takes the slot: the trigger is then cancelled by the
    deployment's CANCEL_NEW limit, which is the deployment doing its job; the test triggers again."""
    from prefect.client.orchestration import get_client

    for _ in range(CANCELLED_TRIES):
        with _client(api), get_client(sync_client=True) as client:
            for r in _runs(api, "catalog-on-change"):
                if r.auto_scheduled and r.state and r.state.is_scheduled():
                    client.delete_flow_run(r.id)
        _pause(api, deployment_id)
        run = _run_deployment(api, "catalog-on-change/served-catalog-on-change")
        if not (run.state.is_cancelled() and "concurrency limit" in (run.state.message or "")):
            return run
    raise AssertionError(f"the on-change run was cancelled {CANCELLED_TRIES} times for its concurrency limit")


def test_served_deployments_build_and_rebuild_only_the_edited_entry(api, tmp_path):
    """The served on-change deployment carries the interval schedule; its runs are triggered here rather than
    waited for (Prefect's scheduler timing is Prefect's, and on a loaded CI machine it drifts by minutes)."""
    catalog = tmp_path / "catalog"
    write_mesh_pebble(catalog, "alpha")
    write_mesh_pebble(catalog, "beta")
    store, out = tmp_path / "store.zarr", tmp_path / "build"
    env = _env(api, tmp_path / "home", NESTCRAFT_CATALOG=str(catalog), NESTCRAFT_OUT=str(out),
               NESTCRAFT_STORE=str(store), NESTCRAFT_CHANGE_INTERVAL_S=str(INTERVAL_S), NESTCRAFT_WORKERS="1")
    log = open(tmp_path / "serve.log", "w")  # noqa: SIM115 - closed below
    served = subprocess.Popen([sys.executable, str(ROOT / "flows" / "deploy.py")], env=env, cwd=tmp_path,
                              stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        _wait_for_deployment(api, "catalog-on-change/served-catalog-on-change", served)
        deployment, schedules = _on_change_deployment(api)
        assert [s.schedule.interval.total_seconds() for s in schedules] == [INTERVAL_S]
        _pause(api, deployment.id)  # from here on only the runs this test starts
        run = _run_deployment(api, "build-catalog/served-catalog-hourly")
        assert run.state.is_completed(), (tmp_path / "serve.log").read_text()[-3000:]
        for name in ("alpha", "beta"):
            assert (out / name / f"{name}.pdf").exists()
        quiet = _run_on_change_alone(api, deployment.id)
        assert quiet.state.is_completed(), (tmp_path / "serve.log").read_text()[-3000:]
        assert _rows(api, quiet.id) == []  # nothing changed: nothing rebuilt
        edited = time.time()
        time.sleep(1)
        write_mesh_pebble(catalog, "beta", scale=(22.0, 15.0, 12.0))  # one source file's bytes change
        changed = _run_on_change_alone(api, deployment.id)
        assert changed.state.is_completed(), (tmp_path / "serve.log").read_text()[-3000:]
        rows = _rows(api, changed.id)
        assert [row["entry"] for row in rows] == ["beta"]  # alpha was never rebuilt
        assert "load[pebble]" in rows[0]["ran_steps"]  # from the new bytes
        later = [r.name for r in _runs(api, "build-model") if r.start_time and r.start_time.timestamp() > edited]
        assert later and all(name.startswith("beta @") for name in later)
    finally:
        stop(served)
        log.close()


def test_prefect_deploy_from_infra_yaml_runs_on_a_process_worker(api, tmp_path):
    entry = write_mesh_pebble(tmp_path / "catalog", "gamma")
    env = _env(api, tmp_path / "home")
    prefect = str(BIN / "prefect")
    subprocess.run([prefect, "work-pool", "create", "nestcraft-local", "--type", "process"], env=env, cwd=ROOT,
                   check=True, capture_output=True)
    deployed = subprocess.run([prefect, "--no-prompt", "deploy", "--prefect-file", "infra/prefect.yaml", "--name",
                               "model"], env=env, cwd=ROOT, capture_output=True, text=True)
    assert deployed.returncode == 0, deployed.stdout[-2000:] + deployed.stderr[-2000:]
    log = open(tmp_path / "worker.log", "w")  # noqa: SIM115 - closed below
    worker = subprocess.Popen([prefect, "worker", "start", "--pool", "nestcraft-local"], env=env, cwd=ROOT,
                              stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        run = _run_deployment(api, "build-model/model", entry_path=str(entry), out_dir=str(tmp_path / "out"),
                              store_url=str(tmp_path / "store.zarr"), workers=1)
        assert run.state.is_completed(), (tmp_path / "worker.log").read_text()[-3000:]
        assert (tmp_path / "out" / "gamma.pdf").read_bytes().startswith(b"%PDF")
        assert run.name.startswith("gamma @")
    finally:
        stop(worker)
        log.close()
