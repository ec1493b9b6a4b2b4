"""Worker processes for the numerics of step calls: independent items of a step run at the same time.

The flow's orchestration stays in the main process, on Prefect's thread runner: several step calls are
submitted at once (`Journal.map`), Prefect checks each one's cache in its thread, and a call that must run
sends its plain function (`module:name` plus keyword arguments) to this build's pool of worker processes and
waits. Native libraries (pybullet, pymeshlab, manifold3d, EGL) so never run in two threads of one process.

Worker processes know nothing of Prefect's run: they start no Prefect server and call the undecorated step
function. A step's `get_run_logger()` there is a plain logger whose lines go back to the parent, which
logs them on the task run. The pool starts at its first call (a fully cached build starts none), or early
through `StepPool.warm` (the CLI does so while Prefect's server starts), and serves every later build of the
process. The fork server imports the step modules once; each worker forks from it ready to work. With one
worker, every call runs in-process, serially.
"""

from __future__ import annotations

import atexit
import importlib
import inspect
import logging
import multiprocessing as mp
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from contextlib import contextmanager
from contextvars import ContextVar

from nestcraft.api_server import yield_to_work

# Imported once by the fork server, so each worker starts with them loaded (no GL context, no Prefect run;
# dask.array is what xarray imports at its first Dataset: 0.5 s of CPU that each worker would pay again).
PRELOAD = ["numpy", "trimesh", "xarray", "dask.array", "zarr", "prefect", "nestcraft.flows.build"]

_POOL: ContextVar[StepPool | None] = ContextVar("nestcraft_step_pool", default=None)
_SECONDS: dict[str, float] = {}  # task run id -> seconds its body took (for the build summary)


def default_workers() -> int:
    """`$NESTCRAFT_WORKERS`, else one worker per core."""
    return max(1, int(os.environ.get("NESTCRAFT_WORKERS") or os.cpu_count() or 1))


