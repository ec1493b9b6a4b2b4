"""A process-wide progress hook: the CLI shows which step of how many runs; library code only calls `report`.

`StepCounter` turns the hook's events into "step i of n": the pipeline's steps in the order of the paper's
Figure 2 (`BUILD_STEPS`; a step a build does not need, e.g. the projection of an entry without textures, is
passed over), how many of the step's items started and ended, how many came from the cache, and its seconds.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

_reporter: Callable[[str, str, str], None] | None = None

BUILD_STEPS = ("load", "hierarchy", "approximate", "fit", "viewpoint", "cut", "unfold", "layout", "plan", "project",
               "colour", "pdf")
UNFOLD_STEPS = ("load", "approximate", "unfold", "layout", "pdf")


def set_reporter(fn: Callable[[str, str, str], None] | None) -> None:
    """Install `fn(event, step, label)`; event is "start" or "done:<cached|ran>"."""
    global _reporter
    _reporter = fn


def report(event: str, step: str, label: str) -> None:
    if _reporter is not None:
        _reporter(event, step, label)
    if TRACE:
        trace(event, step, label)


TRACE = os.environ.get("NESTCRAFT_TRACE", "")  # a file: one tab-separated line per event (bench/timeline.py)


def mark(label: str) -> None:
    """A point of the build process's timeline (`$NESTCRAFT_TRACE`), e.g. where its exports start."""
    if TRACE:
        trace("mark", "build", label)


def trace(event: str, step: str, label: str) -> None:
    """Append `time pid event step label` to `$NESTCRAFT_TRACE` (when set), for a build's timeline."""
    with open(TRACE, "a") as f:
        f.write(f"{time.time():.4f}\t{os.getpid()}\t{event}\t{step}\t{label}\n")


@dataclass
class StepState:
    """One pipeline step as far as the events told: its place, items started and ended, seconds so far."""

    name: str
    index: int  # 1-based place in the pipeline
    total: int  # steps in the pipeline
    started: int = 0
    done: int = 0
    cached: int = 0
    label: str = ""  # the item that started last
    t0: float = 0.0
    seconds: float = 0.0

    def line(self) -> str:
        """e.g. `[3/11] approximate: 2 items, 1 ran, 1 cached, 4.2 s`"""
        items = f"{self.done} item{'s' if self.done != 1 else ''}"
        return (f"[{self.index}/{self.total}] {self.name}: {items}, {self.done - self.cached} ran, "
                f"{self.cached} cached, {self.seconds:.1f} s")


class StepCounter:
    """The reporter that counts steps: `on_update(state)` after each event, `on_step_done(state)` once per step,
    when all its items have ended and a later step has started (steps may overlap: the flow starts a step's
    items as soon as their inputs are there), or at `close`."""

    def __init__(self, steps: Sequence[str] = BUILD_STEPS, on_update: Callable[[StepState], None] | None = None,
                 on_step_done: Callable[[StepState], None] | None = None):
        self.steps = list(steps)
        self.on_update, self.on_step_done = on_update, on_step_done
        self.current: StepState | None = None  # the latest step in pipeline order that has started
        self.running: dict[str, StepState] = {}  # started steps whose line is not due yet
        self.finished: list[StepState] = []
        self._lock = threading.Lock()

    def __call__(self, event: str, step: str, label: str) -> None:
        with self._lock:
            st = self.running.get(step)
            if st is None:
                if step not in self.steps:
                    self.steps.append(step)
                st = self.running[step] = StepState(step, self.steps.index(step) + 1, len(self.steps),
                                                    t0=time.perf_counter())
            if self.current is None or self.current.name not in self.running or st.index >= self.current.index:
                self.current = st
            if event == "start":
                st.started += 1
                st.label = label
            else:
                st.done += 1
                st.cached += event == "done:cached"
            st.seconds = time.perf_counter() - st.t0
            if self.on_update is not None:
                self.on_update(st)
            self._end(lambda s: s is not self.current and s.done >= s.started)

    def _end(self, due: Callable[[StepState], bool]) -> None:
        for st in sorted(self.running.values(), key=lambda s: s.index):
            if due(st):
                del self.running[st.name]
                self.finished.append(st)
                if self.on_step_done is not None:
                    self.on_step_done(st)

    def close(self) -> None:
        """End the steps still open (their lines are due); none if `current` was cleared (a failed build)."""
        with self._lock:
            if self.current is None:
                self.running.clear()
            self._end(lambda s: True)
