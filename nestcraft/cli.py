"""The `nestcraft` command: build catalog entries, approximate meshes, manage the store, run benchmarks.

Errors in the user's input (files, meshes, catalog entries, budgets) print one line naming the file and the
problem and exit with code 2. Prefect's own console logs are hidden unless `--verbose`; they still reach
the Prefect API, so runs and their logs show in the dashboard (`prefect server start`).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from nestcraft.cli_checks import (
    OneLineErrors,
    check_faces,
    check_paper,
    check_size,
    err_console,
    fail,
    one_line,
    print_error,
)
from nestcraft.errors import InputError, NestcraftError

app = typer.Typer(
    cls=OneLineErrors,
    help="nestcraft: turn anatomical 3D models into nested papercrafts (cut, fold, glue; C/M/Y layers).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
store_app = typer.Typer(help="Inspect and clean the content-addressed artifact store.", no_args_is_help=True)
bench_app = typer.Typer(help="Benchmarks that print timings and quality figures.", no_args_is_help=True)
catalog_app = typer.Typer(help="Validate and build a whole catalog folder.", no_args_is_help=True)
app.add_typer(catalog_app, name="catalog")
app.add_typer(store_app, name="store")
app.add_typer(bench_app, name="bench")

console = Console(width=None if sys.stdout.isatty() else 130)  # pipes and CI logs get full tables

WORKERS_HELP = ("Worker processes for the independent items of a step (default: $NESTCRAFT_WORKERS, else one per "
                "core); "
                "1 runs every step in this process, one after the other. The outputs are the same either way.")
STORE_HELP = "Artifact store: a folder or any fsspec URL (default: $NESTCRAFT_STORE or .nestcraft/store.zarr)."


def _quiet_prefect(verbose: bool) -> None:
    """Keep Prefect's console handlers quiet (the API handler still ships logs to the dashboard).

    Set through the environment before Prefect configures logging, and on the live handlers in case it
    already has (e.g. when the CLI runs inside another Python program).
    """
    if verbose:
        return
    for key in ("PREFECT_LOGGING_HANDLERS_CONSOLE_LEVEL", "PREFECT_LOGGING_HANDLERS_CONSOLE_FLOW_RUNS_LEVEL",
                "PREFECT_LOGGING_HANDLERS_CONSOLE_TASK_RUNS_LEVEL"):
        os.environ.setdefault(key, "CRITICAL")
    if "prefect" in sys.modules:
        import logging

        for name in ("prefect", "prefect.flow_runs", "prefect.task_runs"):
            for handler in logging.getLogger(name).handlers:
                if "Console" in type(handler).__name__:
                    handler.setLevel(logging.CRITICAL)


def _run_flow(flow_fn, *args, starting: str = "starting Prefect ...", steps=None, where: str | None = None,
              **kwargs):
    """Run a flow showing which step of how many runs: a progress bar with counts on a terminal, else one
    line per step (items, ran, cached, seconds); input errors exit 2 with one line (that names `where`, the
    input file, when the error itself does not)."""
    from nestcraft.progress import BUILD_STEPS, StepCounter, set_reporter

    steps = steps or BUILD_STEPS
    if console.is_terminal:
        from rich.markup import escape
        from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

        display = Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                           console=console, transient=True)
        bar = display.add_task(starting, total=len(steps))

        def update(st) -> None:  # the bar: steps done of the pipeline's; the text: this step's items
            display.update(bar, completed=st.index - 1, total=st.total,
                           description=escape(f"step {st.index}/{st.total} {st.name} [{st.label}]: "
                                              f"{st.done}/{st.started} items"))

        counter = StepCounter(steps, on_update=update)
    else:
        from contextlib import nullcontext

        display = nullcontext()
        counter = StepCounter(steps, on_step_done=lambda st: console.print(st.line(), highlight=False, markup=False))
    with display:
        set_reporter(counter)
        try:
            result = flow_fn(*args, **kwargs)
            counter.close()
            return result
        except NestcraftError as exc:
            counter.current = None  # the failed step's line would only repeat the error
            display_stop = getattr(display, "stop", None)
            if display_stop is not None:
                display_stop()
            fail(exc if where is None or where in str(exc) else NestcraftError(str(exc), where))
        finally:
            set_reporter(None)


def _version(value: bool) -> None:
    if value:
        from nestcraft import __version__

        console.print(f"nestcraft {__version__}", highlight=False)
        raise typer.Exit()


@app.callback()
def _main(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """nestcraft: turn anatomical 3D models into nested papercrafts (cut, fold, glue; C/M/Y layers)."""


def _open_store(store: str | None):
    """The existing store for a read command (ls, gc, verify); a missing one exits 2 and is not created."""
    import fsspec

    from nestcraft.settings import default_store
    from nestcraft.store import Store

    url = store or default_store()
    fs, root = fsspec.core.url_to_fs(url)
    if not fs.isdir(root):
        fail(NestcraftError("store not found (a build creates it; --store or $NESTCRAFT_STORE names it)", url))
    return Store(url)


@app.command()
def build(
    entry: Path = typer.Argument(..., help="Catalog entry, e.g. catalog/colin27.yaml."),
    out: Path | None = typer.Option(None, "--out", "-o", help="Output folder (default: build/<entry>/)."),
    store: str | None = typer.Option(None, "--store", help=STORE_HELP),
    workers: int | None = typer.Option(None, "--workers", "-j", min=1, help=WORKERS_HELP),
    paper: str | None = typer.Option(None, "--paper", help="Paper for this build, overriding the entry's "
                                     "options.paper: A4, A3, Letter, Legal, Tabloid or WxH in mm."),
    size_mm: float | None = typer.Option(None, "--size-mm", help="Largest dimension of the assembled model for "
                                         "this build (overrides options.size_mm)."),
    margin_mm: float | None = typer.Option(None, "--margin-mm", help="Printer margin on every side of a page "
                                           "for this build (overrides options.margin_mm, default 10)."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Show Prefect's run logs on the console."),
) -> None:
    """Run the whole pipeline for one catalog entry and write its outputs; prints a summary table.

    Every step is a cached Prefect task keyed by the content of its inputs, its parameters and its code
    version: a second build of an unchanged entry runs nothing, and changing an option re-runs only the
    steps that depend on it (--paper, --size-mm and --margin-mm change this build only, not the entry).
    """
    check_paper(paper)
    check_size("--size-mm", size_mm)
    check_size("--margin-mm", margin_mm)
    overrides = {k: v for k, v in (("paper", paper), ("size_mm", size_mm), ("margin_mm", margin_mm))
                 if v is not None}
    _quiet_prefect(verbose)
    from nestcraft.timing import Stopwatch

    if not os.environ.get("PREFECT_API_URL"):  # no dashboard to show a run in: an unchanged build is served whole
        from nestcraft.flows.reuse import reuse_build

        clock = Stopwatch()
        try:
            reused = reuse_build(entry, out, store, overrides or None)  # the same bytes as a checked build's
        except NestcraftError:
            reused = None  # the preflight says what is wrong
        if reused is not None:
            _print_build(reused, clock)
            return
    _preflight(entry, overrides)  # before Prefect starts: bad entries and sources fail fast and quietly
    from nestcraft.flows.build import build_model
    from nestcraft.workers import step_workers

    _quiet_prefect(verbose)
    clock = Stopwatch()
    extra = {"overrides": overrides} if overrides else {}
    with step_workers(workers) as pool:
        pool.warm()  # the workers start while Prefect's server does
        result = _run_flow(build_model, str(entry), str(out) if out else None, store, pool.workers, where=str(entry),
                           **extra)
    _print_build(result, clock)


def _preflight(entry: Path, overrides: dict) -> None:
    """Validate the entry, its options with this build's overrides, and its source files (paths, emptiness,
    volume headers) in this process, so a bad input exits 2 before Prefect or any worker starts."""
    from nestcraft.catalog import Options, load_entry
    from nestcraft.sources import check_sources

    try:
        parsed = load_entry(entry)
        if overrides:
            try:
                Options.model_validate({**parsed.options.model_dump(), **overrides})
            except ValueError as exc:  # pydantic's ValidationError: e.g. a margin wider than the paper
                from nestcraft.catalog import describe_errors

                raise NestcraftError(describe_errors(exc, "options"), f"{entry} (with the command's options)") \
                    from None
        check_sources(parsed, entry.resolve().parent)
    except NestcraftError as exc:
        fail(exc)


def fidelity_warnings(stats: dict, budget: str = "--faces") -> list[str]:
    """The fidelity tolerances a papermesh misses (`Tolerances.fidelity_misses` of its approximation stats),
    with what to raise: a papermesh far from its structure still builds, but it should not pass unnoticed."""
    from nestcraft.tolerances import TOL

    misses = TOL.fidelity_misses(stats.get("mean_error") or 0.0, stats.get("hausdorff") or 0.0,
                                 stats.get("bbox_diag") or 1.0)
    return [f"{m} with {stats.get('faces')} faces: a larger face budget ({budget}) follows the structure closer"
            for m in misses]


def _print_build(result, clock) -> None:
    steps = Table(title=f"{result.entry}: steps", title_justify="left")
    for col in ("step", "item", "status", "seconds"):
        steps.add_column(col, justify="right" if col == "seconds" else "left")
    for r in result.records:
        steps.add_row(r.step, r.label, "cached" if r.cached else "ran", f"{r.seconds:.2f}")
    console.print(steps)
    groups = Table(title=f"{result.entry}: papermeshes", title_justify="left")
    for col in ("group", "inside", "faces", "mean err", "Hausdorff", "min angle", "min edge", "moved"):
        groups.add_column(col, justify="left" if col in ("group", "inside") else "right")
    for g, s in result.groups.items():
        diag = s.get("bbox_diag") or 1.0
        groups.add_row(
            g, s.get("parent") or "-", str(s.get("faces")),
            f"{100 * s.get('mean_error', 0) / diag:.2f} %", f"{100 * s.get('hausdorff', 0) / diag:.2f} %",
            f"{s.get('min_angle_deg', 0):.1f}°", f"{s.get('min_edge_mm', 0):.1f} mm",
            f"{s.get('max_move_mm', 0):.2f} mm" if s.get("max_move_mm") else "-",
        )
    console.print(groups)
    for g, s in result.groups.items():
        for line in fidelity_warnings(s, f"options.faces, or groups: {{{g}: {{faces: N}}}}"):
            console.print(f"warning: papermesh {g!r}: {line}", markup=False, highlight=False)
    if result.levels:
        levels = Table(title=f"{result.entry}: cut levels", title_justify="left")
        for col in ("level", "view", "cuts tried", "pieces", "largest move", "largest turn", "seconds"):
            levels.add_column(col, justify="left" if col in ("level", "pieces") else "right")
        for g, lv in result.levels.items():
            bodies = [b for pose in lv["stability"].get("poses", {}).values() for b in pose]
            move = max((b["rest_move_mm"] for b in bodies), default=None)  # after settling: the 2 mm test
            turn = max((b["rest_turn_deg"] for b in bodies), default=None)
            levels.add_row(g, f"#{lv['view_rank']}", str(sum(a["cut_s"] > 0 for a in lv["attempts"])),
                           ", ".join(f"{p} ({n})" for p, n in lv["faces"].items()),
                           "-" if move is None else f"{move:.2f} mm", "-" if turn is None else f"{turn:.2f}°",
                           f"{lv['seconds']:.1f}")
        console.print(levels)
    pieces = Table(title=f"{result.entry}: pieces", title_justify="left")
    for col in ("piece", "faces", "cut edges", "patches"):
        pieces.add_column(col, justify="left" if col == "piece" else "right")
    for name, pc in result.pieces.items():
        pieces.add_row(name, str(pc["faces"]), str(pc["cut_edges"]), str(pc["patches"]))
    console.print(pieces)
    ran = sum(not r.cached for r in result.records)
    how = ("the last build reused whole (entry, sources, code and outputs unchanged; Prefect not started)"
           if result.reused else f"{ran} ran, {len(result.records) - ran} cached")
    console.print(f"{len(result.records)} steps, {how}; {clock.split(result).line()}; {result.pages} PDF pages "
                  f"at {result.size_mm:.0f} mm ({result.sheets} sheets, {result.patches} patches, "
                  f"{100 * result.area_used:.0f} % of the printable area used); outputs in {result.out_dir}/")


@app.command()
def unfold(
    mesh: Path = typer.Argument(..., help="Closed triangle mesh (STL, OBJ, PLY, OFF, GLB)."),
    out: Path = typer.Option(..., "--out", "-o", help="Output PDF (duplex: fronts and mirrored backs)."),
    faces: int | None = typer.Option(None, "--faces", "-f", help="First approximate the mesh by a papermesh "
                                     "with at most this many faces; without it the mesh is unfolded as it is."),
    paper: str = typer.Option("A4", "--paper", help="A4, A3, Letter, Legal, Tabloid or WxH in mm (e.g. 250x350)."),
    margin_mm: float | None = typer.Option(None, "--margin-mm", help="Printer margin on every side of a page "
                                           "(default 10 mm)."),
    size_mm: float | None = typer.Option(None, "--size-mm", help="Largest dimension of the assembled model "
                                         "(default: the largest size at which the patch fits one page)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the cut-tree search (same seed, same PDF)."),
    svg: Path | None = typer.Option(None, "--svg", help="Also write one SVG per sheet (cut, mountain, valley "
                                    "layers for cutting plotters) into this folder."),
    net: Path | None = typer.Option(None, "--net", help="Also write the net as nestcraft-net/2 JSON."),
    allow_open: bool = typer.Option(False, "--allow-open", help="Unfold a mesh with holes instead of refusing."),
    store: str | None = typer.Option(None, "--store", help=STORE_HELP),
    as_flow: bool | None = typer.Option(None, "--flow/--no-flow", help="Run as a Prefect flow (a run in the "
                                        "dashboard; starts Prefect's temporary server unless PREFECT_API_URL names "
                                        "a running one). Default: a flow when PREFECT_API_URL is set or with "
                                        "--verbose, else the same cached steps without a flow run."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Show Prefect's run logs on the console."),
) -> None:
    """Unfold a mesh into one connected, overlap-free patch with glue tabs, laid out on the paper asked.

    The paper is A4, A3, Letter, Legal, Tabloid or WxH in mm (--paper). A patch larger than the printable area
    is split into page-sized patches that join along numbered edges. The search is counted in iterations, so
    the same mesh and seed give the same net; a mesh of thousands of faces takes minutes (--faces N first
    approximates it by a papermesh of at most N faces).

    Cut lines are solid, valley folds dashed, mountain folds dash-dot; every cut edge has exactly one tab and
    carries the same number as its tab. Steps are cached: a rerun with the same inputs is instant.
    """
    check_paper(paper)
    check_size("--size-mm", size_mm)
    check_size("--margin-mm", margin_mm)
    if margin_mm is not None:
        from nestcraft.tasks.print.paper import parse_paper

        sheet = parse_paper(paper)
        if 2 * margin_mm >= min(sheet.width_mm, sheet.height_mm):
            fail(NestcraftError(f"--margin-mm {margin_mm:g} leaves no printable area on {sheet.name} "
                                 f"({sheet.width_mm:g} x {sheet.height_mm:g} mm)"))
    check_faces(faces, str(mesh))
    if not mesh.exists():
        fail(NestcraftError("file not found", str(mesh)))
    if mesh.is_dir():
        fail(NestcraftError("is a folder, not a mesh file", str(mesh)))
    _quiet_prefect(verbose)
    from nestcraft.flows.unfold import unfold_direct, unfold_mesh
    from nestcraft.progress import UNFOLD_STEPS

    _quiet_prefect(verbose)
    if as_flow is None:
        as_flow = verbose or bool(os.environ.get("PREFECT_API_URL"))
    t0 = time.perf_counter()
    extra = {"margin_mm": margin_mm} if margin_mm is not None else {}
    run = _run_flow(unfold_mesh if as_flow else unfold_direct, str(mesh), str(out), faces, paper, size_mm, seed,
                    str(svg) if svg else None, str(net) if net else None, allow_open, store,
                    starting="starting Prefect ..." if as_flow else "unfolding ...", steps=UNFOLD_STEPS, **extra)
    table = Table(title=escape(f"{mesh.name} -> {out}"), title_justify="left")
    for col in ("faces", "cut edges", "patches", "sheets", "PDF pages", "size", "unfold s", "total s",
                "steps cached"):
        table.add_column(col, justify="right")
    st = run.unfold_stats
    cached = sum(r.cached for r in run.records)
    table.add_row(str(st.get("n_faces", "-")), str(run.cut_edges), str(run.patches), str(run.sheets),
                  str(run.pages), f"{run.size_mm:.1f} mm", f"{st['seconds']:.2f}", f"{time.perf_counter() - t0:.1f}",
                  f"{cached}/{len(run.records)}")
    console.print(table)
    for line in fidelity_warnings(run.approx_stats or {}):
        console.print(f"warning: papermesh: {line}", markup=False, highlight=False)
    from nestcraft.tolerances import TOL

    if run.min_edge_mm is not None and run.min_edge_mm < TOL.min_edge_mm - 1e-6:
        fix = ("fewer --faces, or a larger --size-mm" if faces is not None else
               "--faces N to approximate the mesh by N faces with longer edges, or a larger --size-mm")
        console.print(f"warning: the shortest edge prints at {run.min_edge_mm:.2f} mm at {run.size_mm:.0f} mm, under "
                      f"the {TOL.min_edge_mm:g} mm that folds and numbers well: give {fix} (a larger net is split "
                      "over pages)", markup=False, highlight=False)
    if st["n_patches"] != run.patches:
        console.print(f"the unfolder made {st['n_patches']} patch(es), split into {run.patches} to fit the "
                      "printable area (numbered edges join them)", markup=False, highlight=False)
    for f in run.files:
        console.print(f"wrote {f}", markup=False, highlight=False)


@app.command()
def approximate(
    mesh: Path = typer.Argument(..., help="Input mesh (STL, OBJ, PLY, OFF, GLB)."),
    faces: int = typer.Option(150, "--faces", "-f", help="Face budget of the papermesh."),
    out: Path = typer.Option(..., "--out", "-o", help="Output papermesh (.ply, .stl, .obj, .off)."),
    size_mm: float = typer.Option(200.0, "--size-mm", help="Print size of the largest dimension (mm); "
                                  "sets the 5 mm minimum edge."),
    seed: int = typer.Option(0, help="Random seed (sampling)."),
) -> None:
    """Approximate one mesh by a closed genus-0 papermesh (shrink-wrap + quadric simplification).

    Prints the fidelity figures: symmetric mean and Hausdorff distance (in % of the bounding-box diagonal),
    the smallest angle and edge at print scale, and the time taken.
    """
    check_size("--size-mm", size_mm)
    check_faces(faces, str(mesh))
    from nestcraft.tasks.input.load import prepare_surface, read_mesh
    from nestcraft.tasks.papermesh.approximate import approximate as run_approximate
    from nestcraft.tasks.print.export import write_ply

    try:
        v, f = read_mesh(mesh)
        surface = prepare_surface(v, f, str(mesh))
        if surface.report.self_intersections:
            raise NestcraftError(f"{surface.report.self_intersections} faces intersect other faces of the mesh: "
                                 "its inside is ill-defined, so no papermesh can follow it; repair it first "
                                 "(nestcraft inspect counts them)", str(mesh))
        extent = float((surface.vertices.max(0) - surface.vertices.min(0)).max())
        result = run_approximate(surface.vertices, surface.faces, faces, size_mm / extent, seed=seed)
    except NestcraftError as exc:
        fail(exc)
    if out.suffix.lower() == ".ply":
        write_ply(out, result.vertices, result.faces)
    else:
        import trimesh

        out.parent.mkdir(parents=True, exist_ok=True)
        trimesh.Trimesh(result.vertices, result.faces, process=False).export(out)
    s = result.stats
    table = Table(title=escape(f"{mesh.name} -> {out.name}"), title_justify="left")
    for col in ("input faces", "faces", "seconds", "mean err", "Hausdorff", "min angle", "min edge", "genus"):
        table.add_column(col, justify="right")
    table.add_row(str(len(surface.faces)), str(s.faces), f"{s.seconds:.2f}",
                  f"{100 * s.mean_error / s.bbox_diag:.2f} %", f"{100 * s.hausdorff / s.bbox_diag:.2f} %",
                  f"{s.min_angle_deg:.1f}°", f"{s.min_edge_mm:.1f} mm", str(s.genus))
    console.print(table)
    for note in s.notes:
        console.print(f"note: {note}", markup=False, highlight=False)


@app.command()
def inspect(mesh: Path = typer.Argument(..., help="Mesh file to check.")) -> None:
    """Check a mesh file: components, holes, non-manifold edges, genus, volume, self-intersections."""
    from nestcraft.geometry.topology import weld
    from nestcraft.meshcheck import mesh_report
    from nestcraft.tasks.input.load import read_mesh

    try:
        v, f = read_mesh(mesh)
    except NestcraftError as exc:
        fail(exc)
    import numpy as np

    v, f = weld(v, f, 1e-8 * float(np.linalg.norm(np.ptp(v, axis=0))))
    report = mesh_report(v, f)
    table = Table(title=escape(str(mesh)), title_justify="left", show_header=False)
    for key, value in vars(report).items():
        table.add_row(key, f"{value:.6g}" if isinstance(value, float) else str(value))
    console.print(table)


@app.command("check")
def check(net: Path = typer.Argument(..., help="A net export (`--net` of unfold, `<entry>.net.json` of build)."),
          allow_open: bool = typer.Option(False, "--allow-open", help="Accept boundary edges (an open mesh "
                                          "unfolded with --allow-open).")) -> None:
    """Check a saved net as the build does: every 2D face congruent to its 3D face, no two faces or tabs
    overlapping, each patch connected and on its page, every cut edge with exactly one tab and its number.

    Exit code 0 when valid, 1 with one line per problem, 2 when the file cannot be read.
    """
    import json

    from nestcraft.net import Net
    from nestcraft.netcheck import check_net

    if not net.is_file():
        fail(InputError("file not found" if not net.exists() else "is a folder, not a net file", str(net)))
    try:
        loaded = Net.load(net)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        fail(InputError(f"not a nestcraft net ({type(exc).__name__}: {exc})", str(net)))
    problems = check_net(loaded, allow_open=allow_open)
    faces = sum(len(p.faces_3d) for p in loaded.pieces)
    summary = (f"{len({p.base for p in loaded.pieces})} pieces, {len(loaded.pieces)} patches, {faces} faces, "
               f"{len(loaded.pages)} pages")
    if not problems:
        console.print(f"{net}: valid ({summary})", markup=False, highlight=False)
        return
    for line in problems:
        err_console.print(f"{net}: {line}", markup=False, highlight=False, soft_wrap=True)
    err_console.print(f"{net}: {len(problems)} problem(s) ({summary})", markup=False, highlight=False)
    raise typer.Exit(code=1)


@catalog_app.command("validate")
def catalog_validate(folder: Path = typer.Argument(Path("catalog"), help="Catalog folder.")) -> None:
    """Validate every entry of a catalog folder: its fields, that its source files exist and are readable
    formats, and that every label a volume source selects is in its volume."""
    from nestcraft.catalog import load_entry
    from nestcraft.sources import check_labels, check_sources

    if not folder.is_dir():  # as flows/catalog.py:catalog_entries, without importing Prefect
        fail(NestcraftError("catalog folder not found" if not folder.exists() else "not a folder", str(folder)))
    paths = sorted(folder.glob("*.yaml"))
    if not paths:
        fail(NestcraftError("no catalog entries (*.yaml) in this folder", str(folder)))
    bad = 0
    for path in paths:
        try:
            entry = load_entry(path)
            check_labels(entry, check_sources(entry, path.resolve().parent))
            console.print(one_line(f"ok     {path}: {entry.title} ({len(entry.structures)} structures, "
                                    f"{len(entry.group_names())} papermeshes)"),
                          markup=False, highlight=False, soft_wrap=True)
        except NestcraftError as exc:
            bad += 1
            print_error(exc)
    if bad:
        raise typer.Exit(code=2)


@catalog_app.command("build")
def catalog_build(
    folder: Path = typer.Argument(Path("catalog"), help="Catalog folder."),
    out: Path = typer.Option(Path("build"), "--out", "-o", help="Output root; each entry gets <out>/<entry>/."),
    store: str | None = typer.Option(None, "--store", help=STORE_HELP),
    only: list[str] = typer.Option([], "--only", help="Build only these entries (repeatable)."),
    force: bool = typer.Option(False, "--force", help="Build every entry, even those up to date."),
    dask: bool = typer.Option(False, "--dask", help="Spread models over a Dask cluster "
                              "($NESTCRAFT_DASK_ADDRESS, else a local one)."),
    workers: int | None = typer.Option(None, "--workers", "-j", min=1, help=WORKERS_HELP),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Show Prefect's run logs on the console."),
) -> None:
    """Rebuild the entries of a catalog folder whose inputs changed (YAML, source files, code version)."""
    _quiet_prefect(verbose)
    from nestcraft.flows.catalog import build_catalog, catalog_entries

    try:
        catalog_entries(folder, list(only) or None)  # before Prefect starts: a bad folder or name fails fast
    except NestcraftError as exc:
        fail(exc)

    flow_fn = build_catalog
    if dask:
        from nestcraft.flows.deploy import catalog_on_dask

        flow_fn = catalog_on_dask()
    from nestcraft.workers import step_workers

    with step_workers(workers) as pool:
        rows = _run_flow(flow_fn, str(folder), str(out), store, list(only) or None, force, pool.workers,
                         starting="building catalog ...")
    table = Table(title=f"catalog {folder}", title_justify="left")
    for col in ("entry", "steps", "ran", "output"):
        table.add_column(col)
    for r in rows:
        table.add_row(r["entry"], str(r["steps"]), str(r["ran"]), r["out_dir"])
    console.print(table)


@store_app.command("ls")
def store_ls(store: str | None = typer.Option(None, "--store", help=STORE_HELP)) -> None:
    """List the artifacts in the store, and which catalog entries' latest builds use them."""
    s = _open_store(store)
    users: dict[str, list[str]] = {}
    for entry, doc in s.manifests().items():
        for ref in doc.get("refs", []):
            users.setdefault(ref, []).append(entry)
    table = Table(title=f"store {s.url}", title_justify="left")
    for col in ("artifact", "name", "kB", "used by"):
        table.add_column(col, justify="right" if col == "kB" else "left")
    total = 0
    for ref in s.refs():
        info = s.info(ref)
        total += info.bytes
        table.add_row(ref, info.name, f"{info.bytes / 1024:.1f}", ", ".join(users.get(ref, [])) or "-")
    console.print(table)
    console.print(f"{len(s.refs())} artifacts, {total / 1e6:.2f} MB; {len(s.leftovers())} crash leftovers")


