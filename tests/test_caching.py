"""Cache keys: code versions cover every nestcraft module a step uses; file parameters count by content; a
direct call and a task run share one key and one record."""

from __future__ import annotations

import ast
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from nestcraft import caching
from nestcraft.caching import ORCHESTRATION, _nestcraft_imports, call_cached, code_version, step_key, step_task
from nestcraft.tasks.cut.level_cut import cut_level_step
from nestcraft.tasks.print.pdf import print_pdf


def test_code_version_covers_the_modules_a_step_imports():
    used = _nestcraft_imports("nestcraft.tasks.cut.level_cut")
    for module in ("nestcraft.tasks.cut.envelope", "nestcraft.tasks.cut.repair", "nestcraft.tasks.stability.assembly",
                   "nestcraft.tasks.stability.physics", "nestcraft.tolerances"):
        assert module in used  # a change to the geometry or the physics re-runs the cut step
    assert "nestcraft.tasks.unfold.unfolder" not in used and "nestcraft.tasks.print.pdf" not in used
    assert "nestcraft.tasks.stability.assembly" not in _nestcraft_imports("nestcraft.tasks.print.pdf")


UNRELATED = ("nestcraft.catalog", "nestcraft.sources", "nestcraft.tasks.input.procedural", "nestcraft.shapes",
             "nestcraft.tasks.papermesh.shrinkwrap")


@pytest.mark.parametrize("module", ["nestcraft.tasks.viewpoint.entropy", "nestcraft.tasks.print.pdf"])
def test_code_version_leaves_out_the_catalog_schema(module):
    used = _nestcraft_imports(module)
    assert module in used and "nestcraft.store" in used
    for unrelated in UNRELATED + tuple(ORCHESTRATION):
        assert unrelated not in used  # editing the catalog schema re-runs no viewpoint ranking, no PDF


@pytest.fixture
def fresh_code_caches(monkeypatch, tmp_path):
    """No import names remembered, in this process or on disk (the source tree's cache is left alone)."""
    monkeypatch.setattr(caching, "IMPORTS_CACHE", tmp_path / "imports.json")
    monkeypatch.setattr(caching, "_NAMES", {})
    caching._nestcraft_imports.cache_clear()
    yield tmp_path / "imports.json"
    caching._nestcraft_imports.cache_clear()


def test_editing_the_catalog_schema_keeps_the_viewpoint_and_pdf_code_versions(monkeypatch, fresh_code_caches):
    from nestcraft.tasks.viewpoint.entropy import rank_level_views

    def versions(edited: tuple[str, ...]) -> tuple[str, str]:
        real = caching._module_source
        monkeypatch.setattr(caching, "_module_source", lambda name: real(name) + ("\n#" if name in edited else ""))
        caching._nestcraft_imports.cache_clear()
        try:
            return code_version(rank_level_views.fn, "1"), code_version(print_pdf.fn, "1")
        finally:
            monkeypatch.setattr(caching, "_module_source", real)
            caching._nestcraft_imports.cache_clear()

    before = versions(())
    assert versions(UNRELATED) == before
    assert versions(("nestcraft.store",)) != before  # both read and write the store: its code counts
    viewpoint, pdf = versions(("nestcraft.tasks.viewpoint.entropy",))
    assert viewpoint != before[0] and pdf == before[1]


def test_hashing_helpers_import_no_nestcraft_module():
    source = open(importlib.util.find_spec("nestcraft.hashing").origin).read()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            assert not (node.module or "").startswith("nestcraft")
        elif isinstance(node, ast.Import):
            assert not any(a.name.startswith("nestcraft") for a in node.names)


def test_code_version_depends_on_the_version_and_the_code():
    a, b = code_version(cut_level_step.fn, "1"), code_version(cut_level_step.fn, "2")
    assert a != b and a.startswith("1:") and code_version(cut_level_step.fn, "1") == a
    assert code_version(print_pdf.fn, "1") != a


def test_file_parameters_count_by_content(tmp_path):
    one, two, other = tmp_path / "a.stl", tmp_path / "sub" / "b.stl", tmp_path / "c.stl"
    two.parent.mkdir()
    one.write_bytes(b"same bytes")
    two.write_bytes(b"same bytes")
    other.write_bytes(b"other bytes")
    key = lambda p: step_key("load", "1:x", {"path": str(p), "name": "skin"}, ("path",))  # noqa: E731
    assert key(one) == key(two) != key(other)


