"""A small `nestcraft unfold` (the direct path) imports only what its steps need: no Prefect, no trimesh (plain
mesh files are read by geometry.mesh_io), no manifold3d (only a flat base needs it), no catalog schema (only
a face budget is checked against it), and `nestcraft --help` imports none of the steps."""

from __future__ import annotations

import ast
import subprocess
import sys

from .conftest import TAKAHASHI

NOT_NEEDED = ("prefect", "trimesh", "manifold3d", "pymeshlab", "pyrender", "nestcraft.catalog")
PROBE = ("import atexit, sys\n"
         "atexit.register(lambda: print('LOADED', sorted(m for m in {names!r} if m in sys.modules)))\n"
         "from nestcraft.cli import app\n"
         "app()\n")


def _loaded(args: list[str], cwd) -> list[str]:
    proc = subprocess.run([sys.executable, "-c", PROBE.format(names=NOT_NEEDED), *args], cwd=cwd,
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("LOADED"))
    return ast.literal_eval(line.removeprefix("LOADED "))  # a printed list of names


def test_direct_unfold_imports_only_what_it_needs(tmp_path):
    mesh = next(p for p in TAKAHASHI if p.stem == "octa-008")
    loaded = _loaded(["unfold", str(mesh), "-o", str(tmp_path / "o.pdf"), "--store", str(tmp_path / "st"),
                      "--no-flow"], tmp_path)
    assert loaded == []
    assert (tmp_path / "o.pdf").read_bytes().startswith(b"%PDF")


def test_help_imports_no_step(tmp_path):
    code = ("import sys\nfrom nestcraft.cli import app\ntry:\n    app(['--help'])\nexcept SystemExit:\n    pass\n"
            "print('LOADED', sorted(m for m in sys.modules if m.startswith(('nestcraft.tasks', 'nestcraft.flows',"
            " 'numpy', 'xarray', 'zarr', 'fpdf'))))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True)
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("LOADED"))
    assert ast.literal_eval(line.removeprefix("LOADED ")) == []