@store_app.command("gc")
def store_gc(
    store: str | None = typer.Option(None, "--store", help=STORE_HELP),
    dry_run: bool = typer.Option(False, "--dry-run", help="List what would be removed, remove nothing."),
) -> None:
    """Remove artifacts that no catalog entry's latest build references (and crash leftovers)."""
    s = _open_store(store)
    doomed = s.gc(dry_run=dry_run)
    for ref in doomed:
        console.print(("would remove " if dry_run else "removed ") + ref)
    console.print(f"{len(doomed)} artifacts {'to remove' if dry_run else 'removed'}; {len(s.refs())} kept")


@store_app.command("verify")
def store_verify(store: str | None = typer.Option(None, "--store", help=STORE_HELP)) -> None:
    """Check that every artifact is readable and matches its content hash; exit 2 listing those that do not."""
    s = _open_store(store)
    problems = s.verify()
    for ref, problem in problems:
        err_console.print(f"[bold red]bad:[/] {escape(one_line(f'{ref}: {problem}'))}", highlight=False,
                          soft_wrap=True)
    console.print(f"{len(s.refs())} artifacts, {len(problems)} bad; {len(s.temporaries())} temporary groups "
                  "(ignored; gc removes those of ended writers)")
    if problems:
        raise typer.Exit(code=2)


