"""Per-check figures of the stability step on a built store: steps simulated, CPU seconds and verdict of every
`check_stability` call that `bench/profile_steps.py --steps cut` makes (both poses of every plane attempt).

    .venv/bin/python bench/stability_checks.py STORE [--only head,brain] [--full]

`--full` turns the early rest stop off (every check runs all its steps), so a before/after pair can be taken in
one run; the verdict lines must then match. Prints one row per check and the totals.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import profile_steps  # noqa: E402

from nestcraft.tasks.stability import assembly  # noqa: E402

ROWS: list[tuple] = []


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def main() -> None:
    full = "--full" in sys.argv
    argv = [a for a in sys.argv[1:] if a != "--full"]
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

    assembly.check_stability = logged
    sys.argv = [sys.argv[0], argv[0], "--steps", "cut", *argv[1:]]
    profile_steps.main()
    steps = sum(r[1] for r in ROWS)
    full_steps = sum(r[2] for r in ROWS)
    cpu = sum(r[3] for r in ROWS)
    profile_steps.say(f"checks {len(ROWS)} steps {steps} of {full_steps} cpu_s {cpu:.2f} "
                      f"verdicts {[(r[0], r[4]) for r in ROWS]}")


if __name__ == "__main__":
    main()
