"""The unfold flow: one mesh file to a print-ready duplex PDF, every step a cached task.

load -> (approximate, when a face budget is given) -> unfold -> layout -> pdf -> export. The mesh is unfolded
at a reference print size (`--size-mm`, else 200 mm for its largest dimension); the layout then scales the
patch to the asked size, or to the largest size at which it fits one page.

`unfold_mesh` runs the Prefect flow (a run in the dashboard, on the ephemeral server unless one is configured);
`unfold_direct` calls the same cached steps without a flow run (`caching.call_cached`: the same keys, the same
Prefect JSON result records, read and written without Prefect), so a small mesh is unfolded in seconds
instead of waiting for Prefect's import and a server's start-up. Both share one cache: a later flow or
`nestcraft build` finds the direct run's steps cached. This module does not import Prefect itself (the flow
is built at its first run), nor the approximation unless a face budget asks for it: a direct run imports what
its steps need, and no Prefect at all.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field
from pathlib import Path

from nestcraft.caching import Journal, StepRecord
from nestcraft.settings import default_store
from nestcraft.store import Store
from nestcraft.tasks.input.load import load_structure
from nestcraft.tasks.print.export import export_print
from nestcraft.tasks.print.layout import layout_pieces
from nestcraft.tasks.print.pdf import print_pdf
from nestcraft.tasks.unfold.unfolder import unfold_papermesh
from nestcraft.workers import run_logger

REFERENCE_SIZE_MM = 200.0


@dataclass
class UnfoldRun:
    """Outputs and step records of one `nestcraft unfold`."""

    pdf: Path
    files: list[Path]
    records: list[StepRecord]
    pages: int
    size_mm: float
    unfold_stats: dict = field(default_factory=dict)
    seconds: float = 0.0
    sheets: int = 0  # layout sheets (the PDF also has instruction pages and each sheet's back)
    patches: int = 0  # printed patches, after page splits
    cut_edges: int = 0  # printed cut edges, page splits' included
    approx_stats: dict | None = None  # the papermesh's approximation figures, with --faces
    min_edge_mm: float | None = None  # the shortest edge of the printed net


def unfold_mesh(mesh_path: str, out_pdf: str, faces: int | None = None, paper: str = "A4",
                size_mm: float | None = None, seed: int = 0, svg_dir: str | None = None,
                net_path: str | None = None, allow_open: bool = False, store_url: str | None = None,
                margin_mm: float = 10.0) -> UnfoldRun:
    """Unfold a mesh file into a duplex PDF (plus SVG sheets and the net export), as a Prefect flow run."""
    return unfold_flow()(mesh_path, out_pdf, faces, paper, size_mm, seed, svg_dir, net_path, allow_open, store_url,
                         margin_mm)


@functools.cache
def unfold_flow():
    """The Prefect flow `unfold-mesh`, built at its first use (so a direct run never imports Prefect)."""
    from prefect import flow

    @flow(name="unfold-mesh")
    def unfold_mesh_flow(mesh_path: str, out_pdf: str, faces: int | None = None, paper: str = "A4",
                         size_mm: float | None = None, seed: int = 0, svg_dir: str | None = None,
                         net_path: str | None = None, allow_open: bool = False, store_url: str | None = None,
                         margin_mm: float = 10.0) -> UnfoldRun:
        """Unfold a mesh file into a duplex PDF (plus SVG sheets and the net export)."""
        return _unfold(mesh_path, out_pdf, faces, paper, size_mm, seed, svg_dir, net_path, allow_open,
                       store_url, margin_mm=margin_mm)

    return unfold_mesh_flow


def unfold_direct(mesh_path: str, out_pdf: str, faces: int | None = None, paper: str = "A4",
                  size_mm: float | None = None, seed: int = 0, svg_dir: str | None = None,
                  net_path: str | None = None, allow_open: bool = False, store_url: str | None = None,
                  margin_mm: float = 10.0) -> UnfoldRun:
    """`unfold_mesh` without a flow run: the same cached steps, no Prefect server."""
    return _unfold(mesh_path, out_pdf, faces, paper, size_mm, seed, svg_dir, net_path, allow_open, store_url,
                   direct=True, margin_mm=margin_mm)


def _unfold(mesh_path: str, out_pdf: str, faces: int | None, paper: str, size_mm: float | None, seed: int,
            svg_dir: str | None, net_path: str | None, allow_open: bool, store_url: str | None,
            direct: bool = False, margin_mm: float = 10.0) -> UnfoldRun:
    t0 = time.perf_counter()
    store = Store(store_url or default_store())
    journal = Journal(store, direct=direct)
    name = Path(mesh_path).stem
    try:
        surface = journal.run(load_structure, name, name=name, path=str(Path(mesh_path).resolve()), source={},
                              store_url=store.url, allow_open=allow_open)
        extent = surface["extent"]
        mm_per_unit = (size_mm or REFERENCE_SIZE_MM) / extent
        mesh_ref, approx_stats = surface["ref"], None
        if faces is not None:
            from nestcraft.tasks.papermesh.approximate import approximate_group  # pymeshlab: only when asked

            approx = journal.run(approximate_group, name, name=name, surface_refs=[surface["ref"]],
                                 face_budget=faces, mm_per_unit=mm_per_unit, seed=seed, store_url=store.url)
            mesh_ref, approx_stats = approx["ref"], approx["stats"]
        piece = journal.run(unfold_papermesh, name, name=name, mesh_ref=mesh_ref, mm_per_unit=mm_per_unit,
                            seed=seed, store_url=store.url, allow_open=allow_open)
        net = journal.run(layout_pieces, name, unfold_refs=[piece["ref"]], paper=paper, size_mm=size_mm,
                          model_extent=size_mm or REFERENCE_SIZE_MM, seed=seed, store_url=store.url,
                          allow_open=allow_open, margin_mm=margin_mm)
        pdf = journal.run(print_pdf, name, net_ref=net["ref"], title=name, store_url=store.url)
    except BaseException:
        journal.rollback()
        raise
    out = Path(out_pdf)
    files = export_print(store, net["ref"], pdf["ref"], out.parent, out.stem,
                         Path(svg_dir) if svg_dir else None, Path(net_path) if net_path else None)
    run_logger().info("%s: %d pages at %.1f mm", out, pdf["pages"], net["size_mm"])
    return UnfoldRun(files[0], files, journal.records, pdf["pages"], net["size_mm"], piece["stats"],
                     time.perf_counter() - t0, net["sheets"], net["patches"],
                     net.get("cut_edges", piece["stats"]["n_cut_edges"]), approx_stats, net.get("min_edge_mm"))
