"""Content-addressed artifact store: one xarray Dataset per artifact in a zarr v3 group `<step>/<hash>`.

The store is a local folder by default, any fsspec URL otherwise (`memory://`, `s3://...`). An artifact is
written aside under a temporary name and moved into place, so no reader ever sees a half-written group and a
crash leaves no partial artifact. Every read and write uses `consolidated=False`: mixing consolidated and
unconsolidated metadata gives stale reads (see shared/notes/stack.md).

Several processes may share one store (a build's workers, two builds, `store gc`):
- on a local folder the move into place is one `rename`, so of two writers of the same artifact one wins and
  the other finds it there; a folder left half-deleted (no `zarr.json`) is moved away and replaced;
- a delete first renames the artifact aside (`.tmp-...`), so a crash mid-delete leaves no half artifact;
- temporary names carry the writer's pid and host: only a dead writer's leftovers are removed;
- every use (`put` of existing content, `get`, `exists`) refreshes an artifact's `zarr.json` mtime, and `gc`
  keeps what was used within the grace period (`NESTCRAFT_GC_GRACE_MINUTES`, default 60) unless this process
  was its last user, and keeps everything while another live process holds a `lease()`.
"""

from __future__ import annotations

import errno
import hashlib
import json
import logging
import os
import re
import socket
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import fsspec
import numpy as np

from nestcraft.errors import InputError
from nestcraft.hashing import canonical_json

if TYPE_CHECKING:  # xarray and zarr load at first use: reading a manifest (nestcraft.flows.reuse) needs neither
    import xarray as xr

HASH_CHARS = 24  # hex characters of sha256 kept in artifact names (96 bits)
TMP_PREFIX = ".tmp-"
MANIFESTS = "_builds"
LEASES = "_leases"
GRACE_ENV = "NESTCRAFT_GC_GRACE_MINUTES"
DEFAULT_GRACE_MINUTES = 60.0
HOST = "".join(c if c.isalnum() or c in "-." else "_" for c in socket.gethostname()) or "host"
_TMP_NAME = re.compile(r"^\.tmp-(\d+)@([A-Za-z0-9_.-]+?)-[0-9a-f]{32}(\.json)?$")
_OWN: dict[str, int | None] = {}  # zarr.json path -> mtime_ns this process set (None off a local disk)
log = logging.getLogger(__name__)


def grace_minutes() -> float:
    """The gc grace period: `$NESTCRAFT_GC_GRACE_MINUTES`, else 60."""
    raw = os.environ.get(GRACE_ENV, "").strip()
    try:
        return max(0.0, float(raw)) if raw else DEFAULT_GRACE_MINUTES
    except ValueError:
        raise InputError(f"${GRACE_ENV} must be a number of minutes, not {raw!r}") from None


def _tmp_name(suffix: str = "") -> str:
    return f"{TMP_PREFIX}{os.getpid()}@{HOST}-{uuid.uuid4().hex}{suffix}"


