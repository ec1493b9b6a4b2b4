"""View ranking before/after, in one process: CPU seconds of `rank_views` per Colin27 level, alternating, and
whether the face areas, entropies and ranking are the same bit for bit.

The "before" side is `tasks/viewpoint/entropy.py` of a git revision (`--base REV`, default HEAD) loaded under
another module name; "after" is this checkout. The inputs are the levels' children joined from a built store
(read only), as `rank_level_views` joins them. The sides alternate (which goes first swaps every round), so
both see the same machine load; CPU is user + sys of this process (llvmpipe's threads included), best of the
rounds. Round 0 (a first render context, the shaders) is not measured.

    .venv/bin/python bench/viewpoint_fast.py STORE [--entry catalog/colin27.yaml] [--base REV] [--rounds 5]
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from print_stage import _records  # noqa: E402
from profile_steps import say  # noqa: E402

from nestcraft.catalog import load_entry  # noqa: E402
from nestcraft.geometry.topology import join_meshes  # noqa: E402
from nestcraft.store import Store  # noqa: E402


def base_module(rev: str, name: str = "entropy_base"):
    """`tasks/viewpoint/entropy.py` of revision `rev`, imported as module `name`."""
    text = subprocess.run(["git", "show", f"{rev}:tasks/viewpoint/entropy.py"], cwd=ROOT, check=True,
                          capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp(prefix="viewpoint-base-")) / f"{name}.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def levels(store: Store, entry_path: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per inner level (a group with children), its children's fitted papermeshes joined."""
    tree = _records(store.url, "hierarchy")[0]
    fitted = _records(store.url, "fit")[0]["refs"]
    out = {}
    for g in tree["order"]:
        kids = [c for c in tree["order"] if tree["parents"][c] == g]
        if kids:
            out[g] = join_meshes(map(store.get_mesh, [fitted[c] for c in kids]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store")
    ap.add_argument("--entry", default="catalog/colin27.yaml")
    ap.add_argument("--base", default="HEAD", help="git revision of the 'before' side")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    from nestcraft.tasks.viewpoint import entropy as after

    before = base_module(args.base)
    sides = {"before": before, "after": after}
    n_views = load_entry(args.entry).options.views
    meshes = levels(Store(args.store), args.entry)
    cpu: dict[tuple[str, str], list[float]] = {}
    out: dict[tuple[str, str], tuple] = {}
    for rnd in range(args.rounds + 1):
        order = ("before", "after") if rnd % 2 else ("after", "before")
        for g, (V, F) in meshes.items():
            for side in order:
                m = sides[side]
                c0 = time.process_time()
                ranking = m.rank_views(V, F, n_views)
                seconds = time.process_time() - c0
                if rnd:
                    cpu.setdefault((g, side), []).append(seconds)
                areas = m.face_areas_per_view(V, F, m.fibonacci_sphere(n_views))
                out[(g, side)] = (areas, ranking.directions, ranking.entropy, ranking.centre)
    say(f"{'level':12s} {'faces':>6s} {'before cpu_s':>13s} {'after cpu_s':>12s}  same  (best; every round)")
    for g, (_, F) in meshes.items():
        b, a = cpu[(g, "before")], cpu[(g, "after")]
        same = all(x.dtype == y.dtype and x.tobytes() == y.tobytes()
                   for x, y in zip(out[(g, "before")], out[(g, "after")], strict=True))
        say(f"{g:12s} {len(F):6d} {min(b):13.3f} {min(a):12.3f}  {'yes' if same else 'NO':4s}  "
              f"{' '.join(f'{x:.2f}' for x in b)} | {' '.join(f'{x:.2f}' for x in a)}")


if __name__ == "__main__":
    main()
