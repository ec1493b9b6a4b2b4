"""CPU seconds of `convex_parts.slab_parts` on Colin27's stability bodies against a former version of the module
(default: the committed one, `git show REV:tasks/stability/convex_parts.py`), in one run, and whether every part is
bitwise the same.

    .venv/bin/python bench/slab_parts.py STORE [--rev HEAD]
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from profile_steps import GROUPS, _by_name, _cpu, print_scale, say  # noqa: E402

from nestcraft.store import Store  # noqa: E402
from nestcraft.tasks.stability import convex_parts  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent



def _former(rev: str):
    """The module as committed at `rev`, imported under another name."""
    text = subprocess.run(["git", "show", f"{rev}:tasks/stability/convex_parts.py"], cwd=ROOT, check=True,
                          capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp(prefix="slab-former-")) / "former_convex_parts.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("former_convex_parts", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("store")
    ap.add_argument("--rev", default="HEAD")
    args = ap.parse_args()
    former = _former(args.rev)
    store = Store(args.store)
    mm = print_scale(store.get_mesh(r) for r in _by_name(store, "surface").values())
    fitted = _by_name(store, "fitted")
    meshes = {g: store.get_mesh(fitted[g]) for g in GROUPS if g != "head"}
    meshes.update({n: store.get_mesh(r) for n, r in _by_name(store, "piece").items()})
    total = {"former": 0.0, "now": 0.0}
    same = True
    for name, (V, F) in meshes.items():
        V = V * mm
        former._SLAB_CACHE.clear()
        convex_parts._SLAB_CACHE.clear()
        c0 = _cpu()
        old = former.slab_parts(V, F, source=name)
        c1 = _cpu()
        new = convex_parts.slab_parts(V, F, source=name)
        c2 = _cpu()
        equal = len(old) == len(new) and all(np.array_equal(a, b) for a, b in zip(old, new, strict=False))
        same &= equal
        total["former"] += c1 - c0
        total["now"] += c2 - c1
        say(f"{name:28s} parts {len(new):4d}  former cpu_s {c1 - c0:6.2f}  now cpu_s {c2 - c1:6.2f}  "
            f"bitwise equal {equal}")
    say(f"total former cpu_s {total['former']:.2f}  now cpu_s {total['now']:.2f}  all bitwise equal {same}")


if __name__ == "__main__":
    main()
