"""Record the cut step's stability checks of an entry once, then replay them, before/after, in alternating processes.

    .venv/bin/python bench/stability_fast.py record STORE catalog/ENTRY.yaml CALLS.pkl
    .venv/bin/python bench/stability_fast.py replay CALLS.pkl OUT.pkl [--former REV] [--cold] [--only 0,3]
    .venv/bin/python bench/stability_fast.py pairs CALLS.pkl --former REV [--repeat 3] [--cold] [--only 0,3]

`record` runs the cut step serially (`bench/cut_entry.py`, the store only read) with every `check_stability`
call recorded (its arguments but `stop`, and its result). `replay` runs the recorded calls in order in this
process, with the stability modules as committed at REV (`--former`, `stability_checks._load_former`) or as
they are, and writes each call's CPU seconds (user + sys) and result. `--cold` empties the process-wide hull
cache before every call (a worker that meets the bodies first); without it the cache fills as in the search.
`pairs` alternates `replay` processes, former and current, `--repeat` times each, and prints per call the best
CPU seconds of each side, in all and outside pybullet's `stepSimulation` (the hulls, the world, the sampling: what
a change that keeps the physics can save), and whether every result equals the recorded one (`StabilityResult`
equality: verdict, bodies' figures and reasons, steps; wall time excluded). The machine is shared: compare the
best of several.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import pickle
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from profile_steps import _cpu, say  # noqa: E402

HERE = Path(__file__).resolve()


def _record(store: str, entry: str, out: str) -> None:
    import cut_entry

    from nestcraft.tasks.cut import level_cut
    from nestcraft.tasks.stability import assembly

    plain = assembly.check_stability
    calls: list[tuple[tuple, dict, object]] = []

    def recorded(*args, **kwargs):
        res = plain(*args, **kwargs)
        calls.append((args, {k: v for k, v in kwargs.items() if k != "stop"}, res))
        return res

    assembly.check_stability = level_cut.check_stability = recorded
    text, argv = io.StringIO(), sys.argv
    sys.argv = [argv[0], store, entry]
    try:
        with contextlib.redirect_stdout(text):
            cut_entry.main()
    finally:
        sys.argv = argv
        assembly.check_stability = level_cut.check_stability = plain
    for line in text.getvalue().splitlines():
        say(line)
    Path(out).write_bytes(pickle.dumps(calls))
    say(f"{len(calls)} checks recorded in {out}")


def _label(args: tuple, kwargs: dict, res) -> str:
    names = {b.name for b in args[0]}
    level = "brain" if "thalamus" in names else "head" if "brain" in names else "+".join(sorted(names))
    verdict = "stands" if res.stable else "fails"
    return f"{level[:28]:28s} {kwargs.get('pose', '?'):9s} {verdict:6s} {res.steps:4d} steps"


def _replay(calls_path: str, out: str, former: str, cold: bool, only: list[int] | None) -> None:
    if former:
        import stability_checks

        stability_checks._load_former(former)
    import pybullet

    from nestcraft.tasks.stability import assembly

    stepping = [0.0]
    step = pybullet.stepSimulation

    def timed_step(*args, **kwargs):
        c0 = _cpu()
        try:
            return step(*args, **kwargs)
        finally:
            stepping[0] += _cpu() - c0

    pybullet.stepSimulation = timed_step
    calls = pickle.loads(Path(calls_path).read_bytes())
    rows = []
    for i, (args, kwargs, _) in enumerate(calls):
        if only is not None and i not in only:
            continue
        if cold:
            assembly._HULLS.clear()
            for name in ("_SHAPES", "_WORLD_CACHE"):  # caches a newer version may keep
                getattr(assembly, name, {}).clear()
        stepping[0] = 0.0
        c0 = _cpu()
        res = assembly.check_stability(*args, **kwargs)
        rows.append((i, _cpu() - c0, stepping[0], res))
    Path(out).write_bytes(pickle.dumps(rows))


def _pairs(calls_path: str, former: str, repeat: int, cold: bool, only: str) -> None:
    calls = pickle.loads(Path(calls_path).read_bytes())
    tmp = Path(calls_path).with_suffix(".replay")
    tmp.mkdir(exist_ok=True)
    best: dict[str, dict[int, float]] = {"former": {}, "now": {}}
    outside: dict[str, dict[int, float]] = {"former": {}, "now": {}}
    same: dict[str, bool] = {"former": True, "now": True}
    for r in range(repeat):
        for side in ("former", "now"):
            out = tmp / f"{side}{r}.pkl"
            cmd = [sys.executable, str(HERE), "replay", calls_path, str(out)]
            cmd += ["--former", former] if side == "former" else []
            cmd += ["--cold"] if cold else []
            cmd += ["--only", only] if only else []
            subprocess.run(cmd, check=True)
            for i, cpu, stepping, res in pickle.loads(out.read_bytes()):
                best[side][i] = min(cpu, best[side].get(i, cpu))
                outside[side][i] = min(cpu - stepping, outside[side].get(i, cpu))
                if res != calls[i][2]:
                    same[side] = False
                    say(f"  {side} run {r}: check {i} DIFFERS from the recorded result")
    say(f"check  {'level (its bodies)':28s} pose      verdict      steps  cpu_s {former[:10]} -> now, "
        f"outside stepping (best of {repeat})")
    total = [0.0, 0.0, 0.0, 0.0]
    for i in sorted(best["now"]):
        args, kwargs, res = calls[i]
        a, b, c, d = best["former"][i], best["now"][i], outside["former"][i], outside["now"][i]
        total = [t + x for t, x in zip(total, (a, b, c, d), strict=True)]
        say(f"{i:5d}  {_label(args, kwargs, res)}  {a:6.3f} -> {b:6.3f},  {c:6.3f} -> {d:6.3f}")
    say(f"total {total[0]:.2f} -> {total[1]:.2f} CPU s, outside stepping {total[2]:.2f} -> {total[3]:.2f}; results "
        f"equal to the recorded ones: former {same['former']}, now {same['now']}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=("record", "replay", "pairs"))
    ap.add_argument("paths", nargs="+")
    ap.add_argument("--former", default="")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cold", action="store_true")
    ap.add_argument("--only", default="")
    a = ap.parse_args()
    only = [int(x) for x in a.only.split(",")] if a.only else None
    if a.mode == "record":
        _record(*a.paths)
    elif a.mode == "replay":
        _replay(a.paths[0], a.paths[1], a.former, a.cold, only)
    else:
        if not a.former:
            raise SystemExit("pairs needs --former REV")
        _pairs(a.paths[0], a.former, a.repeat, a.cold, a.only)


if __name__ == "__main__":
    main()
