"""The model flow: one catalog entry through the pipeline, every step a cached task.

Reads like the paper's Figure 2: load structures, detect the hierarchy, approximate each group by a
papermesh, fit inner papermeshes inside their parents, rank the views of each level's children, cut each
level with children along the best view whose pieces stand (stability test inside the cut step, which
falls back down the ranking), unfold every piece into one patch with tabs, lay the patches out on pages,
plan each sheet once (its lines and placed labels, which the PDF, the SVG sheets and the filter previews
draw), project each textured group's structures onto the printed pixels of its pieces and colour them in their
inks (step g), print the duplex PDF, then export the PDF, SVG sheets, net, meshes and previews. Each step's
result is a JSON dict of store refs, so Prefect's cache (keyed by content hash) skips whatever did not
change. The independent items of a step (loads, approximations, view rankings, unfolds, the textured groups'
projections and colourings) run at the same time in `workers` processes (`journal.map`); the result is the
same as a serial run's, byte for byte.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from prefect import flow, get_run_logger

from nestcraft.caching import Journal, result_refs
from nestcraft.catalog import Entry, load_entry
from nestcraft.errors import NestingError
from nestcraft.flows.reuse import output_dir, override_suffix, reuse_record, with_overrides
from nestcraft.progress import BUILD_STEPS, mark
from nestcraft.reports import publish_build, publish_failure, run_name
from nestcraft.results import BuildResult
from nestcraft.settings import default_store
from nestcraft.sources import entry_fingerprint, resolve_sources
from nestcraft.store import Store
from nestcraft.tasks.cut.level_cut import cut_level_step, offer_cuts
from nestcraft.tasks.cut.plane_search import PREFETCH
from nestcraft.tasks.input.load import load_structure
from nestcraft.tasks.nesting.fit import fit_nesting
from nestcraft.tasks.nesting.hierarchy import depths, detect_hierarchy, model_extent
from nestcraft.tasks.nesting.proximity import point_mesh_distance, winding_number
from nestcraft.tasks.papermesh.approximate import approximate_group
from nestcraft.tasks.print.export import export_papermeshes, export_previews, export_print, preview_job, sheets_job
from nestcraft.tasks.print.filter_previews import export_filter_previews, filter_previews_job
from nestcraft.tasks.print.layout import layout_pieces
from nestcraft.tasks.print.pdf import print_pdf
from nestcraft.tasks.print.plans import plan_sheets
from nestcraft.tasks.projection.rays import Caster, back_mm, cast
from nestcraft.tasks.projection.step import colour_textures, group_of, merge_projections, project_textures
from nestcraft.tasks.unfold.unfolder import unfold_papermesh
from nestcraft.tasks.viewpoint.entropy import rank_level_views
from nestcraft.workers import step_workers, submit


@flow(name="build-model", log_prints=False, flow_run_name=run_name, on_failure=[publish_failure])
def build_model(entry_path: str, out_dir: str | None = None, store_url: str | None = None,
                workers: int | None = None, overrides: dict | None = None) -> BuildResult:
    """Build one catalog entry: structures -> papermeshes -> nets -> a duplex PDF, SVG sheets and previews
    (`workers` processes for the steps' numerics, default one per core; 1 runs everything here, serially).

    `overrides` replaces catalog options for this build only (e.g. `{"paper": "A4", "size_mm": 120}`; any
    field of the entry's `options`, validated as in the YAML): the cache re-runs only the steps they reach."""
    store = Store(store_url or default_store())
    with step_workers(workers), store.lease(Path(entry_path).stem):  # gc elsewhere removes nothing meanwhile
        result = _build(entry_path, out_dir, store.url, overrides)
        publish_build(result)  # build.log and the dashboard's artifacts (nestcraft/reports.py)
        record_build(store, entry_path, overrides, result)  # the manifest, which also serves a reused build
    return result


def _build(entry_path: str, out_dir: str | None, store_url: str | None, overrides: dict | None = None
           ) -> BuildResult:
    t0 = time.perf_counter()
    mark("pipeline")
    logger = get_run_logger()
    entry = with_overrides(load_entry(entry_path), overrides, entry_path)
    catalog_dir = Path(entry_path).resolve().parent
    out = output_dir(entry.name, out_dir)
    store = Store(store_url or default_store())
    paths = resolve_sources(entry, catalog_dir)
    journal = Journal(store)
    try:
        surfaces = journal.map(load_structure, {
            s.name: dict(name=s.name, path=paths[s.name], source=s.source.model_dump(), store_url=store.url)
            for s in entry.structures
        })
        groups = entry.group_names()
        shells = {g: [surfaces[s.name]["ref"] for s in entry.structures
                      if s.role == "shell" and s.group_name == g] for g in groups}
        bounds = [surfaces[s.name]["bounds"] for s in entry.structures if s.role == "shell"]
        extent = model_extent([lo for lo, _ in bounds], [hi for _, hi in bounds])
        mm_per_unit = entry.options.size_mm / extent
        # The hierarchy and the approximations need only the loads: they run side by side.
        tree_job = journal.submit(detect_hierarchy, "all groups", group_refs=shells, store_url=store.url)
        approximations = journal.submit_all(approximate_group, {
            g: dict(name=g, surface_refs=shells[g], face_budget=entry.face_budget(g), mm_per_unit=mm_per_unit,
                    seed=entry.options.seed, store_url=store.url, min_edge_mm=entry.min_edge_mm(g))
            for g in groups
        })
        tree = journal.collect(tree_job)
        papermeshes = journal.collect_all(approximations)
        if tree["extent"] != extent:
            raise RuntimeError(f"model extent {tree['extent']!r} where the loads' bounds give {extent!r}")
        textured = {g: entry.textures(g) for g in groups if entry.textures(g)}
        texture_check = submit(check_textures_inside, texture_checks(entry, entry_path, store, textured, surfaces,
                                                                     papermeshes, mm_per_unit))
        fitted = journal.run(fit_nesting, "all groups",
                             papermesh_refs={g: papermeshes[g]["ref"] for g in groups},
                             parents=tree["parents"], order=tree["order"],
                             clearance_mm=entry.options.clearance_mm, mm_per_unit=mm_per_unit, store_url=store.url,
                             min_edge_mm={g: entry.min_edge_mm(g) for g in groups},
                             paper_mm=entry.options.paper_thickness_mm)
        children = {g: [c for c in tree["order"] if tree["parents"][c] == g] for g in groups}
        levels = [g for g in tree["order"] if children[g]]
        view_jobs = journal.submit_all(rank_level_views, {
            g: dict(name=g, child_refs=[fitted["refs"][c] for c in children[g]], n_views=entry.options.views,
                    store_url=store.url)
            for g in levels
        })
        views: dict[str, dict] = {}
        cuts: dict[str, dict] = {}
        for g in levels:  # parents first: an inner level is tested standing in its opened parent; a level's cut
            if g not in views:  # starts once its views are ranked, the others' still running
                views[g] = journal.collect(view_jobs[g])
            parent = tree["parents"][g]
            support = ({f"{parent}/{p}": r for p, r in cuts[parent]["refs"].items() if not p.startswith("top")}
                       if parent in cuts else None)
            cut_job = journal.submit(cut_level_step, g, name=g, outer_ref=fitted["refs"][g],
                                     child_refs={c: fitted["refs"][c] for c in children[g]},
                                     subtree_refs={c: fitted["refs"][c] for c in _subtree(g, children)},
                                     children=children, view_ref=views[g]["ref"], start=entry.view_start(g),
                                     max_attempts=entry.options.cut_attempts, stability=entry.options.stability,
                                     grammage_gsm=entry.options.grammage_gsm,
                                     paper_mm=entry.options.paper_thickness_mm, mm_per_unit=mm_per_unit,
                                     face_budget=entry.face_budget(g), store_url=store.url, support_refs=support)
            for h in (h for h in levels if tree["parents"][h] == g):  # its inner levels' first planes, cut by
                views[h] = journal.collect(view_jobs[h])  # workers its search can spare (nothing moves)
                offer_cuts(h, store.url, fitted["refs"][h], {c: fitted["refs"][c] for c in children[h]},
                           views[h]["ref"], fitted["refs"][g], entry.view_start(h), entry.options.cut_attempts,
                           mm_per_unit, entry.face_budget(h), entry.options.paper_thickness_mm)
            texture_check.result()  # raises before a cut is recorded (joined here, not before: it must not delay it)
            cuts[g] = journal.collect(cut_job)
        texture_check.result()
        colours = {g: next(s.colour for s in entry.structures if s.group_name == g and s.role == "shell")
                   for g in groups}
        piece_refs = {}  # what is unfolded: every piece of a cut level, every other level whole
        for g in tree["order"]:
            if g in cuts:
                piece_refs.update({f"{g}/{p}": ref for p, ref in cuts[g]["refs"].items()})
            else:
                piece_refs[g] = fitted["refs"][g]
        unfold_jobs = journal.submit_all(unfold_papermesh, {
            p: dict(name=p, mesh_ref=ref, mm_per_unit=mm_per_unit, seed=entry.options.seed, store_url=store.url)
            for p, ref in piece_refs.items()
        })
        journal.queued(unfold_jobs.values())  # the previews after the unfolds: beside the layout, which waits for these
        previews = submit(preview_job, dict(store_url=store.url, fitted=fitted["refs"],
                                            cuts={g: cuts[g]["refs"] for g in levels}, children=children,
                                            colours=colours, depth=depths(tree["parents"]), mm_per_unit=mm_per_unit))
        unfolds = journal.collect_all(unfold_jobs)
        net = journal.run(layout_pieces, entry.name, unfold_refs=[u["ref"] for u in unfolds.values()],
                          paper=entry.options.paper, size_mm=entry.options.size_mm,
                          model_extent=entry.options.size_mm, seed=entry.options.seed, store_url=store.url,
                          margin_mm=entry.options.margin_mm)
        # Step g, per piece of a textured group (a cut group's pieces in parallel workers): rays from every
        # printed pixel (hit, depth); then inks per group. The sheets are planned once (lines, placed labels)
        # beside them, after them in the workers' queue: the PDF, the SVG sheets and the filter previews draw
        # from those plans.
        projection_jobs = journal.submit_all(project_textures, {
            p: dict(net_ref=net["ref"], mm_per_unit=mm_per_unit, store_url=store.url, dpi=entry.options.dpi,
                    bleed_mm=entry.options.bleed_mm, frames={g: [papermeshes[g]["ref"], fitted["refs"][g]]},
                    textures={g: [{"name": s.name, "ref": surfaces[s.name]["ref"], "mode": s.projection_mode,
                                   "near_mm": s.near_mm, "far_mm": s.far_mm} for s in ss]},
                    pieces=[p])
            for g, ss in textured.items() for p in piece_refs if group_of(p) == g
        })
        journal.queued(projection_jobs.values())
        plan_job = journal.submit(plan_sheets, entry.name, net_ref=net["ref"], store_url=store.url)
        projected = journal.collect_all(projection_jobs)
        raw = {g: merge_projections([projected[p] for p in piece_refs if group_of(p) == g]) for g in textured}
        tex = journal.map(colour_textures, {
            g: dict(projection_refs=raw[g]["refs"], inks={s.name: s.ink for s in ss}, store_url=store.url)
            for g, ss in textured.items()
        })
        tex_refs = {p: r for g in textured for p, r in tex[g]["refs"].items()} or None
        piece_colours = {p: colours[p.split("/")[0]] for p in piece_refs}
        inks = {s.name: s.ink for ss in textured.values() for s in ss}
        plans = journal.collect(plan_job)
        pdf_job = journal.submit(print_pdf, entry.name, net_ref=net["ref"], title=entry.title, store_url=store.url,
                                 colours=piece_colours, texture_refs=tex_refs,
                                 ink_legend={g: [[s.name, s.ink] for s in ss] for g, ss in textured.items()} or None,
                                 parents=tree["parents"], guide=entry.options.guide, plans_ref=plans["ref"])
        # The SVG sheets and the filter previews need the net and the textures only: drawn beside the PDF
        # (which goes first: the longest).
        journal.queued([pdf_job])
        sheets = submit(sheets_job, dict(store_url=store.url, net_ref=net["ref"], texture_refs=tex_refs,
                                         plans_ref=plans["ref"]))
        filters = [submit(filter_previews_job, dict(store_url=store.url, net_ref=net["ref"], texture_refs=tex_refs,
                                                    inks=inks, colours=piece_colours, part=part,
                                                    plans_ref=plans["ref"]))
                   for part in ("sheets", "model")]
        pdf = journal.collect(pdf_job)
        drawn = {"previews": previews.result(), "sheets": sheets.result(),
                 "filters": {name: png for job in filters for name, png in job.result().items()}}
    except BaseException:
        journal.rollback()
        raise
    finally:
        PREFETCH.clear()  # cuts offered ahead that no search took
    # Written only now, the pipeline done: a failed build leaves the last outputs as they were.
    mark("export")
    files = export_print(store, net["ref"], pdf["ref"], out, entry.name, out / "svg", out / f"{entry.name}.net.json",
                         texture_refs=tex_refs, svgs=drawn["sheets"])
    files += export_papermeshes(store, {p.replace("/", "-"): r for p, r in piece_refs.items()}, mm_per_unit,
                                out, folder="pieces")
    files += export_papermeshes(store, fitted["refs"], mm_per_unit, out)
    files += export_previews(store, fitted["refs"], {g: cuts[g]["refs"] for g in levels}, children, colours,
                             depths(tree["parents"]), mm_per_unit, out, pngs=drawn["previews"])
    files += export_filter_previews(store, net["ref"], tex_refs, out, colours=piece_colours, inks=inks,
                                    pngs=drawn["filters"])
    mark("exported")
    groups_info = {g: {**papermeshes[g]["stats"], **fitted["moves"].get(g, {}), "parent": tree["parents"][g]}
                   for g in groups}
    pieces_info = {p: {"faces": u["stats"]["n_faces"], "cut_edges": u["stats"]["n_cut_edges"],
                       "patches": net.get("piece_patches", {}).get(p, u["stats"]["n_patches"]),  # after page splits
                       "unfold_s": u["stats"]["seconds"]}
                   for p, u in unfolds.items()}
    levels_info = {g: {"view_rank": cuts[g]["plane"]["view_rank"], "normal": cuts[g]["plane"]["normal"],
                       "attempts": cuts[g]["attempts"], "stability": cuts[g]["stability"], **cuts[g]["stats"],
                       "viewpoint_s": views[g]["seconds"], "entropy": views[g]["entropy"]} for g in levels}
    textures_info = {g: {"textures": {s.name: {"ink": s.ink, "mode": s.projection_mode} for s in ss},
                         "pieces": len(raw[g]["refs"]), "pixels": raw[g]["stats"]["rays"] // len(ss),
                         "rays": raw[g]["stats"]["rays"], "dpi": raw[g]["stats"]["dpi"],
                         "project_s": raw[g]["stats"]["seconds"], "ranges_mm": tex[g]["ranges_mm"]}
                     for g, ss in textured.items()}
    logger.info("built %s: %d papermeshes in %s", entry.name, len(groups), out)
    records = sorted(journal.records, key=lambda r: BUILD_STEPS.index(r.step) if r.step in BUILD_STEPS else 99)
    return BuildResult(entry.name, out, store.url, records, files, groups_info, tree["parents"],
                       time.perf_counter() - t0, pages=pdf["pages"], size_mm=net["size_mm"], pieces=pieces_info,
                       sheets=net["sheets"], patches=net["patches"], area_used=net["area_used"],
                       levels=levels_info, textures=textures_info, started=t0)


def record_build(store: Store, entry_path: str, overrides: dict | None, result: BuildResult) -> None:
    """Write the entry's build manifest: the refs its steps read or wrote (gc keeps them), where its outputs
    went, the fingerprint the catalog flow compares (with the overrides, if any: an overridden build is not
    the catalog's), and what `reuse_build` checks before serving the next build of the same inputs whole."""
    refs = [r for rec in result.records for r in result_refs(rec.result)]
    store.write_manifest(result.entry, refs, {
        "out_dir": str(result.out_dir), "files": [str(f) for f in result.files],
        "fingerprint": entry_fingerprint(Path(entry_path)) + override_suffix(overrides),
        **reuse_record(entry_path, overrides, result)})


def _subtree(level: str, children: dict[str, list[str]]) -> list[str]:
    """The level and every level inside it."""
    out, stack = [], [level]
    while stack:
        g = stack.pop(0)
        out.append(g)
        stack += children[g]
    return out



def texture_checks(entry: Entry, entry_path: str, store: Store, textured: Mapping[str, list],
                   surfaces: Mapping[str, dict], papermeshes: Mapping[str, dict], mm_per_unit: float) -> dict:
    """The arguments of `check_textures_inside` for a build (plain data: it runs in a worker)."""
    return dict(store_url=store.url, back=back_mm(entry.options.size_mm), mm_per_unit=mm_per_unit,
                checks=[(g, s.name, surfaces[s.name]["ref"], papermeshes[g]["ref"]) for g, specs in textured.items()
                        for s in specs if s.role == "texture"],  # a detail shell is what its papermesh approximates
                entry_label=f"{entry_path} ({entry.name}")


def check_textures_inside(store_url: str, checks: list, back: float, mm_per_unit: float, entry_label: str) -> None:
    """Every `role: texture` structure lies inside its group's papermesh, or pokes out of it by less than the
    inflation rays' start (`back` mm of the print size; what lies farther out is never printed), but for at most
    `OUTSIDE_SHARE` of its vertices. Checked before the fit, on up to `CHECK_POINTS` vertices (a fixed stride);
    `checks` are (group, structure, surface ref, papermesh ref); raises NestingError naming the entry and the
    structure."""
    store = Store(store_url)
    casters: dict[str, tuple] = {}
    for g, name, surface_ref, papermesh_ref in checks:
        if g not in casters:
            pm = store.get(papermesh_ref)
            V, F = pm["vertices"].values.astype(float), pm["faces"].values.astype(np.int64)
            casters[g] = (Caster(V, F), V, F)
        caster, V, F = casters[g]
        points = store.get(surface_ref)["vertices"].values.astype(float)
        points = points[::max(1, len(points) // CHECK_POINTS)]
        outside = _outside_mm(caster, V, F, points, beyond=back / mm_per_unit) * mm_per_unit
        share = float(np.mean(outside > back))
        if share > OUTSIDE_SHARE:
            raise NestingError(
                f"texture {name!r} lies outside the papermesh of its group {g!r}: {100 * share:.0f} % of "
                f"its surface more than {back:.1f} mm (print scale; up to {outside.max():.1f} mm), where "
                "nothing is printed; give it the group whose papermesh holds it", f"{entry_label}, structure {name})")


CHECK_POINTS = 20_000
OUTSIDE_SHARE = 0.01  # a texture may poke past its papermesh's cut corners by more than back_mm here and there


def _outside_mm(caster: Caster, V: np.ndarray, F: np.ndarray, points: np.ndarray, beyond: float = 0.0) -> np.ndarray:
    """(P,) how far (model units) each point lies outside the closed papermesh (V, F); 0 inside. Only points
    farther than `beyond` from the surface are told inside from outside (the others keep their distance, at
    most `beyond`, either way): the check counts only what lies farther out."""
    dirs = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    hit, depth = cast(caster, points, dirs, 0.0, np.inf)
    maybe = ~(hit & (depth == 0.0))  # a ray whose first hit leaves the solid started inside it
    out = np.zeros(len(points))
    if maybe.any():
        out[maybe] = point_mesh_distance(points[maybe], V, F)[0]
        far = np.flatnonzero(maybe)[out[maybe] > beyond]
        inner = winding_number(points[far], V, F) > 0.5  # grazing rays: the winding number decides
        out[far[inner]] = 0.0
    return out
