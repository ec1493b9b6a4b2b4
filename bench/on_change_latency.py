"""How soon the served `catalog-on-change` deployment rebuilds an edited entry, left to Prefect's own scheduler.

Usage: `.venv/bin/python bench/on_change_latency.py [--interval-s 45] [--edits 2]`. A loopback
`prefect server start`, `flows/deploy.py` serving the deployments over a two-entry mesh catalog (built once by
the hourly deployment), then per edit: one source file's bytes change, and the script waits, without starting
any run itself, for the scheduled on-change run that rebuilds that entry. Prints per edit the seconds from the
edit to that build's start and end, and which entries the run rebuilt (only the edited one is expected). The
test suite triggers these runs itself (tests/test_deployments.py); this measures the scheduler's part.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.prefect_server import prefect_server, stop  # noqa: E402
from tests.test_deployments import _env, _rows, _run_deployment, _runs, _wait_for_deployment  # noqa: E402
from tests.tiny_catalog import write_mesh_pebble  # noqa: E402


def say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--interval-s", type=int, default=45, help="the on-change schedule's interval")
    parser.add_argument("--edits", type=int, default=2, help="how many edits to time")
    parser.add_argument("--timeout-s", type=int, default=900, help="give up on one edit after this long")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp_name, prefect_server(Path(tmp_name) / "prefect") as api:
        tmp = Path(tmp_name)
        catalog = tmp / "catalog"
        write_mesh_pebble(catalog, "alpha")
        write_mesh_pebble(catalog, "beta")
        env = _env(api, tmp / "home", NESTCRAFT_CATALOG=str(catalog), NESTCRAFT_OUT=str(tmp / "build"),
                   NESTCRAFT_STORE=str(tmp / "store.zarr"), NESTCRAFT_CHANGE_INTERVAL_S=str(args.interval_s),
                   NESTCRAFT_WORKERS="1")
        with open(tmp / "serve.log", "w") as log:
            served = subprocess.Popen([sys.executable, str(ROOT / "flows" / "deploy.py")], env=env, cwd=tmp,
                                      stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
            try:
                _wait_for_deployment(api, "catalog-on-change/served-catalog-on-change", served)
                os.environ["PREFECT_API_URL"] = api
                first = _run_deployment(api, "build-catalog/served-catalog-hourly")
                say(f"first build of both entries: {first.state_name}")
                for k in range(args.edits):
                    time.sleep(args.interval_s)  # let a quiet check pass first
                    edited = time.time()
                    write_mesh_pebble(catalog, "beta", scale=(22.0 + k, 15.0, 12.0))
                    found = None
                    while found is None and time.time() - edited < args.timeout_s:
                        time.sleep(2)
                        for run in _runs(api, "catalog-on-change"):
                            if (run.start_time and run.start_time.timestamp() > edited and run.state
                                    and run.state.is_final() and _rows(api, run.id)):
                                found = run
                    if found is None:
                        say(f"edit {k + 1}: no scheduled rebuild within {args.timeout_s} s")
                        return 1
                    rows = _rows(api, found.id)
                    start = found.start_time.timestamp() - edited
                    end = found.end_time.timestamp() - edited
                    say(f"edit {k + 1}: scheduled run '{found.name}' started {start:.0f} s after the edit, "
                        f"finished {end:.0f} s after it; rebuilt {[r['entry'] for r in rows]} "
                        f"(interval {args.interval_s} s)")
            finally:
                stop(served)
    return 0


if __name__ == "__main__":
    sys.exit(main())
