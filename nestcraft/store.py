"""Content-addressed artifact store: one xarray Dataset per artifact in a zarr v3 group `<step>/<hash>`.

The store is a local folder by default, any fsspec URL otherwise (`memory://`, `s3://...`). An artifact is
written aside under a temporary name and moved into place, so no reader ever sees a half-written group and a
crash leaves no partial artifact. Every read and write uses `consolidated=False`: mixing consolidated and
unconsolidated metadata gives stale reads (see shared/notes/stack.md).
"""

from __future__ import annotations

import hashlib
import json
import threading
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import fsspec
import numpy as np
import xarray as xr
import zarr

from nestcraft.errors import InputError
from nestcraft.hashing import canonical_json

HASH_CHARS = 24  # hex characters of sha256 kept in artifact names (96 bits)
TMP_PREFIX = ".tmp-"
MANIFESTS = "_builds"


def dataset_hash(ds: xr.Dataset) -> str:
    """Hash of a Dataset's content: every variable's name, dims, dtype, shape and bytes, plus its attrs."""
    h = hashlib.sha256()
    for name in sorted(ds.variables):
        var = ds.variables[name]
        values = np.ascontiguousarray(var.values)
        h.update(json.dumps([name, list(var.dims), values.dtype.str, list(values.shape)]).encode())
        h.update(values.tobytes())
        h.update(canonical_json(var.attrs).encode())
    h.update(canonical_json(ds.attrs).encode())
    return h.hexdigest()[:HASH_CHARS]


@dataclass(frozen=True)
class ArtifactInfo:
    """One row of `nestcraft store ls`."""

    ref: str
    step: str
    bytes: int
    name: str


