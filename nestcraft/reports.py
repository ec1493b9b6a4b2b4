"""What a build reports: Prefect artifacts for the dashboard, the flow run's name and `build.log`.

Each build publishes, keyed by its entry (`<entry>-summary`, `<entry>-table-2`, `<entry>-steps`,
`<entry>-pieces`, `<entry>-pdf`, `<entry>-svg`, `<entry>-net`, `<entry>-<preview>`):

- a markdown summary: the paper's Table-2 row (seconds per step, faces per level, pieces, patches, sheets),
  the stability figures per cut level, the pieces, small previews and links to the outputs;
- table artifacts of the Table-2 row, the steps (cached or ran, seconds) and the pieces;
- one image artifact per PNG preview and link artifacts to the PDF, the SVG sheets and the net.

Prefect's image and link artifacts hold URLs; the outputs are local files, so they get `file://` URLs (a
browser shows those only for a UI opened from the same machine's files, not over http). So that the dashboard
shows the model anyway, the summary embeds each preview as a small PNG thumbnail in a `data:` URI (the UI's
markdown renderer keeps `data:` images). A failed build publishes `<entry>-summary` with the one-line reason
and writes it to `build.log` (`on_failure` hook). Warnings logged on the flow run or its task runs (also those
re-emitted from worker processes) are collected here and listed in the summary and `build.log`.
"""

from __future__ import annotations

import base64
import io
import logging
import re
import threading
import warnings
from datetime import datetime
from pathlib import Path

from prefect.artifacts import (
    create_image_artifact,
    create_link_artifact,
    create_markdown_artifact,
    create_table_artifact,
)

THUMB_PX = 240  # the longest side of a preview thumbnail embedded in the summary
IMAGE_PX = 800  # the longest side of a preview published as an image artifact
TABLE2_STEPS = ("approximate", "hierarchy", "viewpoint", "cut", "stability", "unfold")


def artifact_key(*parts: str) -> str:
    """A valid Prefect artifact key (lowercase letters, digits, dashes) from free text."""
    return re.sub(r"-+", "-", re.sub(r"[^a-z0-9]+", "-", "-".join(parts).lower())).strip("-") or "build"


def entry_label(entry_path: str) -> str:
    """The entry's `name`, or its file name if the YAML cannot be read (the build itself will say why)."""
    try:
        from nestcraft.catalog import load_entry

        return load_entry(entry_path).name
    except Exception:  # noqa: BLE001 - a name for the run, never the place to fail
        return Path(str(entry_path)).stem


def run_name() -> str:
    """The build flow run's name: the entry and the start time, e.g. `colin27 @ 2026-03-01 14:05:09`."""
    from prefect.runtime import flow_run

    return f"{entry_label(flow_run.parameters.get('entry_path', 'build'))} @ {datetime.now():%Y-%m-%d %H:%M:%S}"


# -- warnings of a flow run -------------------------------------------------------------------------------------

class _WarningLog(logging.Handler):
    """The warnings of every Prefect run logger, by flow run id (task runs carry their flow run's id)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.lines: dict[str, list[str]] = {}
        self._guard = threading.Lock()

    def emit(self, record: logging.LogRecord) -> None:
        run = getattr(record, "flow_run_id", None)
        if not run or record.levelno >= logging.ERROR:  # errors: the failure's one-line reason says it
            return
        where = getattr(record, "task_run_name", None) or getattr(record, "flow_run_name", "")
        with self._guard:
            self.lines.setdefault(str(run), []).append(
                f"{record.levelname.lower()}: {where}: {record.getMessage()}".replace("\n", " "))

    def pop(self, run_id: object) -> list[str]:
        with self._guard:
            return self.lines.pop(str(run_id), [])


_WARNINGS = _WarningLog()
for _name in ("prefect.flow_runs", "prefect.task_runs"):
    logging.getLogger(_name).addHandler(_WARNINGS)


# -- the summary ------------------------------------------------------------------------------------------------

def step_seconds(result) -> dict[str, float]:
    """Seconds per Table-2 column from a build's step records (the stability test is split off the cut)."""
    out: dict[str, float] = {}
    for r in result.records:
        out[r.step] = out.get(r.step, 0.0) + r.seconds
    # A level's stability seconds were measured when its cut ran; a cut served from the cache spent none of them.
    ran = {r.label for r in result.records if r.step == "cut" and not r.cached}
    stability = sum(lv.get("stability_s", 0.0) for g, lv in result.levels.items() if g in ran)
    if "cut" in out:
        out["cut"] -= stability
        out["stability"] = stability
    return out


