"""Export step: write the build's outputs (papermeshes at print scale, in millimetres) to the output folder.

Plain file writing from store artifacts; not cached, because it is cheap and the output folder is the
user's to delete. Files are written aside and renamed, so an interrupted export leaves no half file.

Every folder written into keeps `.nestcraft-outputs.json`: the name and sha256 of each file nestcraft wrote
there. A re-export removes only stale files listed there whose bytes are still the ones nestcraft wrote (an old
`sheet-7.svg` once the net has six sheets); files nestcraft did not write (a user's `mine.ply`, `sheet-7.svg`
or `open-myphoto.png`), or that the user has changed since, are never deleted.
"""

from __future__ import annotations

import fnmatch
import hashlib
import json
import os
import uuid
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from nestcraft.store import Store


def write_ply(path: Path, vertices: np.ndarray, faces: np.ndarray) -> Path:
    """Binary PLY with double-precision vertices (float32 would move cut rims by ~1e-5 mm, enough to make
    the thin wedges along a cap touch), written atomically."""
    V = np.ascontiguousarray(vertices, "<f8")
    F = np.asarray(faces, np.int64)
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(V)}\nproperty double x\n"
              f"property double y\nproperty double z\nelement face {len(F)}\n"
              "property list uchar int vertex_indices\nend_header\n").encode()
    rows = np.zeros(len(F), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    rows["n"], rows["v"] = 3, F
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(header + V.tobytes() + rows.tobytes())
    os.replace(tmp, path)
    return path


def export_papermeshes(store: Store, refs: dict[str, str], mm_per_unit: float, out_dir: Path,
                       folder: str = "papermeshes") -> list[Path]:
    """One `<name>.ply` per mesh in `out_dir/folder`, scaled to print size (mm); stale ones from earlier
    builds go."""
    files = []
    for name, ref in refs.items():
        V, F = store.get_mesh(ref)
        files.append(write_ply(Path(out_dir) / folder / f"{name}.ply", V * mm_per_unit, F))
    replace_outputs(Path(out_dir) / folder, "*.ply", files)
    return files


OUTPUTS_MANIFEST = ".nestcraft-outputs.json"


def _sha256(path: Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def _read_outputs(folder: Path) -> dict[str, str]:
    """`{file name: sha256}` of what nestcraft wrote in `folder` (empty if no or an unreadable manifest)."""
    try:
        doc = json.loads((folder / OUTPUTS_MANIFEST).read_text())
        files = doc.get("files", {})
        return {str(k): str(v) for k, v in files.items()} if isinstance(files, dict) else {}
    except (OSError, ValueError, AttributeError):
        return {}


def _write_outputs(folder: Path, files: dict[str, str]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{OUTPUTS_MANIFEST}.{uuid.uuid4().hex}.tmp"
    tmp.write_text(json.dumps({"format": "nestcraft-outputs/1", "files": dict(sorted(files.items()))}, indent=1))
    os.replace(tmp, folder / OUTPUTS_MANIFEST)


def record_outputs(written: Iterable[Path]) -> None:
    """Add files nestcraft has just written to their folders' `.nestcraft-outputs.json`."""
    by_folder: dict[Path, list[Path]] = {}
    for path in written:
        by_folder.setdefault(Path(path).parent, []).append(Path(path))
    for folder, paths in by_folder.items():
        files = _read_outputs(folder)
        for path in paths:
            digest = _sha256(path)
            if digest is not None:
                files[path.name] = digest
        _write_outputs(folder, files)


def replace_outputs(folder: Path, pattern: str, written: Iterable[Path]) -> list[Path]:
    """Record `written` (files just written into `folder`) and remove the stale ones of the same family
    (`pattern`, e.g. `sheet-*.svg`): files that the previous export listed in the folder's manifest, that were
    not written this time, and whose bytes are still those nestcraft wrote. Nothing else is ever deleted (a
    user's own file matching `pattern`, or an output the user has edited, stays). Returns the removed files."""
    folder = Path(folder)
    keep = {Path(p).name for p in written}
    files = _read_outputs(folder)
    removed = []
    for name, digest in list(files.items()):
        if name in keep or not fnmatch.fnmatchcase(name, pattern) or "/" in name or name.startswith("."):
            continue
        path = folder / name
        if not path.is_symlink() and path.is_file() and _sha256(path) == digest:
            path.unlink()
            removed.append(path)
        del files[name]  # gone, or no longer nestcraft's: not listed again
    for name in sorted(keep):
        digest = _sha256(folder / name)
        if digest is not None:
            files[name] = digest
    if files or (folder / OUTPUTS_MANIFEST).exists():
        _write_outputs(folder, files)
    return removed


def _remove_stale(folder: Path, pattern: str, keep: list[Path]) -> None:
    """Backward-compatible name of `replace_outputs`."""
    replace_outputs(folder, pattern, keep)


def export_previews(store: Store, fitted: dict[str, str], cuts: dict[str, dict[str, str]],
                    children: dict[str, list[str]], colours: dict[str, str], depth: dict[str, int],
                    mm_per_unit: float, out_dir: Path, pngs: Mapping[str, bytes] | None = None) -> list[Path]:
    """PNG previews beside the PDF (`preview_pngs`; or `pngs`, what it gave in a worker).

    Stale previews that earlier builds wrote are removed (never a file nestcraft did not write).
    """
    if pngs is None:
        pngs = preview_pngs(store, fitted, cuts, children, colours, depth, mm_per_unit)
    files = [write_bytes(Path(out_dir) / name, data) for name, data in pngs.items()]
    record_outputs(files[:2])
    replace_outputs(Path(out_dir), "open-*.png", files[2:])
    return files


def preview_pngs(store: Store, fitted: dict[str, str], cuts: dict[str, dict[str, str]],
                 children: dict[str, list[str]], colours: dict[str, str], depth: dict[str, int],
                 mm_per_unit: float) -> dict[str, bytes]:
    """The previews' PNG bytes by file name, in this order:

    - `preview.png`: the assembled model as it stands, every cut level drawn as its pieces;
    - `preview-cutaway.png`: the assembled papermeshes with each enclosing level cut away, so every
      inner level shows inside its parent;
    - `open-<level>.png` for each cut level: its bottom piece(s) with the children in place, and the
      lid lifted above them (cap faces shaded darker).
    """
    from nestcraft.tasks.print.preview import PreviewMesh, cutaway, hex_rgb, png, render

    def mesh(ref, colour, lift=0.0, open_shell=False):
        ds = store.get(ref)
        V = ds["vertices"].values * mm_per_unit + [0.0, 0.0, lift]
        F = ds["faces"].values
        rgb = hex_rgb(colour)
        if "source" in ds:  # cap faces darker, as the cut surface of the piece
            cap = ds["source"].values < 0
            return [PreviewMesh(V, F[~cap], rgb, open_shell=open_shell),
                    PreviewMesh(V, F[cap], tuple(0.7 * c for c in rgb), open_shell=open_shell)]
        return [PreviewMesh(V, F, rgb, open_shell=open_shell)]

    roots = [g for g in fitted if depth[g] == 0]
    assembled = [m for g in roots for ref in (cuts[g].values() if g in cuts else [fitted[g]])
                 for m in mesh(ref, colours[g])]
    out = {"preview.png": png(render(assembled))}
    enclosing = {g for g in fitted if any(depth[h] > depth[g] for h in fitted)}
    whole = [m for g, ref in fitted.items() for m in mesh(ref, colours[g], open_shell=g in enclosing)]
    out["preview-cutaway.png"] = png(render(cutaway(whole)))
    for g, pieces in cuts.items():
        bottom = [p for p in pieces if not p.startswith("top")]
        height = float(np.ptp(store.get_mesh(fitted[g])[0][:, 2])) * mm_per_unit
        scene = [m for p in bottom for m in mesh(pieces[p], colours[g])]
        scene += [m for c in children[g] for m in mesh(fitted[c], colours[c])]
        scene += [m for p in pieces if p.startswith("top") for m in mesh(pieces[p], colours[g], lift=0.5 * height)]
        out[f"open-{g}.png"] = png(render(scene, elevation_deg=25.0, fill=0.95))
    return out


def preview_job(store_url: str, **kwargs) -> dict[str, bytes]:
    """`preview_pngs` on the store at `store_url`: what a worker renders while the build goes on."""
    return preview_pngs(Store(store_url), **kwargs)


def write_bytes(path: Path, data: bytes) -> Path:
    """Write a file atomically (aside, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)
    return path


def sheet_svgs(store: Store, net_ref: str, texture_refs: Mapping[str, str] | None = None,
               stem: str = "sheet", plans_ref: str | None = None) -> dict[str, bytes]:
    """The SVG sheets' bytes by file name (`<stem>-<n>.svg`), textures layer included when given; drawn from
    the net's stored sheet plans when `plans_ref` is given (`plans.plan_sheets`), else planned here."""
    from nestcraft.net import net_from_dataset
    from nestcraft.tasks.print.plans import load_plans
    from nestcraft.tasks.print.svg import sheet_svgs as svg_texts
    from nestcraft.tasks.print.textures import load_images

    net = net_from_dataset(store.get(net_ref))
    images = load_images(store, texture_refs) if texture_refs else None
    texts = svg_texts(net, None, images, load_plans(store, plans_ref))
    return {f"{stem}-{page + 1}.svg": text.encode("utf-8") for page, text in enumerate(texts)}


def sheets_job(store_url: str, **kwargs) -> dict[str, bytes]:
    """`sheet_svgs` on the store at `store_url`, in a worker."""
    return sheet_svgs(Store(store_url), **kwargs)


def export_print(store: Store, net_ref: str, pdf_ref: str, out_dir: Path, stem: str,
                 svg_dir: Path | None = None, net_path: Path | None = None,
                 texture_refs: Mapping[str, str] | None = None, svgs: Mapping[str, bytes] | None = None
                 ) -> list[Path]:
    """The print outputs: `<stem>.pdf`, and when asked the `nestcraft-net/2` export and one SVG per sheet
    (stale sheets that an earlier export wrote in `svg_dir` go; other files there stay). `texture_refs`
    (piece name -> `colour_textures` image ref) adds the SVG sheets' textures layer; `svgs` are the sheets
    as `sheet_svgs` gave them (in a worker), else they are drawn here."""
    from nestcraft.net import net_from_dataset

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = [write_bytes(out_dir / f"{stem}.pdf", store.get(pdf_ref)["pdf"].values.tobytes())]
    net = net_from_dataset(store.get(net_ref))
    if net_path is not None:
        net_path = Path(net_path)
        net_path.parent.mkdir(parents=True, exist_ok=True)
        tmp = net_path.with_name(f".{net_path.name}.tmp")
        net.save(tmp)
        os.replace(tmp, net_path)
        files.append(net_path)
    record_outputs(files)
    if svg_dir is not None:
        if svgs is None:
            svgs = sheet_svgs(store, net_ref, texture_refs)
        sheets = [write_bytes(Path(svg_dir) / name, data) for name, data in svgs.items()]
        replace_outputs(Path(svg_dir), "sheet-*.svg", sheets)
        files += sheets
    return files
