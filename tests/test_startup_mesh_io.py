"""The plain-file readers (`geometry.mesh_io`) give trimesh's very arrays, leave everything else to trimesh, and
let a plain mesh be loaded and oriented without importing trimesh."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from nestcraft.geometry.mesh_io import read_plain_mesh
from nestcraft.tasks.input.load import _needs_no_orienting, _orient_outward, prepare_surface, read_mesh

from .conftest import TAKAHASHI, icosphere

SOME = [p for p in TAKAHASHI if p.stem in ("octa-008", "bunny-128", "knot-480", "mannequin-1376", "star-024")]


def _trimesh_arrays(path: Path) -> tuple[np.ndarray, np.ndarray]:
    loaded = trimesh.load(path, force="mesh", process=False)
    return np.asarray(loaded.vertices, np.float64), np.asarray(loaded.faces, np.int64).reshape(-1, 3)


def _assert_same(path: Path) -> None:
    plain = read_plain_mesh(path, path.suffix)
    assert plain is not None, f"{path.name} was not read as a plain file"
    expected = _trimesh_arrays(path)
    for got, want in zip(plain, expected, strict=True):
        assert got.dtype == want.dtype and got.shape == want.shape
        assert np.array_equal(got, want)
        assert got.tobytes() == want.tobytes()  # the same bits (-0.0 and all)


@pytest.mark.parametrize("path", TAKAHASHI, ids=lambda p: p.stem)
def test_every_benchmark_off_reads_as_trimesh_does(path):
    _assert_same(path)


def _exports(tmp_path: Path, name: str, vertices: np.ndarray, faces: np.ndarray) -> list[Path]:
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    paths = []
    for suffix, kw in ((".ply", {}), (".ply", {"encoding": "ascii"}), (".stl", {}), (".off", {})):
        path = tmp_path / f"{name}-{len(paths)}{suffix}"
        mesh.export(path, **kw)
        paths.append(path)
    normals = tmp_path / f"{name}-normals.ply"  # extra vertex properties (nx, ny, nz) are skipped over
    mesh.export(normals, include_attributes=True, vertex_normal=True)
    return paths + [normals]


@pytest.mark.parametrize("path", SOME, ids=lambda p: p.stem)
def test_exported_formats_read_as_trimesh_does(tmp_path, path):
    v, f = _trimesh_arrays(path)
    for exported in _exports(tmp_path, path.stem, v * 37.123, f):
        _assert_same(exported)


def test_hand_written_ply_variants(tmp_path):
    v, f = icosphere(1, radius=3.3)
    header = ("ply\nformat {fmt} 1.0\ncomment made by hand\nelement vertex {nv}\nproperty double x\n"
              "property float quality\nproperty double y\nproperty double z\nelement face {nf}\n"
              "property list uchar uint vertex_index\nend_header\n")
    rows = np.column_stack([v[:, 0], np.arange(len(v)) * 0.1, v[:, 1], v[:, 2]])
    text = (header.format(fmt="ascii", nv=len(v), nf=len(f))
            + "".join(f"{float(a)!r} {q:.3f} {float(b)!r} {float(c)!r}\n" for a, q, b, c in rows)
            + "".join(f"3 {a} {b} {c}\n" for a, b, c in f))
    (tmp_path / "a.ply").write_text(text)
    _assert_same(tmp_path / "a.ply")
    vdt = np.dtype([("x", "<f8"), ("quality", "<f4"), ("y", "<f8"), ("z", "<f8")])
    vb = np.zeros(len(v), vdt)
    vb["x"], vb["quality"], vb["y"], vb["z"] = v[:, 0], 1.5, v[:, 1], v[:, 2]
    fb = np.zeros(len(f), np.dtype([("n", "u1"), ("i", "<u4", (3,))]))
    fb["n"], fb["i"] = 3, f
    (tmp_path / "b.ply").write_bytes(header.format(fmt="binary_little_endian", nv=len(v), nf=len(f)).encode()
                                     + vb.tobytes() + fb.tobytes())
    _assert_same(tmp_path / "b.ply")


def test_other_files_are_left_to_trimesh(tmp_path):
    v, f = icosphere(1)
    mesh = trimesh.Trimesh(v, f, process=False)
    off = mesh.export(file_type="off")
    cases = {
        "comment.off": "# a comment\n" + off,
        "quad.off": "OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n",
        "colour.off": "C" + off,
        "bad-index.off": "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n",
        "ascii.stl": mesh.export(file_type="stl_ascii"),
        "sphere.obj": mesh.export(file_type="obj"),
    }
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
    binary = mesh.export(file_type="ply")
    (tmp_path / "big.ply").write_bytes(binary.replace(b"binary_little_endian", b"binary_big_endian"))
    (tmp_path / "short.ply").write_bytes(binary[:-7])
    (tmp_path / "short.stl").write_bytes(mesh.export(file_type="stl")[:-20])
    ascii_ply = mesh.export(file_type="ply", encoding="ascii").decode()
    head, body = ascii_ply.split("end_header\n")
    rows = body.splitlines()
    uv = head.replace("property float z\n", "property float z\nproperty float s\nproperty float t\n") + \
        "end_header\n" + "\n".join(r + " 0.25 0.5" for r in rows[: len(v)]) + "\n" + "\n".join(rows[len(v):])
    (tmp_path / "uv.ply").write_text(uv)  # texture coordinates: trimesh re-indexes the vertices by them
    assert len(trimesh.load(tmp_path / "uv.ply", process=False).vertices) > 0
    for path in sorted(tmp_path.iterdir()):
        assert read_plain_mesh(path, path.suffix) is None, path.name
    vertices, faces = read_mesh(tmp_path / "quad.off")  # trimesh still reads what the plain readers do not
    assert faces.shape == (2, 3) and vertices.shape == (4, 3)


def _flip_one(faces: np.ndarray) -> np.ndarray:
    out = faces.copy()
    out[0] = out[0, ::-1]
    return out


@pytest.mark.parametrize("path", SOME, ids=lambda p: p.stem)
def test_orienting_check_agrees_with_trimesh(path):
    v, f = _trimesh_arrays(path)
    for faces, expect_plain in ((f, True), (f[:, ::-1], False), (_flip_one(f), False), (f[1:], True),
                                (_flip_one(f)[1:], None)):
        mesh = trimesh.Trimesh(v, faces, process=False)
        unchanged = mesh.is_winding_consistent and not (mesh.is_watertight and mesh.volume < 0)
        plain = _needs_no_orienting(v, faces)
        assert not plain or unchanged  # it never skips a repair trimesh would make
        if expect_plain is not None:
            assert plain == expect_plain
        repairs: list[str] = []
        out_v, out_f = _orient_outward(v, faces, repairs)
        assert np.array_equal(out_v, v) and (np.array_equal(out_f, faces) == (not repairs))


def test_inward_mesh_is_still_flipped_by_trimesh():
    v, f = icosphere(1)
    surface = prepare_surface(v, f[:, ::-1], "inward")
    assert "flipped faces outward" in surface.repairs and surface.report.volume > 0


def test_plain_mesh_loads_without_trimesh():
    code = ("import sys\nfrom nestcraft.tasks.input.load import prepare_surface, read_mesh\n"
            f"s = prepare_surface(*read_mesh({str(SOME[0])!r}), 'x')\n"
            "assert s.report.closed_manifold, s.report\n"
            "print(sorted(m for m in ('trimesh', 'xarray') if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