def _pid_alive(pid: int) -> bool:
    """Whether process `pid` (on this host) runs; a zombie (killed, not yet reaped) counts as ended."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except (OSError, IndexError):
        return True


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
        self.url = absolute_url(url)  # the same store from any working directory (a Dask worker's, a CLI's)
        self.fs, root = fsspec.core.url_to_fs(self.url)
        self.root = root.rstrip("/")
        self._lock = threading.Lock()
        self.fs.makedirs(self.root, exist_ok=True)
        self._local = _is_local(self.fs)
        self._ensure_group("", {"nestcraft_store": 1})

    def _ensure_group(self, key: str, attributes: dict | None = None) -> None:
        """Create the zarr group `key` unless there; another process creating it at the same time is fine."""
        meta = f"{self._path(key)}/zarr.json"
        for attempt in range(10):
            if self.fs.exists(meta):
                return
            try:
                import zarr

                zarr.open_group(self._zstore(key), mode="a", zarr_format=3, attributes=attributes or {})
                return
            except Exception:  # noqa: BLE001 - ContainsGroupError, or a half-written zarr.json of the other one
                if attempt == 9:
                    raise
                time.sleep(0.01 * (attempt + 1))

    # -- paths ---------------------------------------------------------------------------------------------
    def _path(self, key: str) -> str:
        return f"{self.root}/{key}" if key else self.root

    def _zstore(self, key: str):
        import zarr.storage

        if _is_local(self.fs):
            return zarr.storage.LocalStore(self._path(key))
        protocol = self.fs.protocol if isinstance(self.fs.protocol, str) else self.fs.protocol[0]
        return zarr.storage.FsspecStore.from_url(f"{protocol}://{self._path(key)}")

    # -- artifacts -----------------------------------------------------------------------------------------
    def exists(self, ref: str) -> bool:
        """Whether `ref` is complete in the store; counts as a use (gc's grace period starts again)."""
        return self._touch(ref)

    def _complete(self, ref: str) -> bool:
        return self.fs.exists(f"{self._path(ref)}/zarr.json")

    def _touch(self, ref: str, own: bool = False) -> bool:
        """Refresh the artifact's last use (its `zarr.json` mtime); False if it is not complete. `own`: this
        process created it (gc in this process may then collect it inside the grace period)."""
        meta = f"{self._path(ref)}/zarr.json"
        if not self._local:
            if not self.fs.exists(meta):
                return False
            if own:
                _OWN[meta] = None
            else:
                _OWN.pop(meta, None)
            return True
        try:
            os.utime(meta)
        except FileNotFoundError:
            return False
        except OSError:  # a read-only store: usable, its uses are just not recorded
            return os.path.exists(meta)
        try:
            mtime = os.stat(meta).st_mtime_ns
        except OSError:
            return False
        if own:
            _OWN[meta] = mtime
        else:
            _OWN.pop(meta, None)
        return True

    def put(self, step: str, ds: xr.Dataset) -> tuple[str, bool]:
        """Store `ds` under `step`; returns (ref, created). Atomic: written aside, then moved into place; safe
        against other processes writing the same or sibling artifacts at once."""
        ref = f"{step}/{dataset_hash(ds)}"
        if self._touch(ref):
            return ref, False
        self._ensure_group(step)
        tmp = f"{step}/{_tmp_name()}"
        try:
            ds.to_zarr(self._zstore(tmp), mode="w", consolidated=False, zarr_format=3)
            with self._lock:
                created = self._move_into_place(tmp, ref)
        finally:
            if self.fs.exists(self._path(tmp)):
                self.fs.rm(self._path(tmp), recursive=True)
        self._touch(ref, own=created)
        return ref, created

    def _move_into_place(self, tmp: str, ref: str) -> bool:
        """Move the written group `tmp` to `ref`; False if another writer's identical copy got there first. A
        folder at `ref` without `zarr.json` (an interrupted delete, an older version's crash) is replaced."""
        src, dst = self._path(tmp), self._path(ref)
        for _ in range(8):
            if self._complete(ref):
                return False
            if self._local:
                try:
                    os.rename(src, dst)  # atomic; fails if `dst` is a non-empty folder
                    return True
                except OSError as exc:
                    if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOENT):
                        raise
            elif not self.fs.exists(dst):
                self.fs.mv(src, dst, recursive=True)
                return True
            if not self._complete(ref):
                self._remove_broken(ref)
        raise OSError(f"{self.url}: could not move a new copy of {ref!r} into place")

    def _remove_broken(self, ref: str) -> None:
        """Move away and remove a folder at `ref` that has no `zarr.json`."""
        path = self._path(ref)
        if self._local:
            aside = self._path(f"{ref.split('/')[0]}/{_tmp_name()}")
            try:
                os.rename(path, aside)
            except OSError:
                return  # gone already (another writer repaired it)
            if os.path.exists(f"{aside}/zarr.json"):  # completed meanwhile by a rename: put it back
                try:
                    os.rename(aside, path)
                    return
                except OSError:
                    pass
            self.fs.rm(aside, recursive=True)
        elif self.fs.exists(path) and not self._complete(ref):
            self.fs.rm(path, recursive=True)

    def get(self, ref: str) -> xr.Dataset:
        """Load an artifact fully into memory (numpy arrays, not dask)."""
        if not self._touch(ref):
            raise InputError(f"artifact {ref!r} is not in the store", self.url)
        return self._read(ref)

    def _read(self, ref: str) -> xr.Dataset:
        import xarray as xr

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
        import xarray as xr

        return self.put(step, xr.Dataset(data, attrs=attrs or {}))

    def delete(self, ref: str) -> None:
        """Remove an artifact: renamed aside first (on a local folder), so no half artifact stays at `ref`."""
        path = self._path(ref)
        _OWN.pop(f"{path}/zarr.json", None)
        if self._local:
            aside = self._path(f"{ref.split('/')[0]}/{_tmp_name()}")
            try:
                os.rename(path, aside)
            except FileNotFoundError:
                return
            self.fs.rm(aside, recursive=True)
        elif self.fs.exists(path):
            self.fs.rm(path, recursive=True)

    def refs(self) -> list[str]:
        """All complete artifacts (temporary leftovers excluded), sorted."""
        out = []
        for step in self._children(""):
            if step.startswith((".", "_")):
                continue
            for name in self._children(step):
                if not name.startswith(TMP_PREFIX) and self._complete(f"{step}/{name}"):
                    out.append(f"{step}/{name}")
        return sorted(out)

    def incomplete(self) -> list[str]:
        """Artifact folders without `zarr.json` (half-deleted by an older version, or damaged); the next `put`
        of that content replaces them, `gc` removes them."""
        return sorted(
            f"{step}/{name}"
            for step in self._children("")
            if not step.startswith((".", "_"))
            for name in self._children(step)
            if not name.startswith(TMP_PREFIX) and not self._complete(f"{step}/{name}")
        )

    def temporaries(self) -> list[str]:
        """Every temporary group (being written or deleted right now, or left by a crash)."""
        return sorted(
            f"{step}/{name}"
            for step in self._children("")
            if not step.startswith((".", "_"))
            for name in self._children(step)
            if name.startswith(TMP_PREFIX)
        )

    def leftovers(self, grace_s: float | None = None) -> list[str]:
        """Temporary groups left by crashed writers, safe to delete: their writer (on this host) has ended, or
        they are older than the grace period (a writer on another host, or an older version's name)."""
        grace_s = grace_minutes() * 60 if grace_s is None else grace_s
        return [t for t in self.temporaries() if self._abandoned(t.split("/", 1)[1], self._path(t), grace_s)]

    def _abandoned(self, name: str, path: str, grace_s: float) -> bool:
        m = _TMP_NAME.match(name)
        if m and m.group(2) == HOST:
            return not _pid_alive(int(m.group(1)))
        age = self._age_s(path)
        return age is not None and age > grace_s

    def _age_s(self, path: str) -> float | None:
        """Seconds since `path` was last modified (None if unknown)."""
        try:
            if self._local:
                return time.time() - os.stat(path).st_mtime
            return time.time() - self.fs.modified(path).timestamp()
        except (OSError, NotImplementedError, AttributeError, ValueError):
            return None

    def verify(self) -> list[tuple[str, str]]:
        """Check that every artifact is readable and matches its content hash; returns (ref, problem) of each
        that does not, and of each incomplete artifact folder. Temporary groups are not artifacts (`refs`
        ignores them); reading counts as no use."""
        problems = []
        for ref in self.refs():
            try:
                digest = dataset_hash(self._read(ref))
            except Exception as exc:  # noqa: BLE001 - any failure to read is the finding
                problems.append((ref, f"unreadable: {type(exc).__name__}: {exc}".splitlines()[0]))
                continue
            if digest != ref.split("/", 1)[1]:
                problems.append((ref, f"content hash {digest} does not match its name"))
        problems += [(ref, "incomplete: no zarr.json") for ref in self.incomplete()]
        return problems

    def info(self, ref: str) -> ArtifactInfo:
        size = sum(self.fs.du(self._path(ref), total=False).values()) if self._complete(ref) else 0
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

    # -- leases: a build says it is using the store --------------------------------------------------------
    @contextmanager
    def lease(self, label: str = "") -> Iterator[str]:
        """While inside, `gc` in any other process removes no artifact (a build may reference old ones it has
        not read yet). The lease names this process; it ends with the block or when the process dies."""
        self.fs.makedirs(self._path(LEASES), exist_ok=True)
        path = self._path(f"{LEASES}/{_tmp_name('.json')[len(TMP_PREFIX):]}")
        with self.fs.open(path, "w") as f:
            f.write(json.dumps({"pid": os.getpid(), "host": HOST, "label": label, "since": time.time()}))
        try:
            yield path
        finally:
            if self.fs.exists(path):
                self.fs.rm(path)

    def live_leases(self, grace_s: float | None = None) -> list[dict]:
        """Leases held by other processes that still run (on another host: younger than the grace period);
        the files of ended ones are removed."""
        grace_s = grace_minutes() * 60 if grace_s is None else grace_s
        out = []
        folder = self._path(LEASES)
        if not self.fs.exists(folder):
            return out
        for p in sorted(self.fs.ls(folder, detail=False)):
            name = p.rsplit("/", 1)[-1]
            m = _TMP_NAME.match(TMP_PREFIX + name)
            if not m:
                continue
            pid, host = int(m.group(1)), m.group(2)
            if host == HOST and pid == os.getpid():
                continue
            if host == HOST and not _pid_alive(pid) or host != HOST and (self._age_s(p) or 0) > grace_s:
                self.fs.rm(p)
                continue
            out.append({"pid": pid, "host": host, "path": p})
        return out

    def gc(self, dry_run: bool = False, grace_minutes: float | None = None) -> list[str]:
        """Remove artifacts that no entry's latest build references and no build may still be using, and
        crash leftovers; returns them.

        Kept: whatever a manifest references; artifacts used (written, read, found) within the grace period
        (`grace_minutes`, default `$NESTCRAFT_GC_GRACE_MINUTES` or 60), unless this process itself was their
        last user; every artifact while another process holds a `lease()`. 0 minutes: no build is running.
        """
        grace_s = 60 * (_grace_default() if grace_minutes is None else max(0.0, grace_minutes))
        keep = {r for doc in self.manifests().values() for r in doc.get("refs", [])}
        leases = self.live_leases(grace_s) if grace_s > 0 else []
        if leases:
            log.warning("store gc: %d build(s) hold a lease on %s (pid %s); no artifact removed", len(leases),
                        self.url, ", ".join(str(lease["pid"]) for lease in leases))
        candidates = [] if leases else [r for r in self.refs() + self.incomplete() if r not in keep]
        doomed = [r for r in candidates if self._collectable(r, grace_s)] + self.leftovers(grace_s)
        if dry_run:
            return doomed
        removed = []
        for ref in doomed:
            if ref.split("/", 1)[1].startswith(TMP_PREFIX):
                if self.fs.exists(self._path(ref)):
                    self.fs.rm(self._path(ref), recursive=True)
                removed.append(ref)
            elif self._collect(ref, grace_s, keep):
                removed.append(ref)
        return removed

    def _collectable(self, ref: str, grace_s: float) -> bool:
        meta = f"{self._path(ref)}/zarr.json"
        if meta in _OWN:  # this process wrote it last: no other build has used it since
            if not self._local:
                return True
            try:
                if os.stat(meta).st_mtime_ns == _OWN[meta]:
                    return True
            except OSError:
                return True
        age = self._age_s(meta if self._complete(ref) else self._path(ref))
        return age is not None and age > grace_s

    def _collect(self, ref: str, grace_s: float, keep: set[str]) -> bool:
        """Delete `ref` unless a build started using it meanwhile: it is renamed aside, then checked again
        (a use after the rename finds it gone, and re-runs its step)."""
        if grace_s > 0 and self.live_leases(grace_s):
            return False
        if not self._local:
            self.delete(ref)
            return True
        path = self._path(ref)
        aside = self._path(f"{ref.split('/')[0]}/{_tmp_name()}")
        try:
            os.rename(path, aside)
        except FileNotFoundError:
            return False
        meta = f"{aside}/zarr.json"
        own = _OWN.pop(f"{path}/zarr.json", None)
        try:
            used = os.stat(meta).st_mtime_ns != own and time.time() - os.stat(meta).st_mtime <= grace_s
        except OSError:
            used = False
        if used and ref not in keep:
            try:
                os.rename(aside, path)  # touched between the check and the rename: put back
                return False
            except OSError:
                pass
        self.fs.rm(aside, recursive=True)
        return True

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


def _grace_default() -> float:
    return grace_minutes()


def absolute_url(url: str | Path) -> str:
    """A store URL as every process sees it: a local path made absolute, any other fsspec URL as given."""
    text = str(url)
    return text if "://" in text else os.path.abspath(os.path.expanduser(text))


def read_manifest(url: str | Path, entry: str) -> dict | None:
    """The latest build manifest of `entry` in the store at `url` (None if there is none), read with fsspec
    alone: no zarr, no xarray, nothing created."""
    fs, root = fsspec.core.url_to_fs(absolute_url(url))
    path = f"{root.rstrip('/')}/{MANIFESTS}/{_safe(entry)}.json"
    try:
        return json.loads(fs.cat_file(path))
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def complete(url: str | Path, refs: list[str]) -> bool:
    """Whether every artifact `refs` is complete in the store at `url` (no use is recorded)."""
    fs, root = fsspec.core.url_to_fs(absolute_url(url))
    return all(fs.exists(f"{root.rstrip('/')}/{ref}/zarr.json") for ref in refs)


def _is_local(fs) -> bool:
    return "file" in (fs.protocol if isinstance(fs.protocol, tuple) else (fs.protocol,))


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)
