"""Time layout, check_net, write_pdf and write_svgs on hand-made nets (a 1,448-face box and 24 small pieces).

Run: `nice .venv/bin/python bench/bench_print.py [out_dir]`
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nestcraft.netcheck import check_net  # noqa: E402
from nestcraft.tasks.print.layout import layout, max_fitting_size  # noqa: E402
from nestcraft.tasks.print.pdf import write_pdf  # noqa: E402
from nestcraft.tasks.print.svg import write_svgs  # noqa: E402
from tests.test_netcheck import box_net, tetra_net  # noqa: E402


def _timed(label: str, fn):
    t = time.perf_counter()
    out = fn()
    sys.stdout.write(f"{label}: {time.perf_counter() - t:.2f} s\n")
    return out


def main(out_dir: Path) -> None:
    big = [box_net((100.0, 110.0, 120.0), (10, 11, 12), "big/box")]
    many = [box_net((20.0 + 3 * k, 30.0, 15.0 + k), (1, 2, 1), f"box{k}") for k in range(12)]
    many += [tetra_net(25.0 + 4 * k, f"tet{k}") for k in range(12)]
    for name, pieces, extent in (("big", big, 120.0), ("many", many, 100.0)):
        size = _timed(f"{name}: max_fitting_size", lambda p=pieces, e=extent: max_fitting_size(p, "A4", e))
        for s in (size, 0.6 * size):
            stem = out_dir / f"{name}-{s:.0f}"
            net = _timed(f"{name}: layout at {s:.1f} mm", lambda p=pieces, e=extent, s=s: layout(p, "A4", s, e))
            problems = _timed(f"{name}: check_net", lambda n=net: check_net(n))
            info = _timed(f"{name}: write_pdf", lambda n=net, f=stem, t=name: write_pdf(n, f.with_suffix(".pdf"), t))
            _timed(f"{name}: write_svgs", lambda n=net, f=stem: write_svgs(n, f))
            faces = sum(len(p.faces_3d) for p in pieces)
            sys.stdout.write(f"  {faces} faces, {len(pieces)} pieces, {len(net.pages)} sheets, {info.pages} pages, "
                             f"{stem.with_suffix('.pdf').stat().st_size / 1e3:.0f} kB, "
                             f"violations {len(problems)}\n")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="nestcraft-bench-")))