def table2_row(result) -> dict[str, object]:
    """The build as one row of the paper's Table 2 (seconds of steps served from the cache count as run)."""
    s = step_seconds(result)
    row: dict[str, object] = {"model": result.entry}
    row.update({f"{c} s": round(s.get(c, 0.0), 2) for c in TABLE2_STEPS})
    row["other s"] = round(sum(v for k, v in s.items() if k not in TABLE2_STEPS), 2)
    row["pipeline s"] = round(result.seconds, 2)
    row["faces per level"] = ", ".join(f"{g} {v.get('faces')}" for g, v in result.groups.items())
    row["pieces"] = len(result.pieces)
    row["patches"] = sum(p["patches"] for p in result.pieces.values())
    row["sheets"] = len(sheets(result))
    row["pages"] = result.pages
    return row


def sheets(result) -> list[Path]:
    return sorted(Path(f) for f in result.files if re.fullmatch(r"sheet-\d+\.svg", Path(f).name))


def previews(result) -> list[Path]:
    """The PNG previews in the output folder itself (model, cutaway, opened levels, filter views)."""
    out = Path(result.out_dir).resolve()
    return [Path(f) for f in result.files if Path(f).suffix == ".png" and Path(f).resolve().parent == out]


def stability_rows(result) -> list[dict[str, object]]:
    rows = []
    for g, lv in result.levels.items():
        bodies = [b for pose in lv.get("stability", {}).get("poses", {}).values() for b in pose]
        move = max((b["rest_move_mm"] for b in bodies), default=None)
        turn = max((b["rest_turn_deg"] for b in bodies), default=None)
        rows.append({"level": g, "view": f"#{lv.get('view_rank')}",
                     "cuts tried": sum(a.get("cut_s", 0) > 0 for a in lv.get("attempts", [])),
                     "pieces": ", ".join(f"{p} ({n})" for p, n in lv.get("faces", {}).items()),
                     "largest move mm": "-" if move is None else round(move, 2),
                     "largest turn deg": "-" if turn is None else round(turn, 2),
                     "stability s": round(lv.get("stability_s", 0.0), 2)})
    return rows


def _md_table(rows: list[dict[str, object]]) -> str:
    if not rows:
        return "(none)\n"
    cols = list(rows[0])
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(str(r.get(c, "")).replace("|", "/") for c in cols) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def thumbnail_uri(path: Path, px: int = THUMB_PX) -> str:
    """A PNG preview shrunk to `px` on its longest side, as a `data:image/png;base64,` URI."""
    from PIL import Image

    with Image.open(path) as img:
        img.thumbnail((px, px))
        buf = io.BytesIO()
        img.save(buf, format="PNG", optimize=True)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def step_rows(result) -> list[dict[str, object]]:
    """Per pipeline step: items, how many ran and were cached, seconds (in the order they first ran)."""
    rows: dict[str, dict[str, object]] = {}
    for r in result.records:
        row = rows.setdefault(r.step, {"step": r.step, "items": 0, "ran": 0, "cached": 0, "seconds": 0.0})
        row["items"] += 1
        row["cached" if r.cached else "ran"] += 1
        row["seconds"] = round(row["seconds"] + r.seconds, 2)
    return list(rows.values())


def summary_markdown(result, warning_lines: list[str], thumbnails: bool = True) -> str:
    ran = sum(not r.cached for r in result.records)
    out = Path(result.out_dir).resolve()
    md = [f"# {result.entry}\n",
          f"{len(result.records)} steps ({ran} ran, {len(result.records) - ran} cached), {result.seconds:.1f} s "
          f"pipeline; {result.pages} PDF pages at {result.size_mm:.0f} mm; outputs in `{out}`\n",
          "## Table 2\n", _md_table([table2_row(result)]),
          "## Steps\n", _md_table(step_rows(result)),
          "## Levels and stability\n", _md_table(stability_rows(result)),
          "## Pieces\n", _md_table([{"piece": n, **{k: p[k] for k in ("faces", "cut_edges", "patches")}}
                                    for n, p in result.pieces.items()]),
          "## Outputs\n"]
    pdf = out / f"{result.entry}.pdf"
    net = out / f"{result.entry}.net.json"
    md.append(f"- PDF: [{pdf.name}]({pdf.as_uri()})\n- SVG sheets: "
              + ", ".join(f"[{p.name}]({p.resolve().as_uri()})" for p in sheets(result))
              + f"\n- net: [{net.name}]({net.as_uri()})\n")
    if warning_lines:
        md += ["## Warnings\n", "\n".join(f"- {w}" for w in warning_lines) + "\n"]
    if thumbnails and previews(result):
        md.append("## Previews\n")
        md += [f"![{p.name}]({thumbnail_uri(p)})" for p in previews(result)]
    return "\n".join(md) + "\n"


