"""Issue 14's before/after table: the user-facing commands of two checkouts, timed in one run on one machine.

Usage (the lead's end-of-session run; `--suite` adds ~45 min):

    .venv/bin/python bench/before_after.py --before /tmp/before --after . --repeat 3 --suite \
        --out /tmp/before_after.md

`--before` and `--after` are checkouts with their own `.venv` (the before one a `git worktree` of 68820fe whose
copied venv points at it). Every command is a fresh process with a fresh Prefect home and store (the warm build
reuses its cold build's), and the repos alternate run by run (before, after, before, after...) so that load
drifts hit both alike. Rows: `nestcraft --help`; `nestcraft unfold` of each `--meshes` mesh; `nestcraft build
catalog/colin27.yaml` cold (wall and the pipeline seconds the build prints: both the old '(N s pipeline, M s
Prefect start-up)' and the new 'N s wall: ... s pipeline' summary parse) and warm; with `--suite` the README's
test command `infra/test.sh` and the fast loop `infra/test.sh --fast` (a repo whose test.sh has no `--fast`
gets "none"), wall seconds and pytest's counts. Each row records the load average at its start and end; the
header names the machine and both commits. A failed command (exit code not 0) is a result too: its cell says
how many runs failed, and the raw figures keep its last line and CPU seconds. Prints the markdown table, then
the raw figures.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV = {"PYOPENGL_PLATFORM": "egl", "PREFECT_SERVER_ANALYTICS_ENABLED": "false", "DO_NOT_TRACK": "1",
       "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "120", "PREFECT_LOGGING_LEVEL": "WARNING",
       "COLUMNS": "1000"}  # rich never wraps the build's summary line (tables keep their own width)
# A hung command must not stall the whole table (seconds; a bench limit, not the product's).
TIMEOUT = {"help": 300, "unfold": 1200, "build": 2400, "suite": 5400}
PIPELINE = re.compile(r"([0-9]+(?:\.[0-9]+)?) s pipeline")
NEW_SPLIT = re.compile(r"([\d.]+) s wall: ([\d.]+) s imports, ([\d.]+) s start-up, ([\d.]+) s pipeline, "
                       r"([\d.]+) s finishing")
OLD_SPLIT = re.compile(r"([\d.]+) s \(([\d.]+) s pipeline, ([\d.]+) s Prefect start-up\)")
PYTEST_COUNT = re.compile(r"(\d+) (passed|failed|errors?|skipped|deselected|xfailed|xpassed)\b")


def say(line: str) -> None:
    """A progress line on stderr (the table goes to stdout)."""
    sys.stderr.write(line + "\n")
    sys.stderr.flush()


def load() -> list[float]:
    """The 1, 5 and 15 minute load averages."""
    return [round(x, 2) for x in os.getloadavg()]


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def clean_env(home: Path) -> dict[str, str]:
    """This environment without any Prefect or nestcraft setting (no API URL, store or results folder leaks
    in), plus the quiet defaults and a fresh `PREFECT_HOME`."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PREFECT_", "NESTCRAFT_")) and k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    return {**env, **ENV, "PREFECT_HOME": str(home)}


def parse_build(output: str) -> dict[str, float]:
    """The seconds a build's summary line reports, in either commit's format."""
    figures: dict[str, float] = {}
    if m := NEW_SPLIT.search(output):
        figures = dict(zip(("reported_wall", "imports", "startup", "pipeline", "finishing"),
                           map(float, m.groups()), strict=True))
    elif m := OLD_SPLIT.search(output):
        figures = dict(zip(("reported_wall", "pipeline", "startup"), map(float, m.groups()), strict=True))
    elif m := PIPELINE.search(output):
        figures = {"pipeline": float(m[1])}
    if m := re.search(r"(\d+) PDF pages", output):
        figures["pdf_pages"] = float(m[1])
    return figures


def parse_unfold(output: str) -> dict[str, float]:
    """The figures of `nestcraft unfold`'s summary table (faces, cut edges, patches, pages, unfold s, total s:
    the same columns in both commits), from the header row ('┃ faces ┃ ...') and the first data row after it."""
    lines = output.splitlines()
    for i, line in enumerate(lines):
        if "┃" in line and "unfold s" in line:
            names = [c.strip() for c in line.strip().strip("┃").split("┃")]
            for row in lines[i + 1:]:
                if row.strip().startswith("│"):
                    cells = [c.strip() for c in row.strip().strip("│").split("│")]
                    figures = {}
                    for name, value in zip(names, cells, strict=False):
                        if m := re.fullmatch(r"([\d.]+)( mm)?", value):
                            figures[name.replace(" ", "_")] = float(m[1])
                    return figures
    return {}


