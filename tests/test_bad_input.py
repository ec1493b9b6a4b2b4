"""Bad input never slips through: a table of more than 40 kinds of bad files, meshes, volumes, catalog entries and
command-line options, each run through the real `nestcraft` command. Every row must exit with code 2 and print
exactly one line on stderr naming the file or field and the problem, with no traceback and no library noise
(numpy warnings, nanobind leak reports, Prefect shutdown messages), and leave the artifact store as it was.

The fast rows share one subprocess (this file run as a script: the CLI invoked per row in-process, so the
subprocess's own stderr, which collects C-level noise at exit, must stay empty); a few rows also run as separate
`nestcraft` processes. Rows that need a build flow (the voxels are read inside it) are marked slow.

`python tests/test_bad_input.py ROOT fast|flow` prints the outcome of every row as JSON (the driver).
"""

from __future__ import annotations

import gzip
import hashlib
import json
import os
import re
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
NESTCRAFT = REPO / ".venv" / "bin" / "nestcraft"

GOOD_ENTRY = """name: demo
title: Demo
provenance: synthetic
licence: CC0
procedural: true
options: {faces: 120, size_mm: 150}
structures:
  - {name: outer, source: {procedural: ellipsoid, radii_mm: [40, 30, 30]}, colour: "#aabbcc"}
  - {name: inner, source: {procedural: ellipsoid, radii_mm: [10, 10, 10]}, group: core}
"""


@dataclass(frozen=True)
class Row:
    """One kind of bad input: `make(root)` writes its files under `root` and returns the CLI arguments;
    the one stderr line must contain every word of `words`."""

    id: str
    make: Callable[[Path], list[str]]
    words: tuple[str, ...]
    flow: bool = False  # needs a build flow (Prefect): a slow row


# -- fixtures written by the rows ------------------------------------------------------------------------------


def _ico():
    import trimesh

    m = trimesh.creation.icosahedron()
    return m.vertices * 50.0, m.faces


def _mesh_file(root: Path, name: str, vertices=None, faces=None, **kw) -> Path:
    import trimesh

    v, f = _ico() if vertices is None else (vertices, faces)
    path = root / name
    path.parent.mkdir(parents=True, exist_ok=True)  # a name with a slash, as `[red]x[/red].stl`
    trimesh.Trimesh(v, f, process=False).export(path, **kw)
    return path


def _bytes_file(root: Path, name: str, data: bytes) -> Path:
    path = root / name
    path.write_bytes(data)
    return path


def _half(path: Path) -> Path:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def _unfold(path: Path, *extra: str) -> list[str]:
    return ["unfold", str(path), "-o", str(path.parent / "out.pdf"), *extra]


def _entry(root: Path, text: str | bytes, name: str = "demo.yaml") -> list[str]:
    folder = root / "catalog"
    folder.mkdir()
    path = folder / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return ["catalog", "validate", str(folder)]


def _build(root: Path, text: str, *extra: str) -> list[str]:
    _entry(root, text)
    return ["build", str(root / "catalog" / "demo.yaml"), "--out", str(root / "out"), "-j", "1", *extra]


def _volume_entry(root: Path, volume: str, selection: str = "labels: [1]") -> str:
    return (GOOD_ENTRY.replace("procedural: true\n", "")
            .replace("{procedural: ellipsoid, radii_mm: [40, 30, 30]}", f"{{volume: {volume}, {selection}}}")
            .replace("  - {name: inner, source: {procedural: ellipsoid, radii_mm: [10, 10, 10]}, group: core}\n", ""))


def _nifti(root: Path, name: str, data, affine=None) -> None:
    import nibabel as nib
    import numpy as np

    nib.save(nib.Nifti1Image(data, np.eye(4) if affine is None else affine), root / "catalog" / name)


