"""The print stage's CPU before (a git revision) and after (this checkout), alternating, with the bytes compared.

Per round and side, a fresh process plans the sheets of each net (`sheet_plans`), writes its PDF
(`write_pdf`) and SVG sheets (`write_svgs`), and prints CPU seconds (user + sys) of each and the sha256 of
the PDF bytes, of the SVG bytes and of every placed label (text, centre, angle, size, leader, as `repr`
of the floats). The "before" side loads the print modules of `--base REV` (`git show`, written to a temp
folder) in place of this checkout's; the sides alternate round by round, so load drifts hit both alike.

Nets: saved nets (`NET.json`, e.g. `nestcraft unfold ... --net`), and with `--store` a built store's net
with its texture images and the build's PDF arguments (bench/print_stage.py's `inputs`), as the build's
`print_pdf` and export write them.

    .venv/bin/python bench/print_before_after.py /tmp/m/mannequin.net.json --rounds 2
    .venv/bin/python bench/print_before_after.py --store /tmp/c27copy --orig /tmp/cold0/store.zarr
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from profile_steps import _cpu, say  # noqa: E402  (imports no print module: the base ones load first)

MODULES = ("obstacles", "labels", "free_space", "codes", "sheet", "textures", "guide", "pdf", "svg")




def export_base(rev: str, folder: Path, modules: tuple[str, ...] = MODULES) -> None:
    """The print modules of `rev` into `folder` (a module missing at `rev` is left out)."""
    for mod in modules:
        r = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:tasks/print/{mod}.py"], capture_output=True,
                           text=True, check=False)
        if r.returncode == 0:
            (folder / f"{mod}.py").write_text(r.stdout)


def use_base(folder: Path, modules: tuple[str, ...] = MODULES) -> None:
    """Load the print modules in `folder` under their package names (dependencies first), before anything
    imports them."""
    import nestcraft.tasks.print  # noqa: F401  (the package itself is unchanged)

    for mod in modules:
        path = folder / f"{mod}.py"
        if not path.exists():
            continue
        name = f"nestcraft.tasks.print.{mod}"
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)


def label_digest(plans) -> str:
    """sha256 of every placed label of the plans, floats by `repr` (any last-bit change shows)."""
    h = hashlib.sha256()
    for plan in plans:
        for lab in (*plan.numbers, *plan.names):
            h.update(repr((lab.text, lab.x, lab.y, lab.angle_deg, lab.size_pt, lab.bold, lab.leader)).encode())
        h.update(repr((plan.small, plan.unfit)).encode())
    return h.hexdigest()[:16]


def _store_job(store_path: str, orig: str, entry: str) -> tuple:
    """(net, write_pdf keyword arguments, texture images) as the build's print_pdf and export use them."""
    import numpy as np

    sys.path.insert(0, str(ROOT / "bench"))
    from print_stage import _records, inputs

    from nestcraft.net import net_from_dataset
    from nestcraft.store import Store
    from nestcraft.tasks.print.textures import load_images

    store = Store(store_path)
    kw = inputs(store, entry, orig)["pdf"]
    net = net_from_dataset(store.get(_records(store.url, "layout")[0]["ref"]))
    tex = {}
    for rec in _records(store.url, "colour"):
        tex.update(rec["refs"])
    images = load_images(store, tex)
    textures = {}
    for piece in net.pieces:  # as print_pdf turns the entry's colours into face tints
        colour = (kw["colours"] or {}).get(piece.name)
        if colour:
            rgb = np.array([int(colour.lstrip("#")[i:i + 2], 16) for i in (0, 2, 4)], np.float64) / 255.0
            textures[piece.name] = np.tile(0.55 + 0.45 * rgb, (len(piece.faces_3d), 1))
    pdf_kw = dict(textures=textures, images=images, ink_legend=kw["ink_legend"], parents=kw["parents"],
                  guide=kw["guide"])
    return net, kw["title"], pdf_kw, images