@bench_app.command("approximate")
def bench_approximate(
    entry: Path = typer.Argument(Path("catalog/colin27.yaml"), help="Catalog entry whose structures to use."),
    faces: int | None = typer.Option(None, "--faces", help="Face budget (default: the entry's)."),
) -> None:
    """Time the approximation of every shell structure of a catalog entry; print faces and errors."""
    from nestcraft.bench import approximate_bench

    try:
        rows = approximate_bench(entry, faces)
    except NestcraftError as exc:
        fail(exc)
    table = Table(title=f"approximation benchmark: {entry}", title_justify="left")
    for col in ("group", "input faces", "faces", "seconds", "mean err", "Hausdorff", "min angle", "min edge"):
        table.add_column(col, justify="left" if col == "group" else "right")
    for r in rows:
        table.add_row(r["group"], str(r["input_faces"]), str(r["faces"]), f"{r['seconds']:.2f}",
                      f"{r['mean_pct']:.2f} %", f"{r['hausdorff_pct']:.2f} %", f"{r['min_angle_deg']:.1f}°",
                      f"{r['min_edge_mm']:.1f} mm")
    console.print(table)


@bench_app.command("unfold")
def bench_unfold(
    folder: Path = typer.Argument(Path("tests/data/takahashi"), help="Folder of .off meshes (default: the 36 "
                                  "Takahashi et al. 2011 benchmark meshes shipped with the tests)."),
    seed: int = typer.Option(0, help="Seed of the cut-tree search."),
    workers: int = typer.Option(2, help="Parallel search streams (processes)."),
    only: list[str] = typer.Option([], "--only", help="Only these meshes (file stems; repeatable)."),
) -> None:
    """Unfold every benchmark mesh; print faces, seconds, cut edges, patches and pages, with Korpitsch's times."""
    import statistics

    from nestcraft.bench import unfold_bench

    table = Table(title=f"unfolding benchmark: {folder}", title_justify="left")
    for col in ("mesh", "faces", "seconds", "cut edges", "patches", "pages", "fits A4 at", "Korpitsch s"):
        table.add_column(col, justify="left" if col == "mesh" else "right")
    rows = []
    with console.status("unfolding ...") as status:
        for r in unfold_bench(folder, seed, workers, only=list(only) or None):
            status.update(f"unfolded {r['mesh']} in {r['seconds']:.2f} s")
            rows.append(r)
            table.add_row(r["mesh"], str(r["faces"]), f"{r['seconds']:.2f}", str(r["cut_edges"]), str(r["patches"]),
                          str(r["pages"]), f"{r['fits_mm']:.0f} mm", r["korpitsch_s"])
    console.print(table)
    small = [r["seconds"] for r in rows if r["faces"] <= 400]
    if small:
        console.print(f"median {statistics.median(small):.2f} s for the {len(small)} meshes up to 400 faces; "
                      f"largest {max(rows, key=lambda r: r['faces'])['seconds']:.1f} s; single patch "
                      f"{sum(r['patches'] == 1 for r in rows)}/{len(rows)}")


def main() -> None:  # pragma: no cover - console entry point
    sys.exit(app())
