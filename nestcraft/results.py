"""What a build produced, as plain data: the step records and the build's figures (no Prefect, no numerics).

Kept apart from the flow so that the CLI can print a build that was reused whole (`nestcraft.flows.reuse`)
without importing Prefect or the step modules; a build's result is also stored with its manifest as JSON.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path


@dataclass
class StepRecord:
    """What happened to one step call in a build: for the summary table and cache tests."""

    step: str
    label: str
    cached: bool
    seconds: float
    result: dict = field(default_factory=dict)


@dataclass
class BuildResult:
    """What a build produced: output files, step records (cached or run) and per-group figures."""

    entry: str
    out_dir: Path
    store_url: str
    records: list[StepRecord]
    files: list[Path] = field(default_factory=list)
    groups: dict[str, dict] = field(default_factory=dict)
    parents: dict[str, str | None] = field(default_factory=dict)
    seconds: float = 0.0  # the pipeline: inside the flow, from its first step to its last export
    pages: int = 0  # PDF pages (instructions + fronts and backs)
    size_mm: float = 0.0
    pieces: dict[str, dict] = field(default_factory=dict)  # per unfolded piece: faces, cut edges, patches
    levels: dict[str, dict] = field(default_factory=dict)  # per cut level: view, attempts, stability, timings
    textures: dict[str, dict] = field(default_factory=dict)  # per textured group: textures, inks, pixels, timings
    started: float = 0.0  # time.perf_counter() when the pipeline began (this process): Prefect's start-up ends
    sheets: int = 0  # printed sheets (each a front and a back page)
    patches: int = 0  # patches on them: one per piece unless a piece had to be split to fit a page
    area_used: float = 0.0  # share of the sheets' printable area covered by patches (faces and tabs)
    reused: bool = False  # the last build's outputs, reused whole: no step was looked up (nestcraft.flows.reuse)

    @property
    def executed(self) -> list[StepRecord]:
        return [r for r in self.records if not r.cached]

    def to_json(self) -> dict:
        """A JSON-able copy (paths as strings), stored with the build's manifest."""
        doc = asdict(self)
        doc["out_dir"] = str(self.out_dir)
        doc["files"] = [str(f) for f in self.files]
        return doc

    @classmethod
    def from_json(cls, doc: dict) -> BuildResult:
        doc = dict(doc)
        doc["out_dir"] = Path(doc["out_dir"])
        doc["files"] = [Path(f) for f in doc.get("files", [])]
        doc["records"] = [StepRecord(**r) for r in doc.get("records", [])]
        return cls(**doc)