def _absurd_nifti(root: Path, name: str, n: int) -> None:
    """A tiny .nii.gz whose header declares n^3 uint8 voxels (only a few bytes of them follow)."""
    import nibabel as nib
    import numpy as np

    header = nib.Nifti1Header()
    header.set_data_shape((n, n, n))
    header.set_data_dtype(np.uint8)
    header.set_qform(np.eye(4), code=1)
    header["vox_offset"] = 352
    raw = header.binaryblock + b"\0" * 4 + bytes(4096)
    (root / "catalog" / name).write_bytes(gzip.compress(raw))


def _row_volume_absurd(n: int) -> Callable[[Path], list[str]]:
    def make(root: Path) -> list[str]:
        args = _build(root, _volume_entry(root, "big.nii.gz"))
        _absurd_nifti(root, "big.nii.gz", n)
        return args
    return make


def _row_nan_voxels(root: Path) -> list[str]:
    import numpy as np

    args = _build(root, _volume_entry(root, "nan.nii.gz", "above: 0.5"))
    data = np.zeros((24, 24, 24), np.float32)
    data[6:18, 6:18, 6:18] = 1.0
    data[3, 4, 5] = np.nan
    _nifti(root, "nan.nii.gz", data)
    return args


def _one_label_volume(root: Path, args: list[str]) -> list[str]:
    """`args`, with the entry's `labels.nii.gz` written: a cube of label 1 (no label 7)."""
    import numpy as np

    data = np.zeros((24, 24, 24), np.uint8)
    data[6:18, 6:18, 6:18] = 1
    _nifti(root, "labels.nii.gz", data)
    return args


def _row_empty_selection(root: Path) -> list[str]:
    return _one_label_volume(root, _build(root, _volume_entry(root, "labels.nii.gz", "labels: [7]")))


def _row_missing_label(root: Path) -> list[str]:
    return _one_label_volume(root, _entry(root, _volume_entry(root, "labels.nii.gz", "labels: [1, 7]")))


def _row_tiny_voxel(root: Path) -> list[str]:
    args = _build(root, _mesh_entry("ico.stl", ", grow_mm: 1, voxel_mm: 0.0001"))
    _mesh_file(root / "catalog", "ico.stl")
    return args


def _row_volume_file(data: bytes) -> Callable[[Path], list[str]]:
    def make(root: Path) -> list[str]:
        args = _build(root, _volume_entry(root, "v.nii.gz"))
        (root / "catalog" / "v.nii.gz").write_bytes(data)
        return args
    return make


def _non_manifold(root: Path) -> list[str]:
    import numpy as np

    v, f = _ico()
    fin = np.vstack([v, [[0.0, 0.0, 200.0]]])
    a, b = f[0][:2]
    faces = np.vstack([f, [[a, b, len(v)]], [[b, a, len(v)]]])  # a fin on an edge: three faces share it
    return _unfold(_mesh_file(root, "fin.ply", fin, faces))


def _open(root: Path) -> list[str]:
    v, f = _ico()
    return _unfold(_mesh_file(root, "open.ply", v, f[6:]))  # six faces gone: a large hole


def _self_intersecting(root: Path) -> list[str]:
    import numpy as np

    v, f = _ico()
    both_v, both_f = np.vstack([v, v + [30.0, 0.0, 0.0]]), np.vstack([f, f + len(v)])  # two overlapping shells
    path = _mesh_file(root, "two.ply", both_v, both_f)
    return ["approximate", str(path), "-o", str(root / "out.ply")]


def _collinear(root: Path) -> list[str]:
    import numpy as np

    v = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]])
    f = np.array([[0, 1, 2], [1, 2, 3], [0, 2, 3], [0, 1, 3]])
    return _unfold(_bytes_file(root, "line.off", b"OFF\n4 4 0\n" + "".join(f"{a} {b} {c}\n" for a, b, c in v).encode()
                               + "".join(f"3 {a} {b} {c}\n" for a, b, c in f).encode()))


def _nan_coordinates(root: Path) -> list[str]:
    text = "v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n"
    return _unfold(_bytes_file(root, "nan.obj", text.encode()))


def _off_more_faces(root: Path) -> list[str]:
    path = _mesh_file(root, "short.off")
    lines = path.read_text().splitlines()
    lines[1] = "12 30 0"
    path.write_text("\n".join(lines) + "\n")
    return _unfold(path)