def test_code_versions_are_never_parsed_in_two_threads_at_once(monkeypatch, fresh_code_caches):
    """A mapped step computes its first keys in several threads at once; CPython 3.11's `ast.parse` is not
    thread-safe ("AST constructor recursion depth mismatch"), and a key function that raises makes Prefect
    skip the cache for that item on every build (Colin27's `load[temporal-lobe]` re-ran each time)."""
    import threading
    import time
    from concurrent.futures import ThreadPoolExecutor

    real_parse, active, most = ast.parse, [0], [0]
    guard = threading.Lock()

    def parse(*args, **kwargs):
        with guard:
            active[0] += 1
            most[0] = max(most[0], active[0])
        time.sleep(0.002)  # wide enough for another thread to enter, were it allowed to
        try:
            return real_parse(*args, **kwargs)
        finally:
            with guard:
                active[0] -= 1

    monkeypatch.setattr(caching.ast, "parse", parse)
    _nestcraft_imports.cache_clear()
    try:
        with ThreadPoolExecutor(8) as pool:
            versions = list(pool.map(lambda _: code_version(print_pdf.fn, "1"), range(8)))
    finally:
        _nestcraft_imports.cache_clear()
    assert most[0] == 1 and len(set(versions)) == 1


def test_where_the_store_lies_is_no_part_of_a_key():
    a = step_key("fit", "1:abc", {"mesh_ref": "surface/1", "store_url": "/a/store.zarr"})
    assert a == step_key("fit", "1:abc", {"mesh_ref": "surface/1", "store_url": "s3://b/store.zarr"})
    assert a != step_key("fit", "1:abc", {"mesh_ref": "surface/2", "store_url": "/a/store.zarr"})


def test_results_live_with_the_store_unless_configured(monkeypatch, tmp_path):
    from nestcraft.settings import results_dir

    monkeypatch.delenv("NESTCRAFT_RESULTS", raising=False)
    monkeypatch.chdir(tmp_path)
    assert results_dir("s.zarr") == str(tmp_path / "s.zarr" / "_results")  # absolute: any working directory
    assert results_dir("s3://bucket/s.zarr") == "s3://bucket/s.zarr/_results"
    monkeypatch.setenv("NESTCRAFT_RESULTS", str(tmp_path / "shared"))
    assert results_dir("s.zarr") == str(tmp_path / "shared")


@step_task("double", version="1")
def double(x: int, scale: int = 2) -> dict:
    """A step whose result is plain JSON."""
    return {"x": x * scale, "created": []}


@step_task("where", version="1")
def where(name: str) -> dict:
    """A step whose result holds an object only Prefect's JSON encoder writes (a path)."""
    return {"path": Path("/tmp") / name}


def test_a_steps_key_is_its_prefect_tasks_key():
    """The direct call path and a task run compute one key: inputs with defaults, parameters, code version."""
    inputs = double.bind({"x": 3})
    assert inputs == {"x": 3, "scale": 2}
    key = double.key(inputs)
    assert key == double.task.cache_policy.compute_key(task_ctx=None, inputs=inputs, flow_parameters={})
    assert key == step_key("double", code_version(double.raw, "1"), {"x": 3, "scale": 2})
    assert key.startswith("double-") and key != double.key(double.bind({"x": 3, "scale": 3}))
    assert double.code().startswith("1:") and double.name == "double" and double.fn(x=4) == {"x": 8, "created": []}


def test_direct_calls_write_the_records_prefect_reads(tmp_path):
    from prefect.filesystems import LocalFileSystem
    from prefect.results import ResultStore, resolve_serializer

    assert call_cached(double, {"x": 5}, storage=tmp_path) == ({"x": 10, "created": []}, False)
    assert call_cached(double, {"x": 5}, storage=tmp_path) == ({"x": 10, "created": []}, True)
    prefect_records = ResultStore(result_storage=LocalFileSystem(basepath=str(tmp_path)),
                                  serializer=resolve_serializer("json"))
    key = double.key(double.bind({"x": 5}))
    assert prefect_records.read(key).result == {"x": 10, "created": []}
    prefect_records.write(obj={"x": -1, "created": []}, key=key)  # what a task run would have left
    assert call_cached(double, {"x": 5}, storage=tmp_path) == ({"x": -1, "created": []}, True)
    assert call_cached(double, {"x": 5}, refresh=True, storage=tmp_path) == ({"x": 10, "created": []}, False)


def test_results_only_prefect_encodes_go_through_prefect(tmp_path):
    first, cached = call_cached(where, {"name": "a"}, storage=tmp_path)
    assert not cached and first == {"path": Path("/tmp/a")}
    again, cached = call_cached(where, {"name": "a"}, storage=tmp_path)
    assert cached and again == first and isinstance(again["path"], Path)  # decoded by Prefect, not left a dict


