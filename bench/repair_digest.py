"""Before/after digests of the cut repair (tasks/cut/repair.py) on recorded inputs.

Usage:
  `.venv/bin/python bench/repair_digest.py record DIR -- <pytest args>`: run pytest (e.g. `tests/test_cut.py -m
  "not slow"`) with every `repair()` input pickled into DIR (the mesh being repaired, the uncut surface, the
  plane, the limits and keep-outs);
  `.venv/bin/python bench/repair_digest.py compare OLD.py NEW.py DIR`: repair every recorded input with both
  versions of repair.py (e.g. OLD from `git show HEAD~1:tasks/cut/repair.py > /tmp/old.py`) in one process and
  print per input the digest of the repaired mesh, the counts, the bad faces left, the smallest angle and edge
  (mm) and the CPU seconds of each, then how many are identical.
"""

from __future__ import annotations

import glob
import hashlib
import importlib.util
import os
import pickle
import sys
import time

import numpy as np


def say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def record(folder: str, pytest_args: list[str]) -> int:
    import pytest

    import nestcraft.tasks.cut.section as section

    real = section.repair

    def recording(m, ref):
        blob = pickle.dumps(dict(snap=m.snapshot(), n=m.n, c=m.c, V0=ref.V0, F0=ref.F0, rn=ref.n, rc=ref.c,
                                 limits=ref.limits))
        with open(os.path.join(folder, hashlib.sha256(blob).hexdigest()[:16] + ".pkl"), "wb") as f:
            f.write(blob)
        return real(m, ref)

    os.makedirs(folder, exist_ok=True)
    section.repair = recording
    return pytest.main(["-p", "no:cacheprovider", "-q", *pytest_args])


def _module(path: str, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def repaired(mod, st: dict) -> tuple[str, dict, int, float, float, float]:
    """(digest, counts, bad faces left, min angle deg, min edge mm, CPU s) of one recorded input."""
    from nestcraft.tasks.cut.rim import Reference, RimMesh, min_angle, min_edge

    m = RimMesh(st["snap"][0], st["snap"][1], st["snap"][3], st["n"], st["c"])
    m.restore(st["snap"])
    ref = Reference(st["V0"], st["F0"], st["rn"], st["rc"], st["limits"])
    t = time.process_time()
    counts = mod.repair(m, ref)
    seconds = time.process_time() - t
    h = hashlib.sha256()
    for v in m.V:
        h.update(np.asarray(v, np.float64).tobytes())
    h.update(repr((m.F, m.alive, m.plane)).encode())
    tris = np.array([m.tri(i) for i in m.faces()])
    return (h.hexdigest()[:16], counts, len(mod._bad_faces(m, ref.limits)), float(np.degrees(min_angle(tris))),
            min_edge(tris) * st["limits"].mm_per_unit, seconds)


def compare(old: str, new: str, folder: str) -> int:
    mods = [_module(old, "repair_old"), _module(new, "repair_new")]
    same = 0
    files = sorted(glob.glob(os.path.join(folder, "*.pkl")))
    for path in files:
        with open(path, "rb") as f:
            st = pickle.load(f)
        a, b = (repaired(mod, st) for mod in mods)
        ok = a[:2] == b[:2]
        same += ok
        say(f"{os.path.basename(path)} " + " | ".join(f"{r[0]} {r[1]} bad {r[2]} {r[3]:.2f} deg {r[4]:.2f} mm "
                                                      f"{r[5]:.1f} s" for r in (a, b)) + ("" if ok else "  DIFF"))
    say(f"identical {same} of {len(files)}")
    return 0 if same == len(files) else 1


if __name__ == "__main__":
    args = sys.argv[1:]
    if args[:1] == ["record"] and len(args) >= 2:
        raise SystemExit(record(args[1], [a for a in args[2:] if a != "--"]))
    if args[:1] == ["compare"] and len(args) == 4:
        raise SystemExit(compare(*args[1:]))
    raise SystemExit(__doc__)
