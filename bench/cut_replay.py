"""Record the `cut_level` calls of the Colin27 cut step once, then replay only them (the geometry of each cut
attempt, no stability check), printing CPU seconds and a digest of the pieces (or the error) per call.

    .venv/bin/python bench/cut_replay.py record STORE CALLS.pkl   # runs profile_steps' cut step once
    .venv/bin/python bench/cut_replay.py replay CALLS.pkl [--profile DIR] [--only 0,3] [--warm] [--former REV]

A faster `cut_level` must print the same digests. The store must be a copy (the cut step only reads it).
`--former REV` replays with the cut modules as committed at REV (`git show`, loaded in their place), so that
before/after pairs can be taken in alternating runs.
"""

from __future__ import annotations

import argparse
import cProfile
import hashlib
import os
import pickle
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

ROOT = Path(__file__).resolve().parent.parent
CUT_MODULES = ("cap", "rim", "repair", "section", "shared_cavity", "even_planes", "envelope")  # import order
STEP_MODULES = ("attempts", "level_cut")  # the plane search and the step (they import the stability step)


def load_former(rev: str, names: tuple[str, ...] = CUT_MODULES) -> None:
    """Put the cut modules `names` as committed at `rev` in place of the current ones (before anything imports
    them), in that order."""
    import nestcraft.tasks.cut as package

    for name in names:
        text = subprocess.run(["git", "show", f"{rev}:tasks/cut/{name}.py"], cwd=ROOT, check=True,
                              capture_output=True, text=True).stdout
        full = f"nestcraft.tasks.cut.{name}"
        module = types.ModuleType(full)
        module.__file__ = str(ROOT / "tasks" / "cut" / f"{name}.py")
        sys.modules[full] = module
        exec(compile(text, f"{rev}:tasks/cut/{name}.py", "exec"), module.__dict__)
        setattr(package, name, module)


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def say(*parts: object) -> None:
    """One line on stdout, flushed (a long replay shows its rows as they come)."""
    sys.stdout.write(" ".join(str(p) for p in parts) + "\n")
    sys.stdout.flush()


def digest(result) -> str:
    """Digest of the pieces (names, vertices, faces, sources) of a CutResult, or of an error's message."""
    h = hashlib.blake2b(digest_size=8)
    if isinstance(result, BaseException):
        h.update(f"{type(result).__name__}: {result}".encode())
        return "E" + h.hexdigest()[1:]
    for p in result.pieces:
        h.update(p.name.encode())
        for a in (p.vertices, p.faces, p.source):
            h.update(np.ascontiguousarray(np.round(np.asarray(a, float), 9)).tobytes())
    return h.hexdigest()


def record(store: str, out: str) -> None:
    import profile_steps

    from nestcraft.tasks.cut import attempts

    calls = []
    plain = attempts.cut_level

    def recording(*args, **kwargs):
        level = "head" if len(args[2]) == 1 else "brain"
        try:
            res = plain(*args, **kwargs)
        except Exception as exc:
            calls.append((level, args, kwargs, digest(exc)))
            raise
        calls.append((level, args, kwargs, digest(res)))
        return res

    attempts.cut_level = recording
    sys.argv = ["profile_steps.py", store, "--steps", "cut"]
    profile_steps.main()
    with open(out, "wb") as f:
        pickle.dump(calls, f)
    say(f"{len(calls)} calls recorded in {out}")


def replay(path: str, profile_dir: str, only: str, warm: bool) -> None:
    from nestcraft.tasks.cut.envelope import cut_level

    with open(path, "rb") as f:
        calls = pickle.load(f)
    if warm:  # the lazy imports and first-call set-ups of the libraries, outside the timings
        level, args, kwargs, _ = calls[0]
        cut_level(*args, **kwargs)
    keep = {int(x) for x in only.split(",") if x} or set(range(len(calls)))
    totals: dict[str, float] = {}
    same = 0
    for i, (level, args, kwargs, want) in enumerate(calls):
        if i not in keep:
            continue
        prof = cProfile.Profile(time.process_time) if profile_dir else None
        c0 = _cpu()
        if prof:
            prof.enable()
        try:
            res = cut_level(*args, **kwargs)
        except Exception as exc:  # the recorded attempt may have failed: compare the message
            res = exc
        if prof:
            prof.disable()
            Path(profile_dir).mkdir(parents=True, exist_ok=True)
            prof.dump_stats(Path(profile_dir) / f"call{i}.prof")
        cpu = _cpu() - c0
        got = digest(res)
        same += got == want
        totals[level] = totals.get(level, 0.0) + cpu
        opts = ",".join(k for k, v in kwargs.items() if v is True)
        say(f"{i:3d} {level:6s} {cpu:7.2f} s  {got}  {'same' if got == want else 'DIFFERENT from ' + want}"
            f"  {opts}")
    say(f"same {same}/{len(keep)};", "; ".join(f"{k} {v:.2f} s" for k, v in totals.items()))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=["record", "replay"])
    ap.add_argument("paths", nargs="+")
    ap.add_argument("--profile", default="")
    ap.add_argument("--only", default="")
    ap.add_argument("--warm", action="store_true", help="run the first call once untimed first")
    ap.add_argument("--former", default="", help="replay the cut modules as committed at this revision")
    a = ap.parse_args()
    if a.former:
        load_former(a.former)
    if a.mode == "record":
        record(*a.paths)
    else:
        replay(a.paths[0], a.profile, a.only, a.warm)


if __name__ == "__main__":
    main()
