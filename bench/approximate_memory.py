"""Peak memory and time of `nestcraft approximate`'s stages on one (large) mesh file.

Prints, after each stage (read, prepare, approximate), the process's peak resident set (VmHWM, reset before
each stage through /proc/self/clear_refs where the kernel allows it), its CPU seconds (user + sys; the machine
is shared, so wall time alone misleads) and wall seconds. Issue 15 asks for a 3 M-face input within 4 GB.

    .venv/bin/python bench/approximate_memory.py MESH [--faces 150] [--size-mm 200]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path


def say(*parts: object) -> None:
    """One line on stdout, flushed (a long run shows its rows as they come)."""
    sys.stdout.write(" ".join(str(p) for p in parts) + "\n")
    sys.stdout.flush()


def peak_mb() -> float:
    """Peak resident set of this process since the last reset, MB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def reset_peak() -> None:
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


def cpu() -> float:
    t = os.times()
    return t.user + t.system


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("mesh")
    ap.add_argument("--faces", type=int, default=150)
    ap.add_argument("--size-mm", type=float, default=200.0)
    args = ap.parse_args()
    from nestcraft.tasks.input.load import prepare_surface, read_mesh
    from nestcraft.tasks.papermesh.approximate import approximate

    def stage(label, fn):
        reset_peak()
        c, w = cpu(), time.perf_counter()
        out = fn()
        say(f"{label:12s} peak {peak_mb():8.0f} MB  cpu {cpu() - c:7.1f} s  wall {time.perf_counter() - w:7.1f} s",
              flush=True)
        return out

    vertices, faces = stage("read", lambda: read_mesh(args.mesh))
    say(f"{'':12s} {len(faces)} faces, {len(vertices)} vertices")
    s = stage("prepare", lambda: prepare_surface(vertices, faces, args.mesh))
    extent = float((s.vertices.max(0) - s.vertices.min(0)).max())
    r = stage("approximate", lambda: approximate(s.vertices, s.faces, args.faces, args.size_mm / extent, seed=0))
    st = r.stats
    say(f"{'':12s} {st.faces} faces, {st.candidate}, mean {st.mean_error / st.bbox_diag:.3%}, "
          f"Hausdorff {st.hausdorff / st.bbox_diag:.3%}")
    for note in st.notes:
        say(f"{'':12s} note: {note}")


if __name__ == "__main__":
    main()