def parse_pytest(output: str) -> dict[str, float]:
    """pytest's final counts ('412 passed, 2 skipped in 1001.2s'), from its last summary line."""
    for line in reversed(output.splitlines()):
        counts = PYTEST_COUNT.findall(line)
        if counts and re.search(r" in [\d.]+s", line):
            figures = {("errors" if kind.startswith("error") else kind): float(n) for n, kind in counts}
            if m := re.search(r" in ([\d.]+)s", line):
                figures["pytest_s"] = float(m[1])
            return figures
    return {}


@dataclass
class Run:
    """One timed process."""

    repo: str
    k: int
    wall: float
    rc: int
    load0: list[float]
    load1: list[float]
    figures: dict[str, float] = field(default_factory=dict)
    last: str = ""
    cpu: float = 0.0  # user + system seconds of the process and the children it reaped (its Prefect server;
    # not a forkserver's step workers): on a busy machine a lower bound of the quiet wall time


@dataclass
class Row:
    """One line of the table: the runs of both repos, the load at its start and end."""

    name: str
    kind: str  # wall | pipeline | suite
    runs: list[Run] = field(default_factory=list)
    load0: list[float] = field(default_factory=list)
    load1: list[float] = field(default_factory=list)
    none: list[str] = field(default_factory=list)  # repos with no such command


