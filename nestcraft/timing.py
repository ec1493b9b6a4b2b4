"""Where a command's wall time goes: Python's imports, Prefect's start-up, the pipeline, what follows it.

`Stopwatch()` is created when the command starts its work: it takes the process's age then (the interpreter's
start-up and every import so far, read from /proc on Linux) and a `perf_counter` mark. `split(result)` then
cuts the rest at the build's own marks (`BuildResult.started`: the pipeline's first step; `seconds`: its
length), so the figures add up to the wall time and none is guessed.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass


def process_age() -> float:
    """Seconds since this process started (0.0 where /proc is not available)."""
    try:
        with open("/proc/self/stat") as f:
            started_ticks = float(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as f:
            uptime = float(f.read().split()[0])
        return max(0.0, uptime - started_ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return 0.0


@dataclass(frozen=True)
class Split:
    """A command's wall time in consecutive parts (seconds)."""

    imports: float  # interpreter start-up and imports, up to the stopwatch's start
    startup: float  # from there to the pipeline's first step: Prefect's server and flow run, worker pool
    pipeline: float  # the build's steps and exports
    finish: float  # after the pipeline: artifacts, manifest, shutting down
    wall: float

    def line(self) -> str:
        return (f"{self.wall:.1f} s wall: {self.imports:.1f} s imports, {self.startup:.1f} s start-up, "
                f"{self.pipeline:.1f} s pipeline, {self.finish:.1f} s finishing")


class Stopwatch:
    """Started once a command knows what to do; `split(result)` when it is done."""

    def __init__(self) -> None:
        self.t0 = time.perf_counter()
        self.imports = process_age()

    def split(self, result, end: float | None = None) -> Split:
        """The parts of the wall time, given a result with `started` (a perf_counter mark in this process;
        0 if unknown: start-up then counts as 0) and `seconds`."""
        end = time.perf_counter() if end is None else end
        started = result.started if result.started else self.t0
        startup = max(0.0, started - self.t0)
        pipeline = min(result.seconds, max(0.0, end - started))
        finish = max(0.0, end - started - pipeline)
        return Split(self.imports, startup, pipeline, finish, self.imports + end - self.t0)