def _in_a_fresh_process(code: str) -> None:
    """Run `code` (its own asserts) in a new interpreter, where no module is imported yet."""
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert run.returncode == 0, run.stderr[-2000:]


def test_step_modules_import_no_prefect_until_a_task_is_needed():
    code = ("import sys\n"
            "import nestcraft.flows.unfold\n"
            "from nestcraft.tasks.print.pdf import print_pdf\n"
            "import nestcraft.tasks.cut.level_cut, nestcraft.tasks.viewpoint.entropy\n"
            "assert 'prefect' not in sys.modules, 'imported'\n"
            "from prefect import Task\n"
            "assert isinstance(print_pdf.task, Task) and print_pdf.task.name == 'pdf'\n"
            "assert print_pdf.with_options(task_run_name='pdf[x]').task_run_name == 'pdf[x]'\n")
    _in_a_fresh_process(code)


def test_steps_pickle_by_name():
    import pickle

    assert pickle.loads(pickle.dumps(print_pdf)) is print_pdf


def test_import_names_are_parsed_once_per_source_and_kept_on_disk(monkeypatch, fresh_code_caches):
    """The cache of import names gives the code versions the AST gives; an entry counts only for the source
    it was parsed from."""
    first = code_version(print_pdf.raw, "1")
    entries = json.loads(fresh_code_caches.read_text())
    assert set(entries) == set(_nestcraft_imports("nestcraft.tasks.print.pdf"))
    pdf = dict(entries["nestcraft.tasks.print.pdf"])
    assert "nestcraft.store" in pdf["names"] and len(pdf["sha256"]) == 64

    def no_parse(*args, **kwargs):
        raise AssertionError("parsed although the cache knew the source")

    monkeypatch.setattr(caching, "_NAMES", {})
    caching._nestcraft_imports.cache_clear()
    with monkeypatch.context() as m:
        m.setattr(caching.ast, "parse", no_parse)
        assert code_version(print_pdf.raw, "1") == first  # from the file alone

    entries["nestcraft.tasks.print.pdf"]["names"] = []  # an entry of another version of pdf.py ...
    entries["nestcraft.tasks.print.pdf"]["sha256"] = "0" * 64
    fresh_code_caches.write_text(json.dumps(entries))
    monkeypatch.setattr(caching, "_NAMES", {})
    caching._nestcraft_imports.cache_clear()
    assert code_version(print_pdf.raw, "1") == first  # ... is not used for this one
    assert json.loads(fresh_code_caches.read_text())["nestcraft.tasks.print.pdf"] == pdf
    fresh_code_caches.write_text("{torn")
    monkeypatch.setattr(caching, "_NAMES", {})
    caching._nestcraft_imports.cache_clear()
    assert code_version(print_pdf.raw, "1") == first


def test_import_names_follow_the_ast():
    source = ("import nestcraft.store\nfrom nestcraft.geometry import topology, weld\nfrom . import sibling\n"
              "def f():\n    from nestcraft.tolerances import Tolerances\n    import numpy as np\n")
    assert caching.import_names(source) == ["nestcraft.store", "nestcraft.geometry", "nestcraft.geometry.topology",
                                            "nestcraft.geometry.weld", "nestcraft.tolerances",
                                            "nestcraft.tolerances.Tolerances", "numpy"]


def test_finding_a_steps_modules_imports_none_of_them():
    """A code version reads sources and finds specs, but imports nothing (before, checking `from a.b import c`
    imported `a.b`: the load step's key imported the volume reader and nibabel)."""
    code = ("import sys\n"
            "from nestcraft import caching\n"
            "before = set(sys.modules)\n"
            "for root in ('nestcraft.tasks.input.load', 'nestcraft.tasks.cut.level_cut',"
            " 'nestcraft.tasks.print.pdf'):\n"
            "    assert len(caching._nestcraft_imports(root)) > 5\n"
            "assert set(sys.modules) == before, sorted(set(sys.modules) - before)\n")
    _in_a_fresh_process(code)


def test_specs_are_found_as_importlib_finds_them():
    import importlib.util

    for name in ("nestcraft.store", "nestcraft.tasks.input.volume", "nestcraft.tasks.cut", "nestcraft.geometry",
                 "nestcraft.tasks.print.pdf", "numpy.linalg", "nestcraft.no_such_module"):
        expected = importlib.util.find_spec(name)
        found = caching._find_spec(name)
        assert (found and found.origin) == (expected and expected.origin), name
    assert caching._find_spec("nestcraft.store.Store") is None  # a name in a module, not a module
    assert caching._find_spec("nestcraft.tasks.input.volume.read_volume") is None