def child(args: argparse.Namespace) -> None:
    """One side's run: figures as one JSON line per net."""
    if args.base_dir:
        use_base(Path(args.base_dir))
    from nestcraft.net import Net
    from nestcraft.tasks.print.pdf import write_pdf
    from nestcraft.tasks.print.sheet import sheet_plans
    from nestcraft.tasks.print.svg import write_svgs

    jobs = [(Path(p).name.split(".")[0], lambda p=p: (Net.load(p), Path(p).name.split(".")[0], {}, None))
            for p in args.nets]
    if args.store:
        jobs.append(("store", lambda: _store_job(args.store, args.orig, args.entry)))
    for name, make in jobs:
        net, title, pdf_kw, images = make()
        with tempfile.TemporaryDirectory() as tmp:
            c = _cpu()
            plans = sheet_plans(net)
            plan_s = _cpu() - c
            c = _cpu()
            write_pdf(net, Path(tmp) / "net.pdf", title, **pdf_kw)
            pdf_s = _cpu() - c
            c = _cpu()
            paths = write_svgs(net, Path(tmp) / "svg", images=images)
            svg_s = _cpu() - c
            pdf = hashlib.sha256((Path(tmp) / "net.pdf").read_bytes()).hexdigest()[:16]
            svg = hashlib.sha256(b"".join(p.read_bytes() for p in paths)).hexdigest()[:16]
        print(json.dumps({"net": name, "plans_s": plan_s, "pdf_s": pdf_s, "svg_s": svg_s, "pdf": pdf, "svg": svg,  # noqa: T201
                          "labels": label_digest(plans)}), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("nets", nargs="*")
    ap.add_argument("--store", default="", help="a built store (a copy: nothing is written to it)")
    ap.add_argument("--orig", default="/tmp/cold0/store.zarr", help="the store the build ran on (its cache keys)")
    ap.add_argument("--entry", default="catalog/colin27.yaml")
    ap.add_argument("--base", default="HEAD", help="git revision of the 'before' side")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--base-dir", default="", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args)
        return
    rows: list[tuple[str, int, dict]] = []
    with tempfile.TemporaryDirectory() as base_dir:
        export_base(args.base, Path(base_dir))
        extra = [*args.nets, "--store", args.store, "--orig", args.orig, "--entry", args.entry]
        for k in range(args.rounds):
            sides = ("before", "after") if k % 2 == 0 else ("after", "before")
            for side in sides:
                cmd = [sys.executable, __file__, "--child", *extra]
                if side == "before":
                    cmd += ["--base-dir", base_dir]
                out = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=ROOT,
                                     env={**os.environ, "PYOPENGL_PLATFORM": "egl"})
                for line in out.stdout.splitlines():
                    if line.startswith("{"):
                        rows.append((side, k, json.loads(line)))
                        r = rows[-1][2]
                        say(f"round {k} {side:6s} {r['net']:16s} plans {r['plans_s']:6.2f}  pdf {r['pdf_s']:6.2f}  "
                            f"svg {r['svg_s']:6.2f} CPU s  pdf {r['pdf']}  svg {r['svg']}  labels {r['labels']}")
    for net in dict.fromkeys(r["net"] for _, _, r in rows):
        for field in ("plans_s", "pdf_s", "svg_s"):
            b = [r[field] for s, _, r in rows if s == "before" and r["net"] == net]
            a = [r[field] for s, _, r in rows if s == "after" and r["net"] == net]
            say(f"{net:16s} {field:8s} before {min(b):6.2f} after {min(a):6.2f} CPU s (best of {len(b)})")
        same = {f: len({r[f] for _, _, r in rows if r["net"] == net}) == 1 for f in ("pdf", "svg", "labels")}
        say(f"{net:16s} identical: " + ", ".join(f"{f} {'yes' if v else 'NO'}" for f, v in same.items()))


if __name__ == "__main__":
    main()
