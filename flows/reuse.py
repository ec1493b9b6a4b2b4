"""A build decided before Prefect starts: option overrides, and a whole build served from its manifest.

A warm rebuild of an unchanged entry re-runs nothing, but asking Prefect's cache step by step costs a server
start and a task run per step (seconds on a loaded 2-core machine). `reuse_build` answers the common case
without Prefect, the step modules or zarr: the entry's last build manifest in the store names the signature
of what it was built from (the entry's fingerprint: YAML and source bytes; the overrides; the source of every
nestcraft module; the output folder), the sha256 of every output file, and the artifacts it used. If all of
that still holds, the outputs on disk are that build's, and its recorded result is returned as is (every
step marked cached, `reused=True`). Anything else (a changed byte anywhere, a file gone or edited, an artifact
missing) returns None and the caller runs the flow, whose cache re-runs only what changed.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import time
from pathlib import Path

from nestcraft.catalog import Entry, Options, load_entry
from nestcraft.errors import CatalogError
from nestcraft.hashing import canonical_json, file_digest
from nestcraft.results import BuildResult
from nestcraft.sources import entry_fingerprint
from nestcraft.store import complete, read_manifest

PACKAGES = ("nestcraft", "nestcraft.tasks", "nestcraft.flows")  # every module a build's outputs depend on
NOT_HASHED = ("build.log",)  # rewritten by every build (its times), never read back


def with_overrides(entry: Entry, overrides: dict | None, source: str | Path = "") -> Entry:
    """`entry` with some of its `options` replaced for one build, validated as the YAML's would be; an
    unknown field or a bad value raises CatalogError naming it."""
    if not overrides:
        return entry
    unknown = sorted(set(overrides) - set(Options.model_fields))
    if unknown:
        raise CatalogError(f"unknown option {', '.join(map(repr, unknown))} (options: "
                           f"{', '.join(sorted(Options.model_fields))})", f"{source} ({entry.name})")
    from pydantic import ValidationError

    try:
        options = Options.model_validate(entry.options.model_copy(update=overrides).model_dump())
        return entry.model_copy(update={"options": options})  # the entry's own checks do not read options
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err.get("loc", ()))
        raise CatalogError(f"option {where}: {err.get('msg')} (got {err.get('input')!r})",
                           f"{source} ({entry.name})") from None


def override_suffix(overrides: dict | None) -> str:
    """What overrides add to an entry's fingerprint ('' for none): the catalog flow then sees an overridden
    build as out of date."""
    if not overrides:
        return ""
    return "+" + hashlib.sha256(canonical_json(overrides).encode()).hexdigest()[:12]


def output_dir(entry_name: str, out_dir: str | Path | None) -> Path:
    """The build's output folder as an absolute path (default `build/<entry>` here)."""
    return Path(out_dir or Path("build") / entry_name).absolute()


@functools.cache
def code_fingerprint() -> str:
    """Hash of the source of every module of nestcraft, its steps and its flows (found without importing
    them): any code change disables whole-build reuse, and the step cache decides what re-runs."""
    h = hashlib.sha256()
    for package in PACKAGES:
        spec = importlib.util.find_spec(package)
        for folder in spec.submodule_search_locations or [] if spec else []:
            for path in sorted(Path(folder).rglob("*.py")):
                h.update(f"{package}:{path.relative_to(folder)}".encode())
                h.update(path.read_bytes())
    return h.hexdigest()[:32]


def build_signature(entry_path: str | Path, overrides: dict | None, out: Path) -> str:
    """What a build's outputs follow from: entry fingerprint, overrides, code, output folder."""
    return hashlib.sha256(canonical_json({
        "entry": entry_fingerprint(entry_path), "overrides": overrides or {}, "code": code_fingerprint(),
        "out": str(out)}).encode()).hexdigest()[:32]


def reuse_record(entry_path: str | Path, overrides: dict | None, result: BuildResult) -> dict:
    """The manifest fields `reuse_build` checks: the signature, each output's sha256, the result."""
    return {"signature": build_signature(entry_path, overrides, Path(result.out_dir)),
            "file_sha256": {str(f): file_digest(f) for f in result.files
                            if Path(f).name not in NOT_HASHED and Path(f).is_file()},
            "result": result.to_json()}


def reuse_build(entry_path: str | Path, out_dir: str | Path | None = None, store_url: str | None = None,
                overrides: dict | None = None) -> BuildResult | None:
    """The last build of the same inputs into the same folder, if its outputs and artifacts are intact; else
    None. Reads the manifest and hashes the outputs; never starts Prefect, never writes."""
    from nestcraft.settings import default_store

    t0 = time.perf_counter()
    entry = with_overrides(load_entry(entry_path), overrides, entry_path)
    out = output_dir(entry.name, out_dir)
    url = store_url or default_store()
    doc = read_manifest(url, entry.name)
    if not doc or "result" not in doc or doc.get("signature") != build_signature(entry_path, overrides, out):
        return None
    for path, digest in doc.get("file_sha256", {}).items():
        if not Path(path).is_file() or file_digest(path) != digest:
            return None
    if not complete(url, doc.get("refs", [])):
        return None
    result = BuildResult.from_json(doc["result"])
    for record in result.records:
        record.cached, record.seconds = True, 0.0
    result.reused, result.started, result.seconds = True, t0, time.perf_counter() - t0
    return result