def _markup_name(root: Path) -> list[str]:
    return _unfold(_half(_mesh_file(root, "[red]x[/red].stl")))


def _deep_block(root: Path) -> list[str]:
    inner = "".join("  " * (i + 1) + "inside:\n" for i in range(40))
    return _entry(root, GOOD_ENTRY + "extra:\n" + inner + "  " * 41 + "labels: [1]\n")


def _aliases(root: Path) -> list[str]:
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 8)]
    return _entry(root, GOOD_ENTRY + "\n".join(lines) + "\n")


def _textures(root: Path) -> list[str]:
    text = GOOD_ENTRY + "".join(
        f"  - {{name: t{k}, source: {{procedural: ellipsoid, radii_mm: [5, 5, 5]}}, group: core, role: texture, "
        f"ink: {'CMYC'[k]}}}\n" for k in range(4))
    return _entry(root, text)


def _many_structures(root: Path) -> list[str]:
    rows = "".join(f"  - {{name: s{k}, source: {{procedural: ellipsoid, radii_mm: [5, 5, 5]}}, group: core}}\n"
                   for k in range(4000))
    return _entry(root, GOOD_ENTRY + rows + "  - {name: s17, source: {procedural: ellipsoid, radii_mm: [5, 5, 5]}}\n")


def _mesh_entry(spec: str, options: str = "") -> str:
    """The entry with one structure, read from the mesh `spec` (plus source `options`)."""
    return (GOOD_ENTRY.replace("procedural: true\n", "")
            .replace("{procedural: ellipsoid, radii_mm: [40, 30, 30]}", f"{{mesh: {spec}{options}}}")
            .replace("  - {name: inner, source: {procedural: ellipsoid, radii_mm: [10, 10, 10]}, group: core}\n", ""))


def _missing_source(root: Path) -> list[str]:
    return _entry(root, _mesh_entry("nowhere.stl"))


def _folder_source(root: Path) -> list[str]:
    args = _entry(root, _mesh_entry("sub.stl"))
    (root / "catalog" / "sub.stl").mkdir()
    return args


def _entry_folder(root: Path) -> list[str]:
    (root / "catalog" / "demo.yaml").mkdir(parents=True)
    return ["catalog", "validate", str(root / "catalog")]


def _store_missing(command: str) -> Callable[[Path], list[str]]:
    return lambda root: ["store", command, "--store", str(root / "no-store.zarr")]


def _sub(old: str, new: str) -> str:
    assert old in GOOD_ENTRY
    return GOOD_ENTRY.replace(old, new)


