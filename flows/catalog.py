"""The catalog flow: rebuild every entry of a catalog folder whose inputs changed since its last build.

An entry's fingerprint is the hash of its YAML, the bytes of every source file it names and the nestcraft
version; an entry whose fingerprint matches its latest build manifest (and whose outputs still exist in the
asked output folder) is skipped without touching Prefect's cache at all. Changed entries are built as tasks,
so a Dask task runner spreads whole models over the worker processes of a cluster (see infra/README.md). On
the default thread runner the entries are built one after the other, sharing one pool of `workers` processes
for their steps' numerics: a build also runs native code in its own thread (the texture check's ray casts, the
EGL previews), and native libraries never run in two threads of one process.

Across machines: entries, the output root and the store go to the tasks as absolute paths or URLs (a Dask
worker runs in its own working directory), every build writes its outputs under `out_root` (a folder every
machine sees, or the store's URL), and the step cache lives with the store (`nestcraft.settings.results_dir`),
so a worker on another host with an empty `PREFECT_HOME` finds a warm store's steps cached.
"""

from __future__ import annotations

from pathlib import Path

from prefect import flow, get_run_logger, task
from prefect.artifacts import create_table_artifact
from prefect.context import FlowRunContext
from prefect.task_runners import ThreadPoolTaskRunner

from nestcraft.catalog import load_entry
from nestcraft.errors import NestcraftError
from nestcraft.settings import default_store
from nestcraft.sources import entry_fingerprint
from nestcraft.store import Store, absolute_url
from nestcraft.workers import step_workers


@task(name="build-entry", cache_policy=None)
def build_entry(entry_path: str, out_root: str, store_url: str, workers: int | None = None) -> dict:
    """Build one entry: the model flow runs nested in this task (so a Dask runner can place it)."""
    from nestcraft.flows.build import build_model

    entry = load_entry(entry_path)
    result = build_model(entry_path, f"{out_root.rstrip('/')}/{entry.name}", store_url, workers)
    return {"entry": entry.name, "steps": len(result.records), "ran": len(result.executed),
            "out_dir": str(result.out_dir), "ran_steps": [f"{r.step}[{r.label}]" for r in result.executed]}


def catalog_entries(catalog_dir: str | Path, names: list[str] | None = None) -> list[Path]:
    """The entry files of a catalog folder (only those named `names`, if given), sorted.

    Raises NestcraftError (exit 2) for a missing folder, a folder without entries or an unknown name."""
    folder = Path(catalog_dir)
    if not folder.is_dir():
        raise NestcraftError("catalog folder not found" if not folder.exists() else "not a folder", str(folder))
    paths = sorted(folder.glob("*.yaml"))
    if not paths:
        raise NestcraftError("no catalog entries (*.yaml) in this folder", str(folder))
    if not names:
        return paths
    by_name = {load_entry(p).name: p for p in paths}
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise NestcraftError(f"no entry named {', '.join(map(repr, unknown))} (entries: {', '.join(sorted(by_name))})",
                             str(folder))
    return [p for n, p in sorted(by_name.items(), key=lambda kv: kv[1]) if n in names]


def stale_entries(catalog_dir: Path, store: Store, names: list[str] | None = None,
                  out_root: str | Path | None = None) -> tuple[list[Path], list[str]]:
    """Entries to rebuild (changed, never built, outputs gone, or last built into another folder than
    `<out_root>/<entry>`) and the names of those that are up to date."""
    manifests = store.manifests()
    todo, fresh = [], []
    for path in catalog_entries(catalog_dir, names):
        entry = load_entry(path)
        doc = manifests.get(entry.name, {})
        outputs_ok = all(Path(f).exists() for f in doc.get("files", [])) and doc.get("files")
        same_out = out_root is None or (doc.get("out_dir") is not None
                                        and Path(doc["out_dir"]).resolve() == (Path(out_root) / entry.name).resolve())
        if doc.get("fingerprint") == entry_fingerprint(path) and outputs_ok and same_out:
            fresh.append(entry.name)
        else:
            todo.append(path)
    return todo, fresh


@flow(name="build-catalog")
def build_catalog(catalog_dir: str = "catalog", out_root: str = "build", store_url: str | None = None,
                  names: list[str] | None = None, force: bool = False, workers: int | None = None) -> list[dict]:
    """Rebuild the entries of a catalog folder that changed; summary as a table artifact in the dashboard."""
    logger = get_run_logger()
    store = Store(store_url or default_store())  # its URL is absolute
    out_root = absolute_url(out_root)
    if force:
        todo, fresh = catalog_entries(catalog_dir, names), []
    else:
        todo, fresh = stale_entries(Path(catalog_dir), store, names, out_root)
    for name in fresh:
        logger.info("%s is up to date; skipped", name)
    with step_workers(workers):
        context = FlowRunContext.get()
        if not isinstance(context.task_runner if context else None, ThreadPoolTaskRunner):  # processes
            rows = [f.result() for f in build_entry.map([str(p.resolve()) for p in todo], out_root, store.url,
                                                         workers)]
        else:
            rows = [build_entry(str(p.resolve()), out_root, store.url, workers) for p in todo]
    rows += [{"entry": n, "steps": 0, "ran": 0, "out_dir": "(up to date)"} for n in fresh]
    create_table_artifact(key="catalog-build", table=rows, description="nestcraft catalog build")
    return rows


@flow(name="catalog-on-change")
def rebuild_changed(catalog_dir: str = "catalog", out_root: str = "build", store_url: str | None = None,
                    workers: int | None = None) -> list[dict]:
    """The short-interval check of the rebuild-on-change deployments: compare every entry's fingerprint (YAML
    and source bytes) with its last build manifest, and build only the entries that changed (or whose outputs
    are gone); when nothing changed, nothing is built and the run ends in about a second."""
    logger = get_run_logger()
    store = Store(store_url or default_store())
    todo, fresh = stale_entries(Path(catalog_dir), store, None, absolute_url(out_root))
    if not todo:
        logger.info("no catalog entry changed (%d up to date)", len(fresh))
        return []
    names = [load_entry(p).name for p in todo]
    logger.info("changed: %s; rebuilding only those", ", ".join(names))
    rows = build_catalog(catalog_dir, out_root, store.url, names=names, workers=workers)
    create_table_artifact(key="catalog-changes", table=rows, description="entries rebuilt because they changed")
    return rows