def build_log(result, warning_lines: list[str], run: str = "") -> str:
    """`build.log`: one line per step call (cached or ran, seconds), the warnings, then the totals."""
    from nestcraft import __version__

    lines = [f"nestcraft {__version__}: {result.entry}" + (f" (flow run {run!r})" if run else "")]
    width = max((len(f"{r.step}[{r.label}]") for r in result.records), default=0)
    lines += [f"{f'{r.step}[{r.label}]':<{width}}  {'cached' if r.cached else 'ran':<6} {r.seconds:9.2f} s"
              for r in result.records]
    lines += warning_lines
    ran = sum(not r.cached for r in result.records)
    lines.append(f"{len(result.records)} steps, {ran} ran, {len(result.records) - ran} cached; "
                 f"{result.seconds:.1f} s pipeline; {result.pages} PDF pages at {result.size_mm:.0f} mm")
    return "\n".join(lines) + "\n"


def _current_run() -> tuple[str | None, str]:
    from prefect.context import FlowRunContext

    ctx = FlowRunContext.get()
    return (str(ctx.flow_run.id), ctx.flow_run.name) if ctx and ctx.flow_run else (None, "")


def publish_build(result) -> None:
    """Write `build.log` into the output folder and publish the build's artifacts on its flow run."""
    run_id, run = _current_run()
    found = _WARNINGS.pop(run_id) if run_id else []
    log = Path(result.out_dir) / "build.log"
    log.write_text(build_log(result, found, run))
    if log not in result.files:
        result.files.append(log)
    if run_id is None:
        return
    key = artifact_key(result.entry)
    create_markdown_artifact(summary_markdown(result, found), key=f"{key}-summary",
                             description=f"nestcraft build of {result.entry}")
    create_table_artifact([table2_row(result)], key=f"{key}-table-2",
                          description=f"{result.entry}: the paper's Table 2 row")
    create_table_artifact([{"step": r.step, "item": r.label, "status": "cached" if r.cached else "ran",
                            "seconds": round(r.seconds, 2)} for r in result.records],
                          key=f"{key}-steps", description=f"{result.entry}: every step call")
    create_table_artifact([{"piece": n, **p} for n, p in result.pieces.items()], key=f"{key}-pieces",
                          description=f"{result.entry}: faces, cut edges and patches per piece")
    out = Path(result.out_dir).resolve()
    links = {"pdf": out / f"{result.entry}.pdf", "svg": out / "svg", "net": out / f"{result.entry}.net.json"}
    for what, path in links.items():
        if path.exists():
            create_link_artifact(path.as_uri(), link_text=path.name, key=f"{key}-{what}",
                                 description=f"{result.entry}: {what}")
    for png in previews(result):
        # Embedded, not linked: a browser showing the dashboard over http never loads a file:// image, and the
        # dashboard may run on another machine than the build.
        create_image_artifact(thumbnail_uri(png, IMAGE_PX), key=artifact_key(result.entry, png.stem),
                              description=f"{result.entry}: {png.name} ({png.resolve().as_uri()})")


def failure_reason(state) -> str:
    """The one-line reason a run failed: a nestcraft error's own line, else the exception's type and first line."""
    from nestcraft.errors import NestcraftError

    try:
        exc = state.result(raise_on_failure=False)
    except Exception as err:  # noqa: BLE001 - the result itself may be what failed
        exc = err
    if isinstance(exc, NestcraftError):
        return str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    if isinstance(exc, BaseException):
        first = (str(exc).splitlines() or [""])[0]
        return f"{type(exc).__name__}: {first}" if first else type(exc).__name__
    return (state.message or "failed").splitlines()[0]


def publish_failure(flow, flow_run, state) -> None:
    """`on_failure` hook of the build flow: the one-line reason as `<entry>-summary` and in `build.log`."""
    from prefect.artifacts import MarkdownArtifact

    params = flow_run.parameters or {}
    entry = entry_label(params.get("entry_path", "build"))
    reason = failure_reason(state)
    found = _WARNINGS.pop(flow_run.id)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # a hook may run outside the run context
        MarkdownArtifact(key=f"{artifact_key(entry)}-summary", flow_run_id=flow_run.id,
                         description=f"nestcraft build of {entry}: failed",
                         markdown=f"# {entry}: failed\n\n**{reason}**\n" + "".join(f"\n- {w}" for w in found)).create()
    out = Path(params.get("out_dir") or Path("build") / entry)
    out.mkdir(parents=True, exist_ok=True)
    (out / "build.log").write_text(f"nestcraft: {entry} (flow run {flow_run.name!r}) failed: {reason}\n"
                                   + "".join(f"{w}\n" for w in found))
