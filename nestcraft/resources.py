"""Memory bounds: inputs whose arrays would not fit are refused before anything is allocated.

The cap is a share of the machine's physical memory (MEMORY_SHARE), or `$NESTCRAFT_MAX_MEMORY_MB`. Callers
estimate what a step will allocate (e.g. voxels times bytes per voxel) and call `check_memory` first, so a
header claiming 1000^3 voxels or a 0.0001 mm grid pitch gives one line with the figures, not a MemoryError.
"""

from __future__ import annotations

import os

from nestcraft.errors import InputError, ResourceError

MEMORY_SHARE = 0.5  # of physical memory: the rest is the OS, Prefect, pymeshlab and other builds
ENV = "NESTCRAFT_MAX_MEMORY_MB"


def physical_memory_bytes() -> int:
    """Installed RAM (sysconf), or 8 GB where the platform does not say."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 8 << 30


def memory_cap_bytes() -> int:
    """Bytes one step may allocate: `$NESTCRAFT_MAX_MEMORY_MB` if set, else MEMORY_SHARE of physical RAM."""
    raw = os.environ.get(ENV, "").strip()
    if raw:
        try:
            mb = float(raw)
        except ValueError:
            mb = float("nan")
        if not mb > 0 or mb == float("inf"):
            raise InputError(f"must be a number of megabytes > 0, got {raw!r}", f"${ENV}")
        return int(mb * 1e6)
    return int(MEMORY_SHARE * physical_memory_bytes())


def describe_cap() -> str:
    if os.environ.get(ENV, "").strip():
        return f"the memory cap of {memory_cap_bytes() / 1e9:.3g} GB (${ENV})"
    return (f"the memory cap of {memory_cap_bytes() / 1e9:.3g} GB ({MEMORY_SHARE:.0%} of this machine's "
            f"{physical_memory_bytes() / 1e9:.3g} GB; ${ENV} overrides)")


def check_memory(need_bytes: float, what: str, source: str) -> None:
    """Raise ResourceError naming `source` when `need_bytes` exceeds the cap; `what` says what needs it."""
    if need_bytes > memory_cap_bytes():
        raise ResourceError(f"{what} would need about {need_bytes / 1e9:.3g} GB, more than {describe_cap()}",
                            source)
