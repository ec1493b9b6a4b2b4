"""Content hashes shared by the cache keys, the store and the input step: file bytes and canonical JSON.

This module imports no other nestcraft module on purpose: a step's code version covers every nestcraft
module it imports transitively (see `nestcraft.caching.code_version`), so the helpers every step needs must
not drag the catalog schema or the geometry stack into every key.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

_FILE_HASHES: dict[tuple[str, int, int], str] = {}


def file_digest(path: str | Path) -> str:
    """sha256 of a file's bytes, memoised on (path, size, mtime) within the process."""
    p = Path(path)
    st = p.stat()
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _FILE_HASHES:
        h = hashlib.sha256()
        with p.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        _FILE_HASHES[key] = h.hexdigest()
    return _FILE_HASHES[key]


def canonical_json(obj) -> str:
    """JSON with sorted keys and numpy scalars/arrays turned into plain types: a stable hashing form."""
    return json.dumps(_plain(obj), sort_keys=True, separators=(",", ":"))


def _plain(obj):
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj
