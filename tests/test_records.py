"""Result records written without Prefect are Prefect's: each side reads what the other wrote, by the same key."""

from __future__ import annotations

import json

from nestcraft.records import read_record, record_path, write_record

RESULT = {"ref": "papermesh/4a457d70fcb7c8bf8de31db8", "created": ["papermesh/4a457d70fcb7c8bf8de31db8"],
          "stats": {"faces": 6, "seconds": 7.25, "notes": ["a \"quoted\" note", "ünïcode"]}, "pages": None}


def _prefect_store(folder):
    from prefect.filesystems import LocalFileSystem
    from prefect.results import ResultStore, resolve_serializer

    return ResultStore(result_storage=LocalFileSystem(basepath=str(folder)), serializer=resolve_serializer("json"))


def test_prefect_reads_a_record_written_without_it(tmp_path):
    path = write_record(tmp_path / "results", "unfold-0123abcd", RESULT)
    assert path == record_path(tmp_path / "results", "unfold-0123abcd") and path.is_file()
    store = _prefect_store(tmp_path / "results")
    assert store.exists("unfold-0123abcd") and store.read("unfold-0123abcd").result == RESULT
    assert not list(path.parent.glob(".*.tmp"))  # written aside, then moved in place


def test_a_record_prefect_wrote_is_read_without_it(tmp_path):
    _prefect_store(tmp_path).write(obj=RESULT, key="layout-89ef")
    assert read_record(tmp_path, "layout-89ef") == RESULT
    ours = json.loads(write_record(tmp_path / "ours", "layout-89ef", RESULT).read_text())
    theirs = json.loads((tmp_path / "layout-89ef").read_text())
    assert ours["metadata"]["serializer"] == theirs["metadata"]["serializer"]
    assert json.loads(ours["result"]) == json.loads(theirs["result"])


def test_missing_expired_or_foreign_records_read_as_none(tmp_path):
    assert read_record(tmp_path, "nothing-here") is None
    path = write_record(tmp_path, "old", RESULT)
    record = json.loads(path.read_text())
    record["metadata"]["expiration"] = "2001-01-01T00:00:00Z"
    path.write_text(json.dumps(record))
    assert read_record(tmp_path, "old") is None
    record["metadata"]["expiration"] = None
    record["metadata"]["serializer"] = {"type": "pickle", "picklelib": "cloudpickle"}
    path.write_text(json.dumps(record))
    assert read_record(tmp_path, "old") is None  # not ours to decode: the step runs again
    (tmp_path / "torn").write_text('{"metadata": {"storage_key"')
    assert read_record(tmp_path, "torn") is None