ROWS: list[Row] = [
    # files
    Row("missing file", lambda r: _unfold(r / "nowhere.stl"), ("nowhere.stl", "file not found")),
    Row("directory as mesh", lambda r: _unfold(_mkdir(r / "adir.stl")), ("adir.stl", "folder")),
    Row("directory as mesh (inspect)", lambda r: ["inspect", str(_mkdir(r / "adir.stl"))], ("adir.stl", "folder")),
    Row("empty file", lambda r: _unfold(_bytes_file(r, "empty.stl", b"")), ("empty.stl", "empty")),
    Row("PNG named .stl", lambda r: _unfold(_bytes_file(r, "photo.stl", b"\x89PNG\r\n\x1a\n" + bytes(300))),
        ("photo.stl", "named .stl but the file is a PNG image")),
    Row("unsupported suffix", lambda r: _unfold(_bytes_file(r, "m.xyz", b"1 2 3\n")), ("m.xyz", "unsupported")),
    Row("truncated binary STL", lambda r: _unfold(_half(_mesh_file(r, "half.stl"))), ("half.stl", "truncated STL")),
    Row("garbage STL", lambda r: _unfold(_bytes_file(r, "garbage.stl", bytes(range(256)) * 8)),
        ("garbage.stl", "truncated STL")),
    Row("truncated ASCII STL", lambda r: _unfold(_half(_mesh_file(r, "half-ascii.stl", file_type="stl_ascii"))),
        ("half-ascii.stl", "no faces")),
    Row("truncated OBJ", lambda r: _unfold(_bytes_file(r, "half.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")),
        ("half.obj",)),
    Row("garbage OBJ", lambda r: _unfold(_bytes_file(r, "garbage.obj", bytes(range(256)) * 8)),
        ("garbage.obj", "no faces")),
    Row("truncated PLY", lambda r: _unfold(_half(_mesh_file(r, "half.ply"))), ("half.ply", "unreadable PLY")),
    Row("garbage PLY", lambda r: _unfold(_bytes_file(r, "garbage.ply", bytes(range(256)) * 8)),
        ("garbage.ply", "unreadable PLY")),
    Row("truncated OFF", lambda r: _unfold(_half(_mesh_file(r, "half.off"))), ("half.off", "OFF header announces")),
    Row("OFF header announces more faces", _off_more_faces, ("short.off", "announces 12 vertices and 30 faces")),
    Row("non-manifold mesh", _non_manifold, ("fin.ply", "non-manifold")),
    Row("open mesh", _open, ("open.ply", "holes")),
    Row("self-intersecting mesh to approximate", _self_intersecting, ("two.ply", "intersect")),
    Row("collinear mesh", _collinear, ("line.off", "degenerate")),
    Row("NaN coordinates", _nan_coordinates, ("nan.obj", "NaN")),
    Row("rich markup in the file name", _markup_name, ("[red]x[/red].stl", "truncated STL")),
    # volumes
    Row("NIfTI header 1000^3", _row_volume_absurd(1000), ("big.nii.gz", "1000 x 1000 x 1000", "GB")),
    Row("NIfTI header 2000^3", _row_volume_absurd(2000), ("big.nii.gz", "2000 x 2000 x 2000", "GB")),
    Row("empty volume file", _row_volume_file(b""), ("v.nii.gz", "empty")),
    Row("volume not NIfTI", _row_volume_file(b"not a nifti file at all" * 20), ("v.nii.gz", "NIfTI")),
    Row("NaN voxels", _row_nan_voxels, ("nan.nii.gz", "NaN"), flow=True),
    Row("empty selection", _row_empty_selection, ("labels.nii.gz", "no voxel matches"), flow=True),
    Row("label not in its volume (validate)", _row_missing_label,
        ("structures.outer.source.labels", "labels.nii.gz", "label(s) 7 are not in the volume")),
    Row("voxel_mm too small for memory", _row_tiny_voxel, ("ico.stl", "voxel_mm 0.0001", "GB"), flow=True),
    Row("intersecting structures", lambda r: _build(r, _sub("{procedural: ellipsoid, radii_mm: [10, 10, 10]}",
                                                             "{procedural: ellipsoid, radii_mm: [20, 20, 20], "
                                                             "centre_mm: [35, 0, 0]}")),
        ("'core'", "'outer'", "outside"), flow=True),  # manifold3d booleans ran: no nanobind leak report may follow
    Row("structure outside every other", lambda r: _build(r, _sub("{procedural: ellipsoid, radii_mm: [10, 10, 10]}",
                                                                   "{procedural: ellipsoid, radii_mm: [10, 10, 10], "
                                                                   "centre_mm: [200, 0, 0]}")),
        ("demo.yaml", "'outer', 'core'", "2 outermost groups"), flow=True),  # two roots: no tree to cut
    # catalog entries
    Row("entry not UTF-8", lambda r: _entry(r, GOOD_ENTRY.encode().replace(b"Demo", b"D\xe9mo")),
        ("demo.yaml", "not UTF-8")),
    Row("entry is a folder", _entry_folder, ("demo.yaml", "folder")),
    Row("empty entry", lambda r: _entry(r, ""), ("demo.yaml", "mapping")),
    Row("deeply nested flow YAML", lambda r: _entry(r, GOOD_ENTRY + "x: " + "[" * 5000 + "]" * 5000 + "\n"),
        ("demo.yaml", "not valid YAML")),
    Row("deeply nested block YAML", _deep_block, ("demo.yaml", "nested deeper")),
    Row("YAML alias bomb", _aliases, ("demo.yaml", "aliases")),
    Row("duplicate keys", lambda r: _entry(r, GOOD_ENTRY + "title: Again\n"), ("demo.yaml", "duplicate key 'title'")),
    Row("name differs from file name", lambda r: _entry(r, _sub("name: demo", "name: other")),
        ("demo.yaml", "'other'", "file name")),
    Row("grow_mm .nan", lambda r: _entry(r, _sub("{procedural: ellipsoid, radii_mm: [10, 10, 10]}",
                                                 "{mesh: x.stl, grow_mm: .nan}")),
        ("demo.yaml", "structures[1].source.grow_mm", "finite")),
    Row("size_mm .inf", lambda r: _entry(r, _sub("size_mm: 150", "size_mm: .inf")), ("demo.yaml", "size_mm", "finite")),
    Row("negative size", lambda r: _entry(r, _sub("size_mm: 150", "size_mm: -5")),
        ("demo.yaml", "options.size_mm", "greater than 0")),
    Row("unknown field", lambda r: _entry(r, GOOD_ENTRY + "colour: red\n"), ("demo.yaml", "colour: unknown field")),
    Row("bad colour", lambda r: _entry(r, _sub('"#aabbcc"', "blue")), ("demo.yaml", "structures[0].colour")),
    Row("more than 3 textures", _textures, ("demo.yaml", "4 textures", "at most 3")),
    Row("huge YAML", lambda r: _entry(r, GOOD_ENTRY + "# " + "x" * 2_000_000 + "\n"),
        ("demo.yaml", "at most 1,000,000")),
    Row("100 KB title", lambda r: _entry(r, _sub("title: Demo", "title: " + "W" * 100_000)),
        ("demo.yaml", "title", "at most 2000")),
    Row("4,000 structures, one repeated", _many_structures, ("demo.yaml", "repeated: s17")),
    Row("deb: source escaping its package", lambda r: _entry(r, _mesh_entry('"deb:mricron-data/../../etc/passwd"')),
        ("structures.outer.source.mesh", "'..'")),
    Row("relative source escaping the catalog", lambda r: _entry(r, _mesh_entry("../outside.stl")),
        ("structures.outer.source.mesh", "escapes")),
    Row("missing source file", _missing_source, ("nowhere.stl", "file not found")),
    Row("source is a folder", _folder_source, ("sub.stl", "folder")),
    Row("missing required field", lambda r: _entry(r, _sub("licence: CC0\n", "")), ("demo.yaml", "licence")),
    Row("unknown paper in the entry", lambda r: _entry(r, _sub("size_mm: 150", "size_mm: 150, paper: B5")),
        ("demo.yaml", "options.paper", "'B5'")),
    Row("margin wider than the paper", lambda r: _entry(r, _sub("size_mm: 150", "size_mm: 150, margin_mm: 120")),
        ("demo.yaml", "margin_mm", "leaves no room")),
    Row("face budget above the limit in the entry", lambda r: _entry(r, _sub("faces: 120", "faces: 1000000000")),
        ("demo.yaml", "options.faces", "10000")),
    Row("bad entry given to build", lambda r: _build(r, _sub("size_mm: 150", "size_mm: -5")),
        ("demo.yaml", "options.size_mm")),
    # command-line options
    Row("--faces abc", lambda r: _unfold(_mesh_file(r, "ico.stl"), "--faces", "abc"), ("--faces", "'abc'")),
    Row("--faces 3", lambda r: _unfold(_mesh_file(r, "ico.stl"), "--faces", "3"), ("ico.stl", "below 4")),
    Row("--faces 1000000000", lambda r: _unfold(_mesh_file(r, "ico.stl"), "--faces", "1000000000"),
        ("ico.stl", "face budget 1000000000", "10,000")),
    Row("--size-mm -1", lambda r: _unfold(_mesh_file(r, "ico.stl"), "--size-mm", "-1"), ("--size-mm", "> 0", "-1")),
    Row("--size-mm inf", lambda r: _unfold(_mesh_file(r, "ico.stl"), "--size-mm", "inf"), ("--size-mm", "inf")),
    Row("approximate --size-mm nan", lambda r: ["approximate", str(_mesh_file(r, "ico.stl")), "-o",
                                                 str(r / "o.ply"), "--size-mm", "nan"], ("--size-mm", "nan")),
    Row("--margin-mm 0", lambda r: _unfold(_mesh_file(r, "ico.stl"), "--margin-mm", "0"), ("--margin-mm", "> 0")),
    Row("unknown paper", lambda r: _unfold(_mesh_file(r, "ico.stl"), "--paper", "B5"), ("--paper", "'B5'")),
    Row("build --paper unknown", lambda r: _build(r, GOOD_ENTRY, "--paper", "Foolscap"), ("--paper", "'Foolscap'")),
    Row("build --margin-mm too wide", lambda r: _build(r, GOOD_ENTRY, "--paper", "A4", "--margin-mm", "150"),
        ("demo.yaml", "margin_mm", "leaves no room")),
    Row("missing argument", lambda r: ["unfold"], ("Missing argument",)),
    Row("store ls without a store", _store_missing("ls"), ("no-store.zarr", "store not found")),
    Row("store verify without a store", _store_missing("verify"), ("no-store.zarr", "store not found")),
]


