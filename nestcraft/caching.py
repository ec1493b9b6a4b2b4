"""Content-hash caching for pipeline steps, on Prefect 3's real cache.

A step's cache key is the hash of (its input artifacts' content, its parameters, its code version):
- input artifacts are passed as refs `"<step>/<content hash>"`, so the ref *is* the content hash;
- input files are hashed by their bytes (a path string alone would hide edits);
- the code version is the step's `VERSION` string plus a hash of the source of its module and of the
  nestcraft modules it imports (the orchestration modules excepted: they decide when a step runs, not what
  it computes).
Prefect's default policy includes the run id (nothing cached across runs), so it is replaced by
`cache_key_fn`. Results are persisted as JSON (small dicts of refs and figures), never pickled, with the store
(`<store>/_results`, or `$NESTCRAFT_RESULTS`): any process that sees the store sees its cache. Where the store
lies is no part of a key (a ref names content, wherever it is kept); a cached result whose artifacts are missing
from the build's store is run again.

A step (`Step`, made by `step_task`) imports no Prefect: its Prefect task is built at its first use in a flow,
and `call_cached` runs it outside any flow through the same key and the same JSON result record, written as
Prefect writes it (`nestcraft.records`), so `nestcraft unfold` imports no Prefect and a later flow or build
finds its steps cached.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.machinery
import importlib.util
import inspect
import json
import os
import sys
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from nestcraft.hashing import canonical_json, file_digest
from nestcraft.progress import report
from nestcraft.records import PrefectEncoded, read_record, write_record
from nestcraft.results import StepRecord
from nestcraft.settings import results_dir
from nestcraft.workers import parallel, pop_seconds, run_step, wait_queued

__all__ = ["Journal", "Step", "StepRecord", "call_cached", "code_version", "result_refs", "result_storage",
           "step_key", "step_task"]

if TYPE_CHECKING:
    from nestcraft.store import Store

# Modules that decide when and where a step runs, never what it computes: left out of code versions, so
# editing the scheduling or the progress display re-runs nothing.
ORCHESTRATION = frozenset({"nestcraft.caching", "nestcraft.progress", "nestcraft.records", "nestcraft.settings",
                           "nestcraft.workers"})


# CPython 3.11's `ast.parse` is not thread-safe ("SystemError: AST constructor recursion depth mismatch"):
# the first keys of a mapped step are computed in several threads at once, and Prefect treats a key function
# that raises as "no cache" (the result is never persisted, so that item re-ran on every build: Colin27's
# `load[temporal-lobe]`). Code versions are therefore computed under one lock, once per step.
_CODE_LOCK = threading.Lock()


def code_version(fn: Callable, version: str) -> str:
    """`version` plus a short hash of the source of the module defining `fn` and of every nestcraft module it
    imports, directly or not (imports inside functions included): a change to the cut geometry or to the
    stability test re-runs the steps that use them, a change to the catalog schema does not re-run the
    viewpoint ranking."""
    module = inspect.getmodule(fn)
    h = hashlib.sha256()
    with _CODE_LOCK:
        names = _nestcraft_imports(module.__name__) if module else ()
        for name in names:
            h.update(name.encode())
            h.update(_module_source(name).encode())
    return f"{version}:{h.hexdigest()[:12]}"


def _spec_origin(name: str) -> str | None:
    """The source file of module `name`, found without importing it (None if `name` is no module)."""
    spec = _find_spec(name)
    return spec.origin if spec and spec.origin and spec.origin.endswith(".py") else None


def _find_spec(name: str) -> importlib.machinery.ModuleSpec | None:
    """`importlib.util.find_spec(name)`, without importing the parents: it would import `a.b` to look for `a.b.c`
    (which is how `from a.b import c` is checked), so a key would import modules the step may never use (the
    volume reader and nibabel for the load step). A parent that is a plain module holds no submodules."""
    module = sys.modules.get(name)
    if module is not None:
        return getattr(module, "__spec__", None)
    parent, _, _ = name.rpartition(".")
    try:
        if not parent:
            return importlib.util.find_spec(name)
        outer = _find_spec(parent)
        if outer is None or outer.submodule_search_locations is None:
            return None
        for finder in sys.meta_path:
            find = getattr(finder, "find_spec", None)
            spec = find(name, outer.submodule_search_locations) if find else None
            if spec is not None:
                return spec
    except (ImportError, AttributeError, ValueError):
        return None
    return None


def _module_source(name: str) -> str:
    origin = _spec_origin(name)
    return Path(origin).read_text() if origin else ""


@functools.cache
def _nestcraft_imports(root: str) -> tuple[str, ...]:
    """`root` and the nestcraft modules it imports transitively, sorted (from their source's AST); the
    `ORCHESTRATION` modules are neither listed nor followed."""
    seen, todo = set(), [root]
    names = _ImportNames()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        for mod in names.of(name):
            if (mod.split(".")[0] == "nestcraft" and mod not in seen and mod not in ORCHESTRATION
                    and _spec_origin(mod)):
                todo.append(mod)
    names.save()
    return tuple(sorted(seen))


def import_names(source: str) -> list[str]:
    """What the import statements of `source` name, anywhere (in functions too): `import a.b` names `a.b`;
    `from a import b, c` names `a`, `a.b` and `a.c` (whichever are modules); relative imports name nothing."""
    found: list[str] = []
    for node in ast.walk(ast.parse(source or "")):
        if isinstance(node, ast.Import):
            found.extend(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.extend([node.module] + [f"{node.module}.{a.name}" for a in node.names])
    return found


# Parsing every module a step imports costs about a second of a small `nestcraft unfold` (47 modules for its
# four steps): what a module's import statements name is kept here with its source's sha256, one entry per
# module, so a module is parsed again only once its source changed. A cache of the source tree kept beside
# its bytecode; where it cannot be written, it is skipped.
IMPORTS_CACHE = Path(__file__).parent / "__pycache__" / "nestcraft-imports.json"
_NAMES: dict[str, list[str]] = {}  # sha256 of a source -> its import names (this process)


class _ImportNames:
    """`import_names` of modules by name: from this process's memo, else `IMPORTS_CACHE` when the source's
    hash matches, else from the source's AST."""

    def __init__(self) -> None:
        self.disk: dict[str, dict] | None = None
        self.added = False

    def of(self, name: str) -> list[str]:
        source = _module_source(name)
        digest = hashlib.sha256(source.encode()).hexdigest()
        if digest not in _NAMES:
            if self.disk is None:
                self.disk = _read_imports_cache()
            entry = self.disk.get(name)
            if entry is not None and entry["sha256"] == digest:
                _NAMES[digest] = entry["names"]
            else:
                _NAMES[digest] = import_names(source)
                self.disk[name] = {"sha256": digest, "names": _NAMES[digest]}
                self.added = True
        return _NAMES[digest]

    def save(self) -> None:
        """Write the cache back (atomically) when a source was parsed."""
        if not self.added or self.disk is None:
            return
        try:
            IMPORTS_CACHE.parent.mkdir(parents=True, exist_ok=True)
            tmp = IMPORTS_CACHE.with_name(f".{IMPORTS_CACHE.name}.{os.getpid()}.tmp")
            tmp.write_text(json.dumps(self.disk, sort_keys=True))
            os.replace(tmp, IMPORTS_CACHE)
        except OSError:
            pass


def _read_imports_cache() -> dict[str, dict]:
    """The cache's entries `module: {"sha256", "names"}`; a missing, torn or foreign file is empty."""
    try:
        doc = json.loads(IMPORTS_CACHE.read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(doc, dict):
        return {}
    return {k: v for k, v in doc.items() if isinstance(v, dict) and isinstance(v.get("sha256"), str)
            and isinstance(v.get("names"), list) and all(isinstance(x, str) for x in v["names"])}


NOT_KEYED = ("store_url",)  # where the artifacts are kept, not what they are: the refs name the content


def step_key(step: str, code: str, params: dict, file_params: Iterable[str] = ()) -> str:
    """The cache key of one step call: step name, code version, parameters (but `NOT_KEYED`), and file
    contents."""
    plain = {k: v for k, v in params.items() if k not in NOT_KEYED}
    for name in file_params:  # by content only: moving or renaming a file is not a change
        value = plain.get(name)
        if isinstance(value, str | Path):
            plain[name] = {"sha256": file_digest(value)} if Path(value).exists() else {"missing": str(value)}
        elif isinstance(value, list | tuple):
            plain[name] = [{"sha256": file_digest(v)} if Path(v).exists() else {"missing": str(v)} for v in value]
    digest = hashlib.sha256(canonical_json({"code": code, "params": plain}).encode()).hexdigest()
    return f"{step}-{digest[:32]}"


def step_task(step: str, version: str, file_params: Iterable[str] = (), **task_options):
    """Decorate a step function as a `Step`: cached by content hash, with JSON result records; a Prefect task
    in a flow (made at its first use there, so importing a step module imports no Prefect).

    The function must return a JSON-able dict; by convention refs to store artifacts sit under keys ending
    in `ref` / `refs`, and `created` lists the refs this call wrote (used for rollback and summaries). The
    task's body runs the function in a worker process when the build has several (`nestcraft.workers`),
    else in the calling thread; `step.fn(...)` runs it here.
    """
    file_params = tuple(file_params)

    def decorate(fn: Callable) -> Step:
        return Step(fn, step, version, file_params, task_options)

    return decorate


class Step:
    """A step function, its cache key, and the Prefect task that runs it in a flow.

    `key(parameters)` is the cache key of a call (the one the task's `cache_key_fn` computes), `fn` the
    task's body, and `task` the Prefect task, built at first use; any other attribute (`with_options`,
    `submit`, ...) and a call are the task's. `call_cached` runs a step through the same key and the same
    result record with no task run, no server and no Prefect import.
    """

    def __init__(self, fn: Callable, step: str, version: str, file_params: tuple[str, ...], task_options: dict):
        self.name = step
        self.version = version
        self.file_params = file_params
        self.raw = fn
        self.signature = inspect.signature(fn)
        self.task_options = task_options
        self._code: list[str] = []  # computed at the first key, when every module it imports is loaded
        self._task: list = []
        self._lock = threading.Lock()
        functools.update_wrapper(self, fn)
        signature = self.signature

        @functools.wraps(fn)
        def body(*args, **kwargs):
            run_id = None
            if "prefect" in sys.modules:  # a task run needs Prefect loaded; a plain `.fn(...)` call does not
                from prefect.context import TaskRunContext

                context = TaskRunContext.get()
                run_id = str(context.task_run.id) if context else None
            return run_step(fn, dict(signature.bind(*args, **kwargs).arguments), run_id)

        self.fn = body

    def __repr__(self) -> str:
        return f"Step({self.name!r}, {self.raw.__module__}.{self.raw.__qualname__})"

    def __reduce__(self):  # by name, as a function is pickled: the module's attribute is this object
        return _step_named, (self.raw.__module__, self.raw.__name__)

    def code(self) -> str:
        """The step's code version (computed once; several threads may get here at once: each computes the
        same version)."""
        if not self._code:
            self._code[:] = [code_version(self.raw, self.version)]
        return self._code[0]

    def bind(self, kwargs: dict) -> dict:
        """The parameters of a call as Prefect binds them for a task run: keyword arguments plus defaults."""
        bound = self.signature.bind(**kwargs)
        bound.apply_defaults()
        return dict(bound.arguments)

    def key(self, parameters: dict) -> str:
        """The cache key of a call with these (bound) parameters."""
        return step_key(self.name, self.code(), parameters, self.file_params)

    @property
    def task(self):
        """The Prefect task of this step, made at first use (the import of Prefect with it)."""
        with self._lock:
            if not self._task:
                from prefect import task

                self._task.append(task(
                    self.fn,
                    name=self.name,
                    cache_key_fn=lambda context, parameters: self.key(parameters),
                    persist_result=True,
                    result_serializer="json",
                    result_storage=result_storage(results_dir()),  # a build sets its store's (`Journal`)
                    **self.task_options,
                ))
            return self._task[0]

    def __getattr__(self, name: str):
        if name.startswith("__") or "_task" not in self.__dict__:  # copies and pickles: no task for them
            raise AttributeError(name)
        return getattr(self.task, name)

    def __call__(self, *args, **kwargs):
        return self.task(*args, **kwargs)


def _step_named(module: str, name: str) -> Step:
    return getattr(importlib.import_module(module), name)


def result_storage(location: str | Path):
    """Prefect result storage at a local folder (a Path) or any fsspec URL (a `RemoteFileSystem` block)."""
    text = str(location)
    if "://" in text and not text.startswith("file://"):
        from prefect.filesystems import RemoteFileSystem

        return RemoteFileSystem(basepath=text)
    return Path(text.removeprefix("file://"))


def call_cached(step_fn: Step, kwargs: dict, refresh: bool = False, storage=None) -> tuple[dict, bool]:
    """Call a step without a task run: the key the task run would compute, the record it would read or
    write (so task runs and direct calls share one cache), but no API, no server and, for a local folder,
    no Prefect (`nestcraft.records`; `storage`: the result storage, default the step task's default).
    Returns (result, cached). The body runs as a task's would: in a worker when a parallel pool is open."""
    inputs = step_fn.bind(kwargs)
    key = step_fn.key(inputs)
    storage = storage if storage is not None else result_storage(results_dir())
    if isinstance(storage, Path):
        try:
            cached = None if refresh else read_record(storage, key)
        except PrefectEncoded:
            return _call_through_prefect(step_fn, inputs, key, refresh, storage)
        if cached is not None:
            return cached, True
        result = run_step(step_fn.raw, inputs)
        try:
            write_record(storage, key, result)
        except TypeError:  # not plain JSON: Prefect's encoder writes it (and its decoder reads it)
            _prefect_records(storage).write(obj=result, key=key)
        return result, False
    return _call_through_prefect(step_fn, inputs, key, refresh, storage)


def _prefect_records(storage):
    """Prefect's result store over `storage`, as `ResultStore.update_for_task` builds it, minus the API
    client it opens to resolve storage blocks."""
    from prefect.filesystems import LocalFileSystem
    from prefect.results import ResultStore, resolve_serializer

    if isinstance(storage, str | Path):
        storage = LocalFileSystem(basepath=str(storage))
    return ResultStore(result_storage=storage, serializer=resolve_serializer("json"))


def _call_through_prefect(step_fn: Step, inputs: dict, key: str, refresh: bool, storage) -> tuple[dict, bool]:
    """`call_cached` through Prefect's result store: remote storage, or results only Prefect encodes."""
    records = _prefect_records(storage)
    if not refresh and records.exists(key):
        return records.read(key).result, True
    result = run_step(step_fn.raw, inputs)
    records.write(obj=result, key=key)
    return result, False


def result_refs(result: dict) -> list[str]:
    """All artifact refs named in a step result."""
    out: list[str] = []
    for key, value in result.items():
        if key.endswith("ref") and isinstance(value, str):
            out.append(value)
        elif key.endswith("refs"):
            values = value.values() if isinstance(value, dict) else value
            out.extend(v for v in values if isinstance(v, str))
    return out


@dataclass
class Journal:
    """Steps run in one build, and the refs they created (removed again if the build fails)."""

    store: Store
    records: list[StepRecord] = field(default_factory=list)
    created: list[str] = field(default_factory=list)
    direct: bool = False  # steps through `call_cached` (no Prefect run, no server, no Prefect import), in order
    _storage: list = field(default_factory=list, repr=False)
    _pending: list = field(default_factory=list, repr=False)  # submitted calls not collected yet

    @property
    def storage(self):
        """The result storage of this build's steps: with its store (`nestcraft.settings.results_dir`)."""
        if not self._storage:
            self._storage.append(result_storage(results_dir(self.store.url)))
        return self._storage[0]

    def run(self, step_fn, label: str, **kwargs) -> dict:
        """Call a step task, note whether Prefect served it from cache, and re-run it if its cached
        artifacts are gone from the store (Prefect cannot know that the store was cleaned)."""
        report("start", step_fn.name, label)
        t0 = time.perf_counter()
        if self.direct:
            return self._direct(step_fn, label, kwargs, t0)
        state = self._task(step_fn, label)(**kwargs, return_state=True)
        return self._finish(step_fn, label, kwargs, state, t0)

    def _direct(self, step_fn, label: str, kwargs: dict, t0: float) -> dict:
        """The step through Prefect's result store only: same key, same record, no task run."""
        result, cached = call_cached(step_fn, kwargs, storage=self.storage)
        if cached and not all(self.store.exists(r) for r in result_refs(result)):
            result, cached = call_cached(step_fn, kwargs, refresh=True, storage=self.storage)
        if not cached:
            self.created.extend(result.get("created", []))
        self.records.append(StepRecord(step_fn.name, label, cached, time.perf_counter() - t0, result))
        report("done:" + ("cached" if cached else "ran"), step_fn.name, label)
        return result

    def map(self, step_fn, calls: dict[str, dict]) -> dict[str, dict]:
        """Call a step task for each `label: kwargs` of independent items; returns `label: result`.

        With several workers the calls are submitted together (Prefect's thread runner; each body runs in
        a worker process), else one after the other. Records keep the order of `calls` either way; the
        first failure is raised once every call has ended (so what the others wrote can be rolled back).
        """
        if self.direct or not parallel() or len(calls) < 2:
            return {label: self.run(step_fn, label, **kwargs) for label, kwargs in calls.items()}
        return self.collect_all(self.submit_all(step_fn, calls))

    def submit(self, step_fn, label: str, **kwargs) -> Pending:
        """Start a step call without waiting for it (with several workers; else it runs now, and its error is
        raised now): `collect` gives its result later, so the flow can start what does not depend on it
        meanwhile."""
        if self.direct or not parallel():
            return self._now(step_fn, label, kwargs)
        report("start", step_fn.name, label)
        pending = Pending(step_fn, label, kwargs, future=self._task(step_fn, label).submit(**kwargs),
                          t0=time.perf_counter())
        self._pending.append(pending)
        return pending

    def submit_all(self, step_fn, calls: dict[str, dict]) -> dict[str, Pending]:
        """`submit` for each `label: kwargs` of independent items, queued for the workers in the order of
        `calls` (each waits until the one before is queued, or has ended: a cached one never queues), so that
        the workers take them in that order, the flow's largest first; Prefect's threads would otherwise
        send them in any order, and a large item left for last keeps one worker busy while the other idles."""
        if self.direct or not parallel():
            return {label: self._now(step_fn, label, kwargs) for label, kwargs in calls.items()}
        out: dict[str, Pending] = {}
        for label, kwargs in calls.items():
            if out:
                self.queued([out[next(reversed(out))]])
            out[label] = self.submit(step_fn, label, **kwargs)
        return out

    def _now(self, step_fn, label: str, kwargs: dict) -> Pending:
        """The call run here and now (its error raised at once: nothing else was started)."""
        return Pending(step_fn, label, kwargs, value=self.run(step_fn, label, **kwargs))

    def queued(self, pendings: Iterable[Pending]) -> None:
        """Block until every submitted call is queued for the workers (or has ended), so that a job the flow
        sends next (`nestcraft.workers.submit`) runs after them."""
        runs = [(str(p.future.task_run_id), p.future.wrapped_future.done) for p in pendings if p.future is not None]
        if runs:
            wait_queued(runs)

    def collect(self, pending: Pending) -> dict:
        """The result of a submitted call (its record noted now), or its error raised."""
        if pending.future is None:
            return pending.value
        pending.future.wait()
        self._pending.remove(pending)
        return self._finish(pending.step_fn, pending.label, pending.kwargs, pending.future.state, pending.t0)

    def collect_all(self, pendings: dict[str, Pending]) -> dict[str, dict]:
        """`collect` each, in order; the first failure is raised once every call has ended and been noted."""
        out, error = {}, None
        for label, pending in pendings.items():
            try:
                out[label] = self.collect(pending)
            except BaseException as exc:  # noqa: PERF203 - every call's refs are kept before raising
                error = error or exc
        if error is not None:
            raise error
        return out

    def _finish(self, step_fn, label: str, kwargs: dict, state, t0: float) -> dict:
        result = state.result()
        cached = state.name == "Cached"
        if cached and not all(self.store.exists(r) for r in result_refs(result)):
            state = self._task(step_fn, label).with_options(refresh_cache=True)(**kwargs, return_state=True)
            result = state.result()
            cached = False
        if not cached:  # a cached result's "created" lists what an earlier run wrote: not ours to roll back
            self.created.extend(result.get("created", []))
        ran = pop_seconds(str(state.state_details.task_run_id)) if state.state_details else None
        seconds = ran if ran is not None else time.perf_counter() - t0
        self.records.append(StepRecord(step_fn.name, label, cached, seconds, result))
        report("done:" + ("cached" if cached else "ran"), step_fn.name, label)
        return result

    def _task(self, step_fn, label: str):
        """The step's task for this item: its run named after the item, its result kept with the store."""
        return _named(step_fn, label).with_options(result_storage=self.storage)

    def rollback(self) -> None:
        """Delete what this build's calls created, once the calls still running have ended."""
        for pending in list(self._pending):
            try:
                self.collect(pending)
            except BaseException:  # noqa: BLE001, S110 - failed calls wrote nothing to keep
                pass
        for ref in self.created:
            self.store.delete(ref)
        self.created.clear()


@dataclass(eq=False)
class Pending:
    """A step call started by `Journal.submit`: a Prefect future, or the value of a call that ran at once."""

    step_fn: object
    label: str
    kwargs: dict
    future: object = None
    value: dict | None = None
    t0: float = 0.0


def _named(step_fn, label: str):
    """The task with its run named after the item, e.g. `approximate[brain]`, `unfold[head/top]`."""
    item = label.replace("{", "{{").replace("}", "}}")
    return step_fn.with_options(task_run_name=f"{step_fn.name}[{item}]")
