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
                    mm_per_unit: float, out_dir: Path) -> list[Path]:
    """PNG previews beside the PDF.

    - `preview.png`: the assembled model as it stands, every cut level drawn as its pieces;
    - `preview-cutaway.png`: the assembled papermeshes with each enclosing level cut away, so every
      inner level shows inside its parent;
    - `open-<level>.png` for each cut level: its bottom piece(s) with the children in place, and the
      lid lifted above them (cap faces shaded darker).
    Stale previews that earlier builds wrote are removed (never a file nestcraft did not write).
    """
    from nestcraft.tasks.print.preview import PreviewMesh, cutaway, hex_rgb, render, save_png

    out_dir = Path(out_dir)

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
    files = [save_png(render(assembled), out_dir / "preview.png")]
    enclosing = {g for g in fitted if any(depth[h] > depth[g] for h in fitted)}
    whole = [m for g, ref in fitted.items() for m in mesh(ref, colours[g], open_shell=g in enclosing)]
    files.append(save_png(render(cutaway(whole)), out_dir / "preview-cutaway.png"))
    for g, pieces in cuts.items():
        bottom = [p for p in pieces if not p.startswith("top")]
        height = float(np.ptp(store.get_mesh(fitted[g])[0][:, 2])) * mm_per_unit
        scene = [m for p in bottom for m in mesh(pieces[p], colours[g])]
        scene += [m for c in children[g] for m in mesh(fitted[c], colours[c])]
        scene += [m for p in pieces if p.startswith("top") for m in mesh(pieces[p], colours[g], lift=0.5 * height)]
        files.append(save_png(render(scene, elevation_deg=25.0, fill=0.95), out_dir / f"open-{g}.png"))
    record_outputs(files[:2])
    replace_outputs(out_dir, "open-*.png", files[2:])
    return files


def export_print(store: Store, net_ref: str, pdf_ref: str, out_dir: Path, stem: str,
                 svg_dir: Path | None = None, net_path: Path | None = None,
                 texture_refs: Mapping[str, str] | None = None) -> list[Path]:
    """The print outputs: `<stem>.pdf`, and when asked the `nestcraft-net/2` export and one SVG per sheet
    (stale sheets that an earlier export wrote in `svg_dir` go; other files there stay). `texture_refs`
    (piece name -> `colour_textures` image ref) adds the SVG sheets' textures layer."""
    from nestcraft.net import net_from_dataset
    from nestcraft.tasks.print.svg import write_svgs
    from nestcraft.tasks.print.textures import load_images

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    pdf_path = out_dir / f"{stem}.pdf"
    tmp = pdf_path.with_name(f".{pdf_path.name}.tmp")
    tmp.write_bytes(store.get(pdf_ref)["pdf"].values.tobytes())
    os.replace(tmp, pdf_path)
    files = [pdf_path]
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
        svgs = write_svgs(net, Path(svg_dir), stem="sheet",
                          images=load_images(store, texture_refs) if texture_refs else None)
        replace_outputs(Path(svg_dir), "sheet-*.svg", svgs)
        files += svgs
    return files