def timed(repo_label: str, k: int, argv: list[str], cwd: Path, home: Path, timeout: float) -> tuple[Run, str]:
    """Run `argv` in `cwd` in its own process group (killed whole on timeout); its wall seconds and output."""
    env = clean_env(home)
    l0, cpu0, t0 = load(), _children_cpu(), time.perf_counter()
    proc = subprocess.Popen(argv, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
        rc = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        rc, out = -9, (out or "") + f"\nTIMEOUT after {timeout:.0f} s"
    except BaseException:  # Ctrl-C: the command's own session does not get the SIGINT, so stop it here
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        raise
    wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    lines = [ln.strip() for ln in out.splitlines() if re.search(r"\w", ln)]  # not a table's border
    run = Run(repo_label, k, round(wall, 3), rc, l0, load(), cpu=round(cpu, 2),
              last=(lines[-1] if lines else "")[:400])
    say(f"  {repo_label:6s} #{k} {' '.join(argv[-6:])[:90]}: {wall:.1f} s ({cpu:.1f} s CPU), exit {rc}")
    return run, out


def cell(runs: list[Run], key: str | None) -> tuple[str, float | None]:
    """A cell 'median (min)' over the runs that succeeded, with the failures counted; and the median."""
    ok = [r for r in runs if r.rc == 0]
    values = [r.wall if key is None else r.figures[key] for r in ok if key is None or key in r.figures]
    bad = len(runs) - len(ok)
    note = f" [{bad}/{len(runs)} failed: exit {', '.join(str(r.rc) for r in runs if r.rc != 0)}]" if bad else ""
    if not values:
        return ("failed" + note) if runs else "-", None
    med = statistics.median(values)
    text = f"{med:.1f}" if len(values) == 1 else f"{med:.1f} ({min(values):.1f})"
    return text + note, med


def suite_cell(runs: list[Run]) -> str:
    """Wall seconds and pytest's counts of each suite run."""
    parts = []
    for r in runs:
        f = r.figures
        counts = ", ".join(f"{int(f[k])} {k}" for k in ("passed", "failed", "errors", "skipped", "deselected")
                           if k in f) or "no counts"
        parts.append(f"{r.wall:.0f} s: {counts} (exit {r.rc})")
    return "; ".join(parts) or "-"


def table(rows: list[Row], labels: list[str]) -> list[str]:
    """The markdown table: before, after, before / after, load at the row's start and end."""
    out = ["| row | " + " | ".join(labels) + " | before / after | load 1-min start → end |",
           "|---|" + "---|" * len(labels) + "---|---|"]
    for row in rows:
        cells, meds = [], []
        for label in labels:
            runs = [r for r in row.runs if r.repo == label]
            if label in row.none:
                cells.append("none")
                meds.append(None)
            elif row.kind == "suite":
                cells.append(suite_cell(runs))
                meds.append(statistics.median([r.wall for r in runs]) if runs else None)
            else:
                text, med = cell(runs, "pipeline" if row.kind == "pipeline" else None)
                patches = sorted({int(r.figures["patches"]) for r in runs if "patches" in r.figures})
                if patches and patches != [1]:  # e.g. the old unfolder's fallback split under load
                    text += f" [patches {', '.join(map(str, patches))}]"
                cells.append(text)
                meds.append(med)
        ratio = (f"{meds[0] / meds[1]:.1f}×" if len(meds) == 2 and meds[0] and meds[1] else "-")
        loads = f"{row.load0[0]:.2f} → {row.load1[0]:.2f}" if row.load0 and row.load1 else "-"
        out.append(f"| {row.name} | " + " | ".join(cells) + f" | {ratio} | {loads} |")
    return out


def machine(repos: dict[str, Path]) -> list[str]:
    """Who ran where: CPU, cores, memory, kernel, each checkout's commit and its package versions."""
    model = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                  if ln.startswith("model name")), platform.processor() or "?")
    mem = next((ln.split()[1] for ln in Path("/proc/meminfo").read_text().splitlines()
                if ln.startswith("MemTotal")), "0")
    lines = [f"- machine: {os.cpu_count()} cores (nproc {len(os.sched_getaffinity(0))}), {model}, "
             f"{int(mem) / 2**20:.1f} GiB, {platform.system()} {platform.release()}",
             f"- started {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}, load {load()}"]
    for label, repo in repos.items():
        git = ["git", "-C", str(repo)]
        head = subprocess.run([*git, "log", "-1", "--format=%h %s"], capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run([*git, "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True).stdout.splitlines()
        versions = subprocess.run(
            [str(repo / ".venv/bin/python"), "-c", "import sys; from importlib.metadata import version as v; "
             "print(sys.version.split()[0], *(f'{p} {v(p)}' for p in ('prefect', 'numpy', 'trimesh', 'pymeshlab')))"],
            capture_output=True, text=True).stdout.strip()
        lines.append(f"- {label}: `{repo}` at {head[:100]}" + (f" (+{len(dirty)} uncommitted files)" if dirty else "")
                     + f"; Python {versions}")
    return lines


def warm_up(repos: dict[str, Path]) -> None:
    """Compile each checkout's modules and run `--help` once untimed, so neither repo's first timed run pays
    for writing .pyc files or a cold disk cache the other does not."""
    for repo in repos.values():
        dirs = [str(repo / d) for d in ("nestcraft", "tasks", "flows") if (repo / d).is_dir()]
        subprocess.run([str(repo / ".venv/bin/python"), "-m", "compileall", "-q", *dirs], capture_output=True)
        with tempfile.TemporaryDirectory() as home:
            subprocess.run([str(repo / ".venv/bin/nestcraft"), "--help"], cwd=repo, env=clean_env(Path(home)),
                           capture_output=True)


def has_fast_loop(repo: Path) -> bool:
    """Whether the checkout's test command has the `--fast` developer loop."""
    test = repo / "infra/test.sh"
    return test.is_file() and "--fast" in test.read_text()


def measure(repos: dict[str, Path], args: argparse.Namespace, tmp: Path, rows: list[Row], done) -> None:
    """Every row into `rows` (each as it starts), the repos alternating run by run; `done()` after each run
    (writes the table so far)."""

    def simple(name: str, kind: str, make, repeat: int, timeout: float) -> None:
        row = Row(name, "wall", load0=load())
        rows.append(row)
        say(f"{name} ({kind}):")
        for k in range(repeat):
            for label, repo in repos.items():
                home, argv = make(label, repo, k)
                run, out = timed(label, k, argv, repo, home, timeout)
                run.figures = parse_unfold(out) if kind == "unfold" else {}
                row.runs.append(run)
                done()
        row.load1 = load()

    def nc(repo: Path) -> str:
        return str(repo / ".venv/bin/nestcraft")

    simple("`nestcraft --help` wall s", "help",
           lambda label, repo, k: (tmp / f"help-{label}-{k}", [nc(repo), "--help"]), args.repeat, TIMEOUT["help"])
    for mesh in filter(None, args.meshes.split(",")):
        def unfold(label: str, repo: Path, k: int, mesh: str = mesh) -> tuple[Path, list[str]]:
            base = tmp / f"unfold-{mesh}-{label}-{k}"
            return base / "home", [nc(repo), "unfold", str(repo / f"tests/data/takahashi/{mesh}.off"),
                                   "-o", str(base / f"{mesh}.pdf"), "--store", str(base / "store.zarr")]
        simple(f"`nestcraft unfold {mesh}` wall s", "unfold", unfold, args.repeat, TIMEOUT["unfold"])

    if not args.skip_build:
        n = args.build_repeat or args.repeat
        for phase in ("cold", "warm"):
            wall, pipe = Row(f"`nestcraft build colin27` {phase}: wall s", "wall", load0=load()), \
                Row(f"`nestcraft build colin27` {phase}: pipeline s", "pipeline")
            pipe.runs, pipe.load0 = wall.runs, wall.load0  # the same runs, read for their pipeline seconds
            rows += [wall, pipe]
            say(f"build colin27 {phase}:")
            for k in range(n):
                for label, repo in repos.items():
                    base = tmp / f"build-{label}-{k}"  # the warm build reuses its cold build's home and store
                    argv = [nc(repo), "build", args.entry, "--out", str(base / "out"), "--store",
                            str(base / "store.zarr")]
                    run, out = timed(label, k, argv, repo, base / "home", TIMEOUT["build"])
                    run.figures = parse_build(out)
                    run.last = next((ln.strip() for ln in reversed(out.splitlines()) if " s pipeline" in ln),
                                    run.last)[:400]  # the summary line, not its last wrapped part
                    wall.runs.append(run)
                    done()
            wall.load1 = pipe.load1 = load()

    if args.suite:
        for name, extra in (("test suite (`infra/test.sh`)", []), ("fast loop (`infra/test.sh --fast`)", ["--fast"])):
            row = Row(name + (f" + `{args.suite_args}`" if args.suite_args else ""), "suite", load0=load())
            rows.append(row)
            say(f"{name}:")
            for label, repo in repos.items():
                if extra and not has_fast_loop(repo):
                    row.none.append(label)
                    continue
                argv = ["bash", "infra/test.sh", *extra, *args.suite_args.split()]
                run, out = timed(label, 0, argv, repo, tmp / f"suite-{label}{extra}", TIMEOUT["suite"])
                run.figures = parse_pytest(out)
                row.runs.append(run)
                done()
            row.load1 = load()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", type=Path, default=Path("/tmp/before"))
    parser.add_argument("--after", type=Path, default=ROOT)
    parser.add_argument("--repos", default="before,after", help="which of the two to run (e.g. 'before' alone)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per repo of each row (median and min)")
    parser.add_argument("--build-repeat", type=int, default=0, help="cold + warm builds per repo (default: --repeat)")
    parser.add_argument("--meshes", default="octa-008,bunny-128,mannequin-1376",
                        help="comma-separated Takahashi meshes to unfold (tests/data/takahashi/<name>.off)")
    parser.add_argument("--entry", default="catalog/colin27.yaml", help="the catalog entry built cold and warm")
    parser.add_argument("--skip-build", action="store_true", help="no catalog builds")
    parser.add_argument("--suite", action="store_true", help="also the full test suite and the fast loop")
    parser.add_argument("--suite-args", default="", help="more pytest arguments for both suite rows (to check "
                        "the harness on one test file; the table's suite rows leave it empty)")
    parser.add_argument("--out", type=Path, help="also write the table and raw figures here (markdown)")
    parser.add_argument("--json", type=Path, help="also write the raw figures here")
    args = parser.parse_args(argv)
    chosen = [r for r in args.repos.split(",") if r]
    repos = {label: path.resolve() for label, path in (("before", args.before), ("after", args.after))
             if label in chosen}
    for label, repo in repos.items():
        if not (repo / ".venv/bin/nestcraft").is_file():
            parser.error(f"--{label} {repo}: no .venv/bin/nestcraft there")
    head = machine(repos)
    say("\n".join(head))
    warm_up(repos)
    t0 = time.perf_counter()
    rows: list[Row] = []

    def report(final: bool) -> str:
        state = "finished" if final else "partial: stopped or still running"
        text = ["## Issue 14: before / after (one run, one machine)", "", *head,
                f"- {state} {time.strftime('%H:%M:%S UTC', time.gmtime())} after {time.perf_counter() - t0:.0f} s; "
                f"--repeat {args.repeat}; cells: median (min) seconds; before / after: ratio of the medians", "",
                *table(rows, list(repos)), "", "### Raw figures", "",
                "| row | repo | # | wall s | CPU s | exit | load 1/5/15 start | end | figures | last line |",
                "|---|---|---|---|---|---|---|---|---|---|"]
        for row in rows:
            if row.kind == "pipeline":
                continue  # the same runs as the wall row above it
            for r in row.runs:
                last = r.last.replace("|", "/")[:160]
                text.append(f"| {row.name} | {r.repo} | {r.k} | {r.wall:.2f} | {r.cpu:.1f} | {r.rc} | {r.load0} | "
                            f"{r.load1} | {json.dumps(r.figures)} | {last} |")
        if args.out:
            args.out.write_text("\n".join(text) + "\n")
        if args.json:
            args.json.write_text(json.dumps({"machine": head, "rows": [asdict(r) for r in rows]}, indent=1))
        return "\n".join(text) + "\n"

    def stop(signum: int, _frame) -> None:
        raise SystemExit(128 + signum)  # a SIGTERM ends the run like Ctrl-C: the running command is killed

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # also when started in the background
    final = False
    try:
        with tempfile.TemporaryDirectory(prefix="nestcraft-before-after-") as tmp:
            measure(repos, args, Path(tmp), rows, lambda: report(False))  # --out always holds the rows so far
        final = True
    finally:  # also on Ctrl-C: the finished rows are printed
        sys.stdout.write(report(final))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