def _mkdir(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    return path


def tree_digest(folder: Path) -> str:
    """Hash of every file's path and bytes under `folder` (mtimes ignored), but for Prefect's result records in
    `_results/` (a failed step records its exception there; it is never served as a cached result)."""
    h = hashlib.sha256()
    for p in sorted(folder.rglob("*")):
        if p.is_file() and "_results" not in p.relative_to(folder).parts:
            h.update(str(p.relative_to(folder)).encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


def _seed_store(url: Path) -> None:
    """A store holding one artifact, so that 'unchanged' means something."""
    import numpy as np

    from nestcraft.store import Store

    v, f = _ico()
    Store(str(url)).put_mesh("surface", np.asarray(v, float), np.asarray(f, np.int64))


def run_rows(root: Path, kind: str) -> list[dict]:
    """Run every row of `kind` ("fast" or "flow") through the CLI in this process; the outcome of each."""
    from typer.testing import CliRunner

    from nestcraft.cli import app

    store = root / "store.zarr"
    _seed_store(store)
    before = tree_digest(store)
    out = []
    for i, row in enumerate(r for r in ROWS if r.flow == (kind == "flow")):
        folder = root / f"row{i:02d}"
        folder.mkdir()
        args = row.make(folder)
        if args[0] in ("unfold", "build"):
            args += ["--store", str(store)]
        os.chdir(folder)
        t0 = time.perf_counter()
        res = CliRunner().invoke(app, args, env={"NESTCRAFT_STORE": str(store)})
        after = tree_digest(store)
        seconds = round(time.perf_counter() - t0, 2)
        out.append({"id": row.id, "seconds": seconds, "code": res.exit_code, "stderr": res.stderr, "stdout": res.stdout,
                    "store_same": after == before, "exception": repr(res.exception)
                    if res.exception and not isinstance(res.exception, SystemExit) else None})
        before = after
    return out


def _driver_env(root: Path) -> dict:
    env = dict(os.environ, PREFECT_HOME=str(root / "prefect-home"),
               PREFECT_SERVER_ANALYTICS_ENABLED="false", DO_NOT_TRACK="1", PREFECT_LOGGING_LEVEL="WARNING",
               PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS="120", PYTHONPATH=str(REPO))
    env.pop("PREFECT_API_URL", None)
    env.pop("NESTCRAFT_RESULTS", None)  # results go where a user's do: into the store
    return env


def _driven(tmp_path_factory, kind: str) -> tuple[dict[str, dict], str]:
    root = tmp_path_factory.mktemp(f"bad-input-{kind}")
    proc = subprocess.run([sys.executable, str(Path(__file__)), str(root), kind], capture_output=True, text=True,
                          env=_driver_env(root), cwd=root, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = json.loads(proc.stdout.splitlines()[-1])
    return {r["id"]: r for r in rows}, proc.stderr


@pytest.fixture(scope="module")
def fast_outcomes(tmp_path_factory):
    return _driven(tmp_path_factory, "fast")


@pytest.fixture(scope="module")
def flow_outcomes(tmp_path_factory):
    return _driven(tmp_path_factory, "flow")


def check(outcome: dict, row: Row) -> None:
    """Exit 2, one stderr line `error: ...` with the row's words, on stdout at most the progress lines of the steps
    done before the failure, store unchanged."""
    lines = [ln for ln in outcome["stderr"].splitlines() if ln.strip()]
    assert outcome["exception"] is None, outcome
    assert outcome["code"] == 2, outcome
    assert len(lines) == 1 and lines[0].startswith("error: "), outcome["stderr"]
    assert "Traceback" not in outcome["stderr"] + outcome["stdout"]
    for word in row.words:
        assert word in lines[0], (word, lines[0])
    progress = [ln for ln in outcome["stdout"].splitlines() if ln.strip()]  # steps done before the failure
    assert all(re.match(r"\[\d+/\d+\] \w+: \d+ items?, ", ln) for ln in progress), outcome["stdout"]
    assert outcome["store_same"], "the store changed"


def test_the_table_has_at_least_40_kinds():
    assert len(ROWS) >= 40 and len({r.id for r in ROWS}) == len(ROWS)


@pytest.mark.parametrize("row", [r for r in ROWS if not r.flow], ids=lambda r: r.id)
def test_bad_input_gives_one_line_and_exit_2(row, fast_outcomes):
    outcomes, _ = fast_outcomes
    check(outcomes[row.id], row)


def test_the_shared_process_printed_nothing_else(fast_outcomes):
    """C-level noise (nanobind leak reports at exit) and warnings outside the rows would land here."""
    _, stderr = fast_outcomes
    assert stderr.strip() == "", stderr[-2000:]


@pytest.mark.slow
@pytest.mark.parametrize("row", [r for r in ROWS if r.flow], ids=lambda r: r.id)
def test_bad_input_in_a_build_gives_one_line_and_exit_2(row, flow_outcomes):
    outcomes, _ = flow_outcomes
    check(outcomes[row.id], row)


@pytest.mark.slow
def test_the_build_process_printed_nothing_else(flow_outcomes):
    _, stderr = flow_outcomes
    assert stderr.strip() == "", stderr[-2000:]


REAL = ["directory as mesh", "--faces abc", "rich markup in the file name", "duplicate keys",
        "self-intersecting mesh to approximate"]


@pytest.mark.parametrize("row", [r for r in ROWS if r.id in REAL], ids=lambda r: r.id)
def test_the_installed_command_gives_one_line_and_exit_2(row, tmp_path):
    """The same through the `nestcraft` console script, in its own process (exit-time noise included); a new
    store may be opened (its root group written) but holds no artifact."""
    store = tmp_path / "store.zarr"
    args = row.make(tmp_path)
    if args[0] in ("unfold", "build"):
        args += ["--store", str(store)]
    proc = subprocess.run([str(NESTCRAFT), *args], capture_output=True, text=True, cwd=tmp_path,
                          env=_driver_env(tmp_path), timeout=300)
    check({"code": proc.returncode, "stderr": proc.stderr, "stdout": proc.stdout, "exception": None,
           "store_same": not [p for p in store.rglob("*") if p.is_file() and p != store / "zarr.json"
                              and "_results" not in p.relative_to(store).parts]}, row)


if __name__ == "__main__":  # the driver: python tests/test_bad_input.py ROOT fast|flow
    import warnings

    warnings.simplefilter("default")  # any warning a row lets through shows up in its captured stderr
    sys.stdout.write(json.dumps(run_rows(Path(sys.argv[1]), sys.argv[2])) + "\n")