class Store:
    """A zarr v3 artifact store at a local path or fsspec URL.

    Artifacts are addressed by `ref = "<step>/<content hash>"`. `put` is idempotent: writing the same content
    twice yields the same ref and writes nothing the second time. `created` tells whether this process wrote it.
    """

    def __init__(self, url: str | Path):
        self.url = str(url)
        self.fs, root = fsspec.core.url_to_fs(self.url)
        self.root = root.rstrip("/")
        self._lock = threading.Lock()
        self.fs.makedirs(self.root, exist_ok=True)
        root_meta = f"{self.root}/zarr.json"
        if not self.fs.exists(root_meta):
            zarr.open_group(self._zstore(""), mode="a", zarr_format=3, attributes={"nestcraft_store": 1})

    # -- paths ---------------------------------------------------------------------------------------------
    def _path(self, key: str) -> str:
        return f"{self.root}/{key}" if key else self.root

    def _zstore(self, key: str):
        if _is_local(self.fs):
            return zarr.storage.LocalStore(self._path(key))
        protocol = self.fs.protocol if isinstance(self.fs.protocol, str) else self.fs.protocol[0]
        return zarr.storage.FsspecStore.from_url(f"{protocol}://{self._path(key)}")

    # -- artifacts -----------------------------------------------------------------------------------------
    def exists(self, ref: str) -> bool:
        return self.fs.exists(f"{self._path(ref)}/zarr.json")

    def put(self, step: str, ds: xr.Dataset) -> tuple[str, bool]:
        """Store `ds` under `step`; returns (ref, created). Atomic: written aside, then moved into place."""
        ref = f"{step}/{dataset_hash(ds)}"
        if self.exists(ref):
            return ref, False
        step_meta = f"{self._path(step)}/zarr.json"
        if not self.fs.exists(step_meta):
            zarr.open_group(self._zstore(step), mode="a", zarr_format=3)
        tmp = f"{step}/{TMP_PREFIX}{uuid.uuid4().hex}"
        try:
            ds.to_zarr(self._zstore(tmp), mode="w", consolidated=False, zarr_format=3)
            with self._lock:
                if self.exists(ref):  # another writer won the race with identical content
                    return ref, False
                self.fs.mv(self._path(tmp), self._path(ref), recursive=True)
        finally:
            if self.fs.exists(self._path(tmp)):
                self.fs.rm(self._path(tmp), recursive=True)
        return ref, True

    def get(self, ref: str) -> xr.Dataset:
        """Load an artifact fully into memory (numpy arrays, not dask)."""
        if not self.exists(ref):
            raise InputError(f"artifact {ref!r} is not in the store", self.url)
        with xr.open_dataset(self._zstore(ref), engine="zarr", consolidated=False, chunks=None) as ds:
            return ds.load()

    def get_mesh(self, ref: str) -> tuple[np.ndarray, np.ndarray]:
        """The `vertices : (V, 3)` and `faces : (F, 3)` of a mesh artifact (as stored: float64, int64)."""
        ds = self.get(ref)
        if "vertices" not in ds or "faces" not in ds:
            raise InputError(f"artifact {ref!r} is not a mesh (expected `vertices` and `faces`)", self.url)
        return ds["vertices"].values, ds["faces"].values

    def put_mesh(self, step: str, vertices: np.ndarray, faces: np.ndarray, attrs: dict | None = None,
                 **per_face: np.ndarray) -> tuple[str, bool]:
        """Store a mesh under `step`, with `attrs` and `(F,)` arrays per face (e.g. `source=`); returns
        (ref, created) as `put` does. Dtypes are kept: the same arrays give the same ref as before."""
        data = {"vertices": (("vertex", "xyz"), vertices), "faces": (("face", "corner"), faces)}
        data.update({name: (("face",), values) for name, values in per_face.items()})
        return self.put(step, xr.Dataset(data, attrs=attrs or {}))

    def delete(self, ref: str) -> None:
        if self.fs.exists(self._path(ref)):
            self.fs.rm(self._path(ref), recursive=True)

    def refs(self) -> list[str]:
        """All complete artifacts (temporary leftovers excluded), sorted."""
        out = []
        for step in self._children(""):
            if step.startswith((".", "_")):
                continue
            for name in self._children(step):
                if not name.startswith(TMP_PREFIX) and self.exists(f"{step}/{name}"):
                    out.append(f"{step}/{name}")
        return sorted(out)

    def leftovers(self) -> list[str]:
        """Temporary groups left by crashed writers (safe to delete when no build is running)."""
        return sorted(
            f"{step}/{name}"
            for step in self._children("")
            if not step.startswith((".", "_"))
            for name in self._children(step)
            if name.startswith(TMP_PREFIX)
        )

    def info(self, ref: str) -> ArtifactInfo:
        size = sum(self.fs.du(self._path(ref), total=False).values()) if self.exists(ref) else 0
        try:
            attrs = json.loads(self.fs.cat_file(f"{self._path(ref)}/zarr.json")).get("attributes", {})
        except (OSError, ValueError):
            attrs = {}
        return ArtifactInfo(ref=ref, step=ref.split("/")[0], bytes=int(size), name=str(attrs.get("name", "")))

    def _children(self, key: str) -> list[str]:
        path = self._path(key)
        if not self.fs.exists(path):
            return []
        names = []
        for entry in self.fs.ls(path, detail=True):
            if entry["type"] == "directory":
                names.append(entry["name"].rstrip("/").rsplit("/", 1)[-1])
        return sorted(names)

    # -- build manifests (what each catalog entry's latest build references) -------------------------------
    def write_manifest(self, entry: str, refs: list[str], extra: dict | None = None) -> None:
        doc = {"entry": entry, "refs": sorted(set(refs)), **(extra or {})}
        self.fs.makedirs(self._path(MANIFESTS), exist_ok=True)
        tmp = self._path(f"{MANIFESTS}/{TMP_PREFIX}{uuid.uuid4().hex}.json")
        with self.fs.open(tmp, "w") as f:
            f.write(json.dumps(doc, indent=1, sort_keys=True))
        self.fs.mv(tmp, self._path(f"{MANIFESTS}/{_safe(entry)}.json"))

    def manifests(self) -> dict[str, dict]:
        out = {}
        path = self._path(MANIFESTS)
        if not self.fs.exists(path):
            return out
        for p in sorted(self.fs.ls(path, detail=False)):
            name = p.rsplit("/", 1)[-1]
            if name.endswith(".json") and not name.startswith(TMP_PREFIX):
                doc = json.loads(self.fs.cat_file(p))
                out[doc.get("entry", name[:-5])] = doc
        return out

    def gc(self, dry_run: bool = False) -> list[str]:
        """Remove artifacts (and crash leftovers) that no entry's latest build references; returns them."""
        keep = {r for doc in self.manifests().values() for r in doc.get("refs", [])}
        doomed = [r for r in self.refs() if r not in keep] + self.leftovers()
        if not dry_run:
            for ref in doomed:
                self.delete(ref)
        return doomed

    @contextmanager
    def rollback_on_error(self) -> Iterator[list[str]]:
        """Collect refs created during a build; if the build fails, remove them so the store is as before."""
        created: list[str] = []
        try:
            yield created
        except BaseException:
            for ref in created:
                self.delete(ref)
            raise


def _is_local(fs) -> bool:
    return "file" in (fs.protocol if isinstance(fs.protocol, tuple) else (fs.protocol,))


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)
