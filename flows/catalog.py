"""The catalog flow: rebuild every entry of a catalog folder whose inputs changed since its last build.

An entry's fingerprint is the hash of its YAML, the bytes of every source file it names and the nestcraft
version; an entry whose fingerprint matches its latest build manifest (and whose outputs still exist) is
skipped without touching Prefect's cache at all. Changed entries are built as tasks, so a Dask task runner
spreads whole models over the workers of a cluster (see infra/README.md). On the default thread runner the
entries share one pool of `workers` processes for their steps' numerics; with one worker they are built one
after the other (native libraries never run in two threads of one process).
"""

from __future__ import annotations

from pathlib import Path

from prefect import flow, get_run_logger, task
from prefect.artifacts import create_table_artifact
from prefect.context import FlowRunContext
from prefect.task_runners import ThreadPoolTaskRunner

from nestcraft.catalog import load_entry
from nestcraft.settings import default_store
from nestcraft.sources import entry_fingerprint
from nestcraft.store import Store
from nestcraft.workers import parallel, step_workers


@task(name="build-entry", cache_policy=None)
def build_entry(entry_path: str, out_root: str, store_url: str, workers: int | None = None) -> dict:
    """Build one entry: the model flow runs nested in this task (so a Dask runner can place it)."""
    from nestcraft.flows.build import build_model

    entry = load_entry(entry_path)
    result = build_model(entry_path, str(Path(out_root) / entry.name), store_url, workers)
    return {"entry": entry.name, "steps": len(result.records), "ran": len(result.executed),
            "out_dir": str(result.out_dir)}


def stale_entries(catalog_dir: Path, store: Store, names: list[str] | None = None) -> tuple[list[Path], list[str]]:
    """Entries to rebuild (changed or never built) and the names of those that are up to date."""
    manifests = store.manifests()
    todo, fresh = [], []
    for path in sorted(Path(catalog_dir).glob("*.yaml")):
        entry = load_entry(path)
        if names and entry.name not in names:
            continue
        doc = manifests.get(entry.name, {})
        outputs_ok = all(Path(f).exists() for f in doc.get("files", [])) and doc.get("files")
        if doc.get("fingerprint") == entry_fingerprint(path) and outputs_ok:
            fresh.append(entry.name)
        else:
            todo.append(path)
    return todo, fresh


@flow(name="build-catalog")
def build_catalog(catalog_dir: str = "catalog", out_root: str = "build", store_url: str | None = None,
                  names: list[str] | None = None, force: bool = False, workers: int | None = None) -> list[dict]:
    """Rebuild the entries of a catalog folder that changed; summary as a table artifact in the dashboard."""
    logger = get_run_logger()
    store = Store(store_url or default_store())
    if force:
        todo = [p for p in sorted(Path(catalog_dir).glob("*.yaml")) if not names or load_entry(p).name in names]
        fresh: list[str] = []
    else:
        todo, fresh = stale_entries(Path(catalog_dir), store, names)
    for name in fresh:
        logger.info("%s is up to date; skipped", name)
    with step_workers(workers):
        context = FlowRunContext.get()
        if parallel() or not isinstance(context.task_runner if context else None, ThreadPoolTaskRunner):
            rows = [f.result() for f in build_entry.map([str(p) for p in todo], out_root, store.url, workers)]
        else:
            rows = [build_entry(str(p), out_root, store.url, workers) for p in todo]
    rows += [{"entry": n, "steps": 0, "ran": 0, "out_dir": "(up to date)"} for n in fresh]
    create_table_artifact(key="catalog-build", table=rows, description="nestcraft catalog build")
    return rows