class StepPool:
    """The worker processes of one build (`forkserver` context: workers fork from a clean server process,
    never from the multi-threaded main process)."""

    def __init__(self, workers: int | None = None):
        self.workers = max(1, int(workers or default_workers()))
        self._executor: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()
        self._inflight = 0  # calls sent and not finished (running or queued)
        self._count_lock = threading.Lock()

    @property
    def parallel(self) -> bool:
        """Several workers, and a process allowed children (a Dask worker is daemonic: it runs in-process)."""
        return self.workers > 1 and not mp.current_process().daemon

    def _pool(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._executor is None:
                ctx = mp.get_context("forkserver")
                ctx.set_forkserver_preload(PRELOAD)
                self._executor = ProcessPoolExecutor(self.workers, mp_context=ctx, initializer=_boot)
            return self._executor

    def warm(self) -> list[Future]:
        """Start the workers now, in the background (the futures give each worker's pid once it is up)."""
        if not self.parallel:
            return []
        return [self.send(os.getpid) for _ in range(self.workers)]

    def send(self, fn: Callable, *args) -> Future:
        """Queue `fn(*args)` for the workers, counted until it finishes (`idle`)."""
        with self._count_lock:
            self._inflight += 1
        try:
            future = self._pool().submit(fn, *args)
        except BaseException:
            self._finished(None)
            raise
        future.add_done_callback(self._finished)
        return future

    def _finished(self, _: Future | None) -> None:
        with self._count_lock:
            self._inflight -= 1

    def idle(self) -> int:
        """Workers with nothing to do now: neither running nor queued calls for them."""
        with self._count_lock:
            return max(0, self.workers - self._inflight)

    def call(self, fn: Callable, kwargs: dict, on_sent: Callable[[], None] | None = None) -> tuple[object, float]:
        """Run `fn(**kwargs)` in a worker; returns (result, seconds in the worker). Log lines are re-emitted
        on the current Prefect run logger (or the stdlib logger outside a run). `on_sent()` is called once the
        call is queued for the workers."""
        target = f"{fn.__module__}:{fn.__name__}"
        future = self.send(_run, target, kwargs)
        if on_sent is not None:
            on_sent()
        result, lines, seconds = future.result()
        if lines:
            logger = run_logger()
            for level, message in lines:
                logger.log(level, "%s", message)
        return result, seconds

    def close(self) -> None:
        with self._lock:
            if self._executor is not None:
                self._executor.shutdown(wait=True, cancel_futures=True)
                self._executor = None


@contextmanager
def step_workers(workers: int | None = None) -> Iterator[StepPool]:
    """The pool for the step calls made inside the block: an open one (e.g. opened by the CLI to start its
    workers during Prefect's start-up) is reused, else one of `workers` processes is opened and closed. The
    ephemeral API server, started by then, runs behind the block's work (`api_server.yield_to_work`)."""
    yield_to_work()
    current = _POOL.get()
    if current is not None and (workers is None or workers == current.workers):
        yield current
        return
    token = _POOL.set(shared_pool(workers))
    try:
        yield _POOL.get()
    finally:
        _POOL.reset(token)


_SHARED: dict[int, StepPool] = {}
_SHARED_LOCK = threading.Lock()


def shared_pool(workers: int | None = None) -> StepPool:
    """The process's pool of `workers` processes (default one per core), started once and kept until exit:
    later builds (a catalog, a test session) pay no start-up."""
    n = max(1, int(workers or default_workers()))
    with _SHARED_LOCK:
        if n not in _SHARED:
            if not _SHARED:
                atexit.register(_close_shared)
            _SHARED[n] = StepPool(n)
        return _SHARED[n]


def _close_shared() -> None:
    for pool in _SHARED.values():
        pool.close()


def parallel() -> bool:
    """Whether step calls made now go to worker processes (several at once)."""
    pool = _POOL.get()
    return pool is not None and pool.parallel


def fans_out(fn: Callable) -> Callable:
    """Mark a step function whose body stays in the calling process and sends its own items to the workers
    (`submit`), e.g. the cut step trying several planes of one level at once."""
    fn.nestcraft_fans_out = True
    return fn


class Job:
    """One call sent by `submit`: in a worker, or already run here. `result()` re-emits the worker's log
    lines (once) on the current run logger."""

    def __init__(self, future: Future | None = None, value: object = None):
        self.future = future
        self._value = value
        self._emitted = future is None

    def done(self) -> bool:
        return self.future is None or self.future.done()

    def result(self):
        if self.future is None:
            return self._value
        value, lines, _ = self.future.result()
        if not self._emitted:
            self._emitted = True
            logger = run_logger()
            for level, message in lines:
                logger.log(level, "%s", message)
        return value


def width() -> int:
    """How many calls `submit` runs at once: the open pool's workers, or 1 (serial, in this process)."""
    pool = _POOL.get()
    return pool.workers if pool is not None and pool.parallel else 1


def idle() -> int:
    """Workers of the open pool with nothing to do now (0 without a parallel pool): a caller with work that may
    not be needed sends it only to an idle worker, so it never queues before more urgent calls."""
    pool = _POOL.get()
    return pool.idle() if pool is not None and pool.parallel else 0


def submit(fn: Callable, kwargs: dict) -> Job:
    """Run the module-level function `fn(**kwargs)` in a worker when a parallel pool is open (returns at
    once), else here and now. The caller waits on `Job.result()` (or on `Job.future` with
    `concurrent.futures.wait`)."""
    pool = _POOL.get()
    if pool is not None and pool.parallel:
        return Job(pool.send(_run, f"{fn.__module__}:{fn.__name__}", kwargs))
    return Job(value=fn(**kwargs))


def run_step(fn: Callable, kwargs: dict, run_id: str | None = None):
    """A step task's body: `fn(**kwargs)` in a worker when a parallel pool is open, else here (and here for
    a step that `fans_out` its own items)."""
    pool = _POOL.get()
    t0 = time.perf_counter()
    if pool is not None and pool.parallel and not getattr(fn, "nestcraft_fans_out", False):
        result, seconds = pool.call(fn, kwargs, on_sent=lambda: _sent(run_id))
    else:
        result, seconds = fn(**kwargs), None
    if run_id is not None:
        _SECONDS[run_id] = time.perf_counter() - t0 if seconds is None else seconds
    return result


_SENT: set[str] = set()  # task runs whose body has been queued for the workers
_SENT_CHANGED = threading.Condition()


def _sent(run_id: str | None) -> None:
    if run_id is not None:
        with _SENT_CHANGED:
            _SENT.add(run_id)
            _SENT_CHANGED.notify_all()


def wait_queued(runs: list[tuple[str, Callable[[], bool]]]) -> None:
    """Block until each `(task run id, ended)` has its body queued for the workers, or has ended (a cached
    run never queues one): what the caller sends next then queues behind them (the pool runs calls in the
    order they are queued)."""
    with _SENT_CHANGED:
        while not all(run_id in _SENT or ended() for run_id, ended in runs):
            _SENT_CHANGED.wait(0.01)  # a run may end without notice (cached): look again soon
    # (a run stays noted until its result is taken, `pop_seconds`: a run may be waited for more than once)


def pop_seconds(run_id: str) -> float | None:
    """Seconds the body of task run `run_id` took (None if it did not run: cached)."""
    with _SENT_CHANGED:
        _SENT.discard(run_id)
    return _SECONDS.pop(run_id, None)


def run_logger() -> logging.Logger | logging.LoggerAdapter:
    """Prefect's run logger inside a flow or task run, else the stdlib `nestcraft` logger (without importing
    Prefect when nothing has: then no run can be open)."""
    if "prefect" not in sys.modules:
        return logging.getLogger("nestcraft")
    from prefect.exceptions import MissingContextError
    from prefect.logging import get_run_logger

    try:
        return get_run_logger()
    except MissingContextError:
        return logging.getLogger("nestcraft")


# -- inside a worker process --------------------------------------------------------------------------------

_LINES: list[tuple[int, str]] = []


class _Collect(logging.Handler):
    def emit(self, record: logging.LogRecord) -> None:
        _LINES.append((record.levelno, record.getMessage()))


def _worker_logger(*args, **kwargs) -> logging.Logger:
    """What `get_run_logger()` gives a step body in a worker: a logger whose lines go back to the parent."""
    return logging.getLogger("nestcraft.worker")


def _boot() -> None:
    """Runs first in every worker: step code's `get_run_logger()` gives `_worker_logger` (no Prefect run
    context exists here, nor should a server start). Modules imported later bind it through `prefect`;
    `_run` rebinds those imported earlier (e.g. by the parent's main module)."""
    import prefect
    import prefect.logging
    import prefect.logging.loggers

    _PREFECT_LOGGER.append(prefect.logging.loggers.get_run_logger)
    for module in (prefect, prefect.logging, prefect.logging.loggers):
        module.get_run_logger = _worker_logger
    logger = logging.getLogger("nestcraft.worker")
    logger.setLevel(logging.DEBUG)
    logger.propagate = False
    logger.addHandler(_Collect())


_PREFECT_LOGGER: list[Callable] = []  # Prefect's own get_run_logger, once `_boot` replaced it


def _run(target: str, kwargs: dict) -> tuple[object, list[tuple[int, str]], float]:
    module, _, name = target.partition(":")
    step = getattr(importlib.import_module(module), name)
    for loaded in list(sys.modules.values()):  # modules that bound Prefect's get_run_logger before `_boot`
        if (_PREFECT_LOGGER and not getattr(loaded, "__name__", "prefect").startswith("prefect")
                and getattr(loaded, "get_run_logger", None) is _PREFECT_LOGGER[0]):
            loaded.get_run_logger = _worker_logger
    fn = inspect.unwrap(getattr(step, "fn", step))
    _LINES.clear()
    from nestcraft.progress import TRACE, trace

    label = str(kwargs.get("name") or kwargs.get("pieces") or "")
    if "rank" in kwargs:  # a plane search's jobs: the view, and the job's token (plane index and phase)
        label = f"{label} view {kwargs['rank']}".strip()
    if kwargs.get("token"):
        label = f"{label} {os.path.basename(kwargs['token'])}".strip()
    if TRACE:
        trace("work:start", name, label)
    t0 = time.perf_counter()
    result = fn(**kwargs)
    if TRACE:
        trace("work:end", name, label)
    return result, list(_LINES), time.perf_counter() - t0
