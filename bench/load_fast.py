"""The load step as a build's worker runs it, per structure and phase, on a git revision and on the checkout.

Each round runs this script's `--side` mode once on a snapshot of REV (`git archive`, laid out as the installed
package) and once on the checkout, in fresh processes, alternating, so both see the same machine load. A side
runs, per structure of the entry, what `load_structure` does (its source read and meshed, the surface prepared
and checked, the source file hashed, the artifact built and put into a fresh store) and prints CPU seconds
(user + sys) of each phase and the artifact's ref: its content hash covers the vertices' and faces' bytes, the
report and the repairs, so equal refs mean byte-identical surfaces. The summary gives per structure the least
CPU of the rounds, before and after, and whether every run gave the same ref.

    .venv/bin/python bench/load_fast.py [--entry catalog/colin27.yaml] [--rev HEAD] [--rounds 2] [--only head]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PHASES = ("read", "prepare", "digest", "put")
sys.path.insert(0, str(ROOT / "bench"))

from load_before_after import LAUNCH, snapshot  # noqa: E402  (REV's packages, and a script run against them)


def say(line: str) -> None:
    """One line on stdout, flushed."""
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def side(entry_path: str, only: set[str], store_dir: str) -> None:
    """Load every structure (or those in `only`) as `load_structure` does; one JSON line per structure."""
    import nestcraft.tasks.input.load as load
    from nestcraft.catalog import load_entry
    from nestcraft.hashing import file_digest
    from nestcraft.sources import resolve_sources
    from nestcraft.store import Store

    say(json.dumps({"module": load.__file__}))
    entry = load_entry(entry_path)
    paths = resolve_sources(entry, Path(entry_path).resolve().parent)
    store = Store(store_dir)
    for s in entry.structures:
        if only and s.name not in only:
            continue
        path, source = paths[s.name], s.source.model_dump()
        path = str(path) if path else None
        cpu = {}
        c0 = _cpu()
        vertices, faces, notes = load.read_structure(path, source)
        c1 = _cpu()
        label = path or f"{s.name} (procedural {source.get('procedural')})"
        surface = load.prepare_surface(vertices, faces, source=label, meshed=load.meshed_from_volume(source))
        c2 = _cpu()
        digest = file_digest(path) if path else "procedural"
        c3 = _cpu()
        ref, _ = store.put("surface", load.surface_dataset(surface, s.name, digest))
        c4 = _cpu()
        cpu = dict(zip(PHASES, (c1 - c0, c2 - c1, c3 - c2, c4 - c3), strict=True))
        say(json.dumps({"name": s.name, "cpu": cpu, "ref": ref, "notes": notes, "faces": len(surface.faces)}))


def run_side(cmd: list[str], tmp: Path) -> dict[str, dict]:
    """name -> {cpu, ref, ...} from one side run into a fresh store."""
    with tempfile.TemporaryDirectory(dir=tmp) as store:
        done = subprocess.run([*cmd, "--store", store], capture_output=True, text=True, cwd=ROOT)
    if done.returncode:
        raise SystemExit(f"side failed ({' '.join(cmd)}):\n{done.stderr[-3000:]}")
    out = done.stdout
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    return {r["name"]: r for r in rows if "name" in r}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--entry", default="catalog/colin27.yaml")
    ap.add_argument("--rev", default="HEAD")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--only", default="")
    ap.add_argument("--side", action="store_true", help="(internal) run one side in this process")
    ap.add_argument("--store", default="")
    args = ap.parse_args()
    only = {n for n in args.only.split(",") if n}
    if args.side:
        side(args.entry, only, args.store)
        return
    me = [str(Path(__file__).resolve()), "--side", "--entry", args.entry, "--only", args.only]
    with tempfile.TemporaryDirectory() as tmp:
        base = snapshot(args.rev, Path(tmp))
        launcher = Path(tmp) / "launch.py"
        launcher.write_text(LAUNCH.format(snapshot=str(base)))
        before, after = [], []
        for _ in range(args.rounds):
            before.append(run_side([sys.executable, str(launcher), *me], Path(tmp)))
            after.append(run_side([sys.executable, *me], Path(tmp)))
    say(f"CPU s (user+sys), least of {args.rounds} rounds, {args.rev} -> checkout; phases " + "/".join(PHASES))
    say(f"{'structure':<20}{'before':>8}{'after':>8}  {'before phases':<24}{'after phases':<24}refs")
    totals = [0.0, 0.0]
    for name in before[0]:
        sums = [min(sum(r[name]["cpu"].values()) for r in runs) for runs in (before, after)]
        phases = ["/".join(f"{min(r[name]['cpu'][p] for r in runs):.2f}" for p in PHASES) for runs in (before, after)]
        same = len({r[name]["ref"] for r in before + after}) == 1
        totals = [totals[0] + sums[0], totals[1] + sums[1]]
        say(f"{name:<20}{sums[0]:>8.2f}{sums[1]:>8.2f}  {phases[0]:<24}{phases[1]:<24}"
            f"{'same ' + after[0][name]['ref'] if same else 'DIFFERENT'}")
    say(f"{'total':<20}{totals[0]:>8.2f}{totals[1]:>8.2f}")


if __name__ == "__main__":
    main()
