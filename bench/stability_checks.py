"""Per-check figures of the stability step on a built store: steps simulated, CPU seconds and verdict of every
`check_stability` call that `bench/profile_steps.py --steps cut` makes (both poses of every plane attempt).

    .venv/bin/python bench/stability_checks.py STORE [--only head,brain] [--full] [--former REV]

`--full` turns the early rest stop off (every check runs all its steps), so a before/after pair can be taken in
one run; the verdict lines must then match. `--former REV` runs the stability modules as committed at REV
(`git show`, loaded in their place), for a before/after pair of back-to-back runs; `--former-cut REV` the cut
modules too (geometry, plane search and step), so the whole cut step's CPU can be compared. The plane search
simulates each pose on its own, the opened one first, a failing one stopped once it failed (`fail_fast`).
Prints one row per check and the totals.
"""

from __future__ import annotations

import os
import subprocess
import sys
import types
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

ROOT = Path(__file__).resolve().parent.parent
ROWS: list[tuple] = []


def _load_former(rev: str) -> None:
    """Put the stability modules as committed at `rev` in place of the current ones (before anything imports them)."""
    import nestcraft.tasks.stability as package

    for name in ("physics", "convex_parts", "resting", "assembly"):
        text = subprocess.run(["git", "show", f"{rev}:tasks/stability/{name}.py"], cwd=ROOT, check=True,
                              capture_output=True, text=True).stdout
        full = f"nestcraft.tasks.stability.{name}"
        module = types.ModuleType(full)
        module.__file__ = str(ROOT / "tasks" / "stability" / f"{name}.py")
        sys.modules[full] = module
        exec(compile(text, f"{rev}:tasks/stability/{name}.py", "exec"), module.__dict__)
        setattr(package, name, module)


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def main() -> None:
    flags = {"--full"}
    full = "--full" in sys.argv
    argv = [a for a in sys.argv[1:] if a not in flags]
    if "--former" in argv:
        at = argv.index("--former")
        _load_former(argv[at + 1])
        del argv[at : at + 2]
    if "--former-cut" in argv:
        import cut_replay

        at = argv.index("--former-cut")
        _load_former(argv[at + 1])
        cut_replay.load_former(argv[at + 1], cut_replay.CUT_MODULES + cut_replay.STEP_MODULES)
        del argv[at : at + 2]
    import profile_steps

    import nestcraft.tasks.cut.level_cut as level_cut
    from nestcraft.tasks.stability import assembly

    original = assembly.check_stability

    def logged(*args, **kwargs):
        if full and "rest_s" in original.__code__.co_varnames:
            kwargs["rest_s"] = None
        c0 = _cpu()
        res = original(*args, **kwargs)
        ROWS.append((res.pose, res.steps, round(res.simulated_s * assembly.STEP_HZ), _cpu() - c0, res.stable,
                     res.failures))
        profile_steps.say("check", *ROWS[-1][:5], f"{ROWS[-1][3]:.2f}", "; ".join(res.failures)[:200])
        return res

    assembly.check_stability = level_cut.check_stability = logged  # the cut step's poses call it directly
    sys.argv = [sys.argv[0], argv[0], "--steps", "cut", *argv[1:]]
    profile_steps.main()
    steps = sum(r[1] for r in ROWS)
    full_steps = sum(r[2] for r in ROWS)
    cpu = sum(r[3] for r in ROWS)
    profile_steps.say(f"checks {len(ROWS)} steps {steps} of {full_steps} cpu_s {cpu:.2f} "
                      f"verdicts {[(r[0], r[4]) for r in ROWS]}")


if __name__ == "__main__":
    main()
