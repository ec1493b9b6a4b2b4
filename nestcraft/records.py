"""Prefect 3 result records of step results in a local folder, read and written without importing Prefect.

A step's cached result is the JSON file `<folder>/<cache key>` that Prefect's `ResultStore` writes for a task
with `result_serializer="json"`: `{"metadata": {storage_key, expiration, serializer, prefect_version,
storage_block_id}, "result": "<the result as JSON text>"}`. `nestcraft unfold` without a Prefect API reads
and writes the same files (`caching.call_cached`), so a direct run and a task run share one cache without
the direct run paying Prefect's import (1.2-1.8 s). Only local folders and plain JSON: other storage, and
results holding objects Prefect's encoder tagged (`{"__class__": ...}`), go through Prefect (`PrefectEncoded`).
"""

from __future__ import annotations

import json
import os
import uuid
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

JSON_SERIALIZER = {  # what Prefect records for `result_serializer="json"` (prefect.serializers.JSONSerializer)
    "type": "json", "jsonlib": "json", "object_encoder": "prefect.serializers.prefect_json_object_encoder",
    "object_decoder": "prefect.serializers.prefect_json_object_decoder", "dumps_kwargs": {}, "loads_kwargs": {},
}


class PrefectEncoded(ValueError):
    """A record whose result holds objects Prefect's JSON encoder tagged: only Prefect decodes it as Prefect would."""


def record_path(folder: str | Path, key: str) -> Path:
    """Where Prefect's `LocalFileSystem(basepath=folder)` keeps the record of `key`."""
    return Path(folder).expanduser().resolve() / key


def _load(path: Path) -> dict | None:
    try:
        record = json.loads(path.read_bytes())
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or not isinstance(record.get("metadata"), dict) or "result" not in record:
        return None
    return record


def _fresh(record: dict) -> bool:
    """No expiration, or one in the future (as `ResultStore.exists`)."""
    when = record["metadata"].get("expiration")
    if when is None:
        return True
    try:
        expires = datetime.fromisoformat(str(when).replace("Z", "+00:00"))
    except ValueError:
        return False
    return expires.tzinfo is not None and expires > datetime.now(UTC)


def _plain(obj: dict) -> dict:
    """`json.loads` object hook: refuse the objects Prefect's decoder would turn back into classes."""
    if "__class__" in obj or "__exc_type__" in obj:
        raise PrefectEncoded(obj.get("__class__") or obj.get("__exc_type__"))
    return obj


def read_record(folder: str | Path, key: str) -> dict | None:
    """The cached JSON result of `key`, or None when there is none usable (missing, expired, not JSON, or
    written with another serializer: then the step runs again and its record is replaced). Raises
    `PrefectEncoded` for a result only Prefect's decoder reads the same."""
    record = _load(record_path(folder, key))
    if record is None or not _fresh(record) or record["metadata"].get("serializer", {}).get("type") != "json":
        return None
    result = record["result"]
    try:
        return json.loads(result, object_hook=_plain) if isinstance(result, str) else None
    except PrefectEncoded:
        raise
    except ValueError:
        return None


def write_record(folder: str | Path, key: str, result: dict) -> Path:
    """Write `result` as Prefect would (the same JSON fields), atomically: a killed run leaves no half record.
    Raises TypeError for a result plain JSON cannot hold (then Prefect's encoder writes it)."""
    path = record_path(folder, key)
    try:
        prefect_version = version("prefect")
    except PackageNotFoundError:  # pragma: no cover - Prefect is a dependency
        prefect_version = "unknown"
    record = {"metadata": {"storage_key": str(path), "expiration": None, "serializer": JSON_SERIALIZER,
                           "prefect_version": prefect_version, "storage_block_id": None},
              "result": json.dumps(result)}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    tmp.write_text(json.dumps(record, separators=(",", ":")))
    os.replace(tmp, path)
    return path
