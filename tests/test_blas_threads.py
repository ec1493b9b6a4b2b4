"""numpy's OpenBLAS runs one thread in a process that imports nestcraft first (the CLI; its workers inherit the
setting), unless the user asks for more: parallel work goes to processes, and a product's result must not
depend on the cores."""

from __future__ import annotations

import glob
import os
import subprocess
import sys

import pytest

# what OpenBLAS reads for its thread count (a Dask nanny sets OMP_NUM_THREADS=1 in its own process's environment)
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")
PROBE = """
import ctypes, glob, os, sys
{first}
import numpy
libs = glob.glob(os.path.join(os.path.dirname(numpy.__path__[0]), "numpy.libs", "*openblas*"))
if not libs:
    print("none")
    sys.exit(0)
print(ctypes.CDLL(libs[0]).scipy_openblas_get_num_threads64_())
"""


def _threads(env: dict, first: str = "import nestcraft") -> str:
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES} | env
    out = subprocess.run([sys.executable, "-c", PROBE.format(first=first)], env=env, capture_output=True, text=True,
                         check=True)
    return out.stdout.strip()


def _numpy_openblas() -> bool:
    import numpy

    return bool(glob.glob(os.path.join(os.path.dirname(numpy.__path__[0]), "numpy.libs", "*openblas*")))


@pytest.mark.skipif(not _numpy_openblas() or (os.cpu_count() or 1) < 2, reason="numpy's bundled OpenBLAS, 2+ cores")
def test_one_blas_thread_unless_asked():
    assert _threads({}, first="") != "1"  # numpy alone uses the cores: the default is ours
    assert _threads({}) == "1"
    assert _threads({"OPENBLAS_NUM_THREADS": "2"}) == "2"  # the user's setting wins

