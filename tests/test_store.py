"""The artifact store: content addressing, atomic writes, rollback, gc, local and fsspec URLs; several processes
writing at once, half-deleted artifacts, gc beside other processes, verify."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from nestcraft.cli import app
from nestcraft.errors import InputError
from nestcraft.store import HOST, Store, dataset_hash


def _ds(seed: int = 0, name: str = "a") -> xr.Dataset:
    rng = np.random.default_rng(seed)
    return xr.Dataset({"vertices": (("vertex", "xyz"), rng.random((5, 3))),
                       "faces": (("face", "corner"), rng.integers(0, 5, (4, 3)))},
                      attrs={"name": name, "report": {"genus": 0}})


@pytest.fixture(params=["local", "memory"])
def store(request, tmp_path):
    url = str(tmp_path / "s.zarr") if request.param == "local" else f"memory://{tmp_path.name}/s.zarr"
    return Store(url)


def test_put_is_content_addressed_and_idempotent(store):
    ref, created = store.put("surface", _ds(0))
    assert created and ref == f"surface/{dataset_hash(_ds(0))}"
    assert store.put("surface", _ds(0)) == (ref, False)
    other, _ = store.put("surface", _ds(1))
    assert other != ref
    assert store.refs() == sorted([ref, other])


def test_round_trip_keeps_dtypes_values_and_attrs(store):
    ds = _ds(3, name="brain ü")
    back = store.get(store.put("surface", ds)[0])
    assert back["faces"].dtype == ds["faces"].dtype
    np.testing.assert_array_equal(back["vertices"].values, ds["vertices"].values)
    assert back.attrs == {"name": "brain ü", "report": {"genus": 0}}
    assert isinstance(back["vertices"].data, np.ndarray)  # loaded, not lazy dask


def test_attrs_change_the_hash():
    a, b = _ds(0), _ds(0)
    b.attrs["name"] = "b"
    assert dataset_hash(a) != dataset_hash(b)


def test_failed_write_leaves_no_partial_artifact(store, monkeypatch):
    ds = _ds(5)

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(xr.Dataset, "to_zarr", boom)
    with pytest.raises(OSError):
        store.put("surface", ds)
    assert store.refs() == [] and store.leftovers() == []


def test_rollback_removes_only_new_artifacts(store):
    kept, _ = store.put("surface", _ds(0))
    with pytest.raises(RuntimeError), store.rollback_on_error() as created:
        ref, new = store.put("surface", _ds(1))
        created.append(ref)
        raise RuntimeError("later step failed")
    assert store.refs() == [kept]


def test_gc_keeps_what_latest_builds_reference(store):
    a, _ = store.put("surface", _ds(0))
    b, _ = store.put("papermesh", _ds(1))
    store.write_manifest("model-x", [a])
    assert store.gc(dry_run=True) == [b]
    assert store.refs() == sorted([a, b])
    assert store.gc() == [b]
    assert store.refs() == [a]


# -- several processes, crashes, gc beside builds -----------------------------------------------------------------

def _writer(root: str, trials: int, index: int, barrier, results) -> None:
    """One of several processes: per trial, wait for the others, then open the fresh store and write the same
    first artifact of a step, one of its own (a sibling) and the first of another step."""
    import traceback

    for trial in range(trials):
        barrier.wait()
        try:
            s = Store(f"{root}/{trial}.zarr")
            shared = s.put("surface", _ds(0))
            own = s.put("surface", _ds(100 + index))
            other = s.put(f"step{trial % 3}", _ds(1))
            results.put((trial, index, shared, own, other, None))
        except BaseException:  # noqa: BLE001 - reported to the test
            results.put((trial, index, None, None, None, traceback.format_exc()))


@pytest.mark.slow
def test_writers_in_several_processes_never_fail(tmp_path):
    import multiprocessing as mp

    trials, writers = 30, 4
    ctx = mp.get_context("spawn")
    barrier, results = ctx.Barrier(writers), ctx.Queue()
    procs = [ctx.Process(target=_writer, args=(str(tmp_path), trials, i, barrier, results)) for i in range(writers)]
    for p in procs:
        p.start()
    rows = [results.get(timeout=600) for _ in range(trials * writers)]
    for p in procs:
        p.join()
    errors = [row[5] for row in rows if row[5]]
    assert errors == []
    for trial in range(trials):
        mine = [row for row in rows if row[0] == trial]
        assert sum(row[2][1] for row in mine) == 1  # exactly one writer created the shared artifact
        assert sum(row[4][1] for row in mine) == 1
        assert all(row[3][1] for row in mine)
        s = Store(tmp_path / f"{trial}.zarr")
        assert len(s.refs()) == writers + 2
        assert s.verify() == [] and s.temporaries() == [] and s.incomplete() == []


def test_half_deleted_artifact_is_repaired_on_the_next_write(tmp_path):
    store = Store(tmp_path / "s.zarr")
    ref, _ = store.put("surface", _ds(0))
    folder = tmp_path / "s.zarr" / ref
    (folder / "zarr.json").unlink()  # a delete interrupted after its first file (an older version's rm)
    assert not store.exists(ref) and store.incomplete() == [ref] and store.refs() == []
    assert store.verify() == [(ref, "incomplete: no zarr.json")]
    assert store.put("surface", _ds(0)) == (ref, True)
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        p.name for p in (tmp_path / "s.zarr" / store.put("surface", _ds(0))[0]).iterdir())
    xr.testing.assert_identical(store.get(ref), _ds(0))
    assert store.incomplete() == [] and store.temporaries() == [] and store.verify() == []
    # an empty folder at the ref (everything but the folder removed) is replaced as well
    for p in sorted(folder.rglob("*"), reverse=True):
        p.rmdir() if p.is_dir() else p.unlink()
    assert store.put("surface", _ds(0)) == (ref, True) and store.verify() == []


def test_interrupted_delete_leaves_no_half_artifact(tmp_path, monkeypatch):
    store = Store(tmp_path / "s.zarr")
    ref, _ = store.put("surface", _ds(0))

    def crash(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(store.fs, "rm", crash)
    with pytest.raises(KeyboardInterrupt):
        store.delete(ref)
    monkeypatch.undo()
    assert store.refs() == [] and store.incomplete() == []
    assert len(store.temporaries()) == 1 and store.leftovers() == []  # its writer (this process) still runs
    assert store.put("surface", _ds(0)) == (ref, True)


def _age(store: Store, ref: str, minutes: float) -> None:
    meta = f"{store.root}/{ref}/zarr.json"
    t = time.time() - 60 * minutes
    os.utime(meta, (t, t))


def test_gc_keeps_what_another_process_used_within_the_grace_period(tmp_path, monkeypatch):
    url = str(tmp_path / "s.zarr")
    script = ("import sys; from tests.test_store import _ds; from nestcraft.store import Store; "
              "s = Store(sys.argv[1]); print(s.put('fitted', _ds(7))[0]); print(s.put('fitted', _ds(8))[0])")
    out = subprocess.run([sys.executable, "-c", script, url], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).parents[1])
    theirs, older = out.stdout.split()
    store = Store(url)
    mine, _ = store.put("fitted", _ds(9))
    _age(store, older, 61)
    assert store.gc(dry_run=True) == sorted([mine, older])  # this process's own, and one unused for an hour
    monkeypatch.setenv("NESTCRAFT_GC_GRACE_MINUTES", "120")
    assert store.gc() == [mine]
    monkeypatch.setenv("NESTCRAFT_GC_GRACE_MINUTES", "30")
    assert store.gc() == [older]
    assert store.refs() == [theirs]
    _age(store, theirs, 45)
    assert store.exists(theirs)  # a use: the grace period starts again
    assert store.gc() == [] and store.gc(grace_minutes=0) == [theirs]
    monkeypatch.setenv("NESTCRAFT_GC_GRACE_MINUTES", "soon")
    with pytest.raises(InputError, match="NESTCRAFT_GC_GRACE_MINUTES"):
        store.gc()


def test_gc_removes_nothing_while_another_process_holds_a_lease(tmp_path):
    url = str(tmp_path / "s.zarr")
    store = Store(url)
    old, _ = store.put("fitted", _ds(1))
    _age(store, old, 600)
    script = ("import sys, time; from nestcraft.store import Store; s = Store(sys.argv[1])\n"
              "with s.lease('build'):\n    print('in', flush=True); sys.stdin.readline()\n")
    holder = subprocess.Popen([sys.executable, "-c", script, url], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "in"
        assert [lease["pid"] for lease in store.live_leases()] == [holder.pid]
        assert store.gc() == [] and store.refs() == [old]  # (`exists` would count as a use)
    finally:
        holder.kill()
        holder.wait()
    assert store.live_leases() == []  # the dead holder's lease is dropped
    assert store.gc() == [old]


def test_gc_removes_only_dead_writers_leftovers(tmp_path):
    store = Store(tmp_path / "s.zarr")
    ref, _ = store.put("surface", _ds(0))
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True).stdout.strip()
    step = tmp_path / "s.zarr" / "surface"
    shutil.copytree(step / ref.split("/")[1], step / f".tmp-{dead}@{HOST}-{'a' * 32}")
    shutil.copytree(step / ref.split("/")[1], step / f".tmp-{os.getpid()}@{HOST}-{'b' * 32}")  # being written
    assert store.leftovers() == [f"surface/.tmp-{dead}@{HOST}-{'a' * 32}"]
    store.write_manifest("m", [ref])
    assert store.gc() == [f"surface/.tmp-{dead}@{HOST}-{'a' * 32}"]
    assert store.temporaries() == [f"surface/.tmp-{os.getpid()}@{HOST}-{'b' * 32}"] and store.refs() == [ref]


def test_verify_finds_damaged_artifacts(tmp_path):
    store = Store(tmp_path / "s.zarr")
    a, _ = store.put("surface", _ds(0))
    b, _ = store.put("surface", _ds(1))
    c, _ = store.put("papermesh", _ds(2))
    assert store.verify() == []
    chunk = next(p for p in (tmp_path / "s.zarr" / a / "vertices").rglob("*") if p.is_file() and p.name != "zarr.json")
    chunk.write_bytes(chunk.read_bytes()[:-3])  # truncated
    meta = tmp_path / "s.zarr" / b / "zarr.json"
    meta.write_text(meta.read_text().replace('"name": "a"', '"name": "z"'))  # different content under b's name
    (tmp_path / "s.zarr" / c / "zarr.json").write_text("{not json")
    problems = dict(store.verify())
    assert sorted(problems) == sorted([a, b, c]) and problems[c].startswith("unreadable")
    assert problems[b].startswith("content hash")
    assert problems[a].startswith(("unreadable", "content hash"))
    result = CliRunner().invoke(app, ["store", "verify", "--store", str(tmp_path / "s.zarr")])
    assert result.exit_code == 2
    for ref in problems:
        assert ref in result.output
